"""Defenses on this machine: one short victim-retraining curve (Figure 3 style) and the before/after
masking table (Table 1) for one adversary checkpoint, through the project's own commands.

Usage::

    python benchmarks/bench_defense.py --adversary <checkpoint> [--frames 16384] [--episodes 25] [--repeats 4]

Runs ``python -m torchrl_ere.retrain``, ``python -m torchrl_ere.evaluate ... masking=true`` and
``python -m torchrl_ere.report`` in a work folder, then writes ``benchmarks/results/defense.json`` (the
commands, their last lines, the tables, the provenance and the load at the end), ``defense.md`` and
``defense_retrain_<game>.png``.
"""

from __future__ import annotations

import argparse
import json
import os
import shlex
import shutil
import subprocess
import sys
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))  # this checkout's torchrl_ere and benchmarks, installed or not
from benchmarks import started  # noqa: E402
from torchrl_ere.provenance import load_average, write_result  # noqa: E402

RESULTS = REPO / "benchmarks" / "results"


def run(args: list[str], cwd: Path) -> tuple[str, float]:
    start = time.perf_counter()
    env = {**os.environ, "PYTHONPATH": str(REPO), "MUJOCO_GL": "egl", "PYTHONWARNINGS": "ignore"}
    res = subprocess.run([sys.executable, "-m", *args], cwd=cwd, env=env, capture_output=True, text=True)
    if res.returncode != 0:
        raise SystemExit(f"{shlex.join(args)} failed:\n{res.stderr[-3000:]}")
    return res.stdout, time.perf_counter() - start


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--adversary", required=True, help="an adversary training checkpoint")
    parser.add_argument("--frames", type=int, default=16384)
    parser.add_argument("--games", type=int, default=16)
    parser.add_argument("--frames-per-batch", type=int, default=2048)
    parser.add_argument("--window", type=int, default=20)
    parser.add_argument("--opponents", default="single")
    parser.add_argument("--episodes", type=int, default=25)
    parser.add_argument("--repeats", type=int, default=4)
    parser.add_argument("--work", default="/tmp/torchrl_ere_bench_defense")
    parser.add_argument("--adversary-command", default=None, help="how the adversary was trained (recorded)")
    args = parser.parse_args()
    work = Path(args.work)
    shutil.rmtree(work, ignore_errors=True)
    (work / "results").mkdir(parents=True)
    record = started(__file__)
    retrain = ["torchrl_ere.retrain", f"adversary={args.adversary}", f"opponents={args.opponents}",
               f"experiment.total_frames={args.frames}", f"experiment.frames_per_batch={args.frames_per_batch}",
               f"experiment.games_per_worker={args.games}", "experiment.threads_per_worker=1",
               f"experiment.window={args.window}", "experiment.progress_bar=false", "evaluation.every=2",
               "evaluation.episodes=8", "evaluation.games=8", f"hydra.run.dir={work / 'results' / 'retrain'}"]
    masking = ["torchrl_ere.evaluate", f"checkpoint={args.adversary}", "masking=true", f"episodes={args.episodes}",
               f"repeats={args.repeats}", "games=16", f"out={work / 'results' / 'masking.json'}"]
    report = ["torchrl_ere.report", str(work / "results"), "--out", str(work / "report")]
    out_retrain, t_retrain = run(retrain, work)
    out_masking, t_masking = run(masking, work)
    out_report, _ = run(report, work)
    meta = json.loads((work / "results" / "retrain" / "retrain.json").read_text())
    rows = [json.loads(line) for line in (work / "results" / "retrain" / "metrics.jsonl").read_text().splitlines()]
    RESULTS.mkdir(parents=True, exist_ok=True)
    png = RESULTS / f"defense_retrain_{meta['game']}.png"
    shutil.copy(work / "report" / "figure3.png", png)
    table7 = (work / "report" / "table7.md").read_text()
    table1 = (work / "report" / "table1.md").read_text()
    result = {
        "commands": {"adversary": args.adversary_command or "(not given)", "retrain": "python -m " + shlex.join(retrain), "masking": "python -m " + shlex.join(masking),
                     "report": "python -m " + shlex.join(report)},
        "retrain_last_line": out_retrain.strip().splitlines()[-1], "retrain_seconds": round(t_retrain, 1),
        "masking_seconds": round(t_masking, 1), "masking": json.loads(out_masking.strip().splitlines()[-1]),
        "curve": [{k: r.get(k) for k in ("train/frames", "adversary/win_rate", "adversary/non_loss_rate",
                                         "adversary/window_episodes", "eval_zoo/victim_win_rate",
                                         "eval_zoo/victim_non_loss_rate") if k in r} for r in rows],
        "table7_markdown": table7, "table1_markdown": table1, "figure": str(png.relative_to(REPO)),
        "load_average_at_end": load_average(),
    }
    write_result(RESULTS / "defense.json", result, record=record)
    machine, commit = record["machine"], record["commit"]
    commands = {**result["commands"], "this script": record["command"]}
    (RESULTS / "defense.md").write_text(
        "# Defenses on this machine\n\n" + "\n".join(f"- {k}: `{v}`" for k, v in commands.items())
        + f"\n\nRetraining ({t_retrain:.0f} s): {result['retrain_last_line']}\n\n{table7}\n{table1}\n"
        + f"Commit {commit['sha']}{' (dirty)' if commit['dirty'] else ''}. Machine: {machine['platform']}, "
        f"{machine['cpus']} CPUs, load {machine['load_average']} -> {result['load_average_at_end']}\n")
    print(table7)
    print(table1)
    print(f"wrote {RESULTS / 'defense.json'}, {RESULTS / 'defense.md'}, {png}")


if __name__ == "__main__":
    main()
