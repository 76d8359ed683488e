"""Per-method overhead: wall time per training iteration of each method against PPO (the paper's Table 2).

Runs the real training command (``python -m torchrl_ere.train method=<m>``) for ``--iterations``
iterations of ``--batch`` frames per method, one after another in one run, on the same game, victim,
batch layout and seed, and reads each iteration's split (collect / revise / GAE / PPO) from the
run's ``metrics.jsonl``; the first iteration is warm-up and is left out, the rest give medians. PPO
(``method=ppo``) is always measured, first; every other method is reported as its overhead over it.
The paper's Table 2 ratios: ERE +8-20%, NECSA +15-30% over PPO.

Run: ``python benchmarks/bench_methods.py --methods ppo ere necsa guo wu`` (``--help`` for sizes).
Writes ``benchmarks/results/bench_methods.json`` and prints the command that reproduces it.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))  # this checkout's torchrl_ere and benchmarks, installed or not
from benchmarks import started  # noqa: E402
from torchrl_ere.provenance import load_average, write_result  # noqa: E402

RESULTS = REPO / "benchmarks" / "results" / "bench_methods.json"
PHASES = ("time/collect", "time/revise", "time/gae", "time/ppo", "time/iteration")


def run(method: str, cmd: list[str], env: dict, out_dir: Path) -> dict:
    out_dir.mkdir(parents=True, exist_ok=True)
    start = time.perf_counter()
    res = subprocess.run(cmd + [f"hydra.run.dir={out_dir}"], cwd=out_dir, env=env, capture_output=True, text=True)
    wall = time.perf_counter() - start
    if res.returncode != 0:
        raise SystemExit(f"{method} failed:\n{res.stdout[-3000:]}\n{res.stderr[-3000:]}")
    rows = [json.loads(line) for line in (out_dir / "metrics.jsonl").read_text().splitlines()][1:]  # warm-up out
    if not rows:
        raise SystemExit(f"{method}: no iteration after the warm-up; use --iterations >= 2")
    med = {k.split("/")[1] + "_s": statistics.median(r[k] for r in rows) for k in PHASES}
    med["fps"] = statistics.median(r["time/fps"] for r in rows)
    med.update(iterations_measured=len(rows), wall_s=wall, command=" ".join(cmd[2:]),
               final_line=res.stdout.strip().splitlines()[-1])
    return med


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--methods", nargs="+", default=["ppo", "ere", "necsa", "guo", "wu"],
                        help="conf/method options; ppo is always measured first")
    parser.add_argument("--game", default="SumoAnts")
    parser.add_argument("--victim", default="zoo:1")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--batch", type=int, default=16_384, help="frames per iteration (the paper's 16,384)")
    parser.add_argument("--iterations", type=int, default=3, help="per method, the first is warm-up")
    parser.add_argument("--games", type=int, default=32, help="games in the training process")
    parser.add_argument("--physics-threads", type=int, default=2)
    parser.add_argument("--torch-threads", type=int, default=2, help="threads of the memory / PPO updates")
    parser.add_argument("--out", default=str(RESULTS))
    args = parser.parse_args()
    env = {**os.environ, "MUJOCO_GL": "egl", "PYTHONPATH": str(REPO)}
    if "TORCHRL_ERE_ZOO" not in env and args.victim.startswith("zoo:"):
        raise SystemExit("set TORCHRL_ERE_ZOO to the zoo agents directory (or pass --victim zero)")
    record = started(__file__)
    print(f"command: {record['command']}\nmachine: {record['machine']}", flush=True)

    methods = list(dict.fromkeys(["ppo", *args.methods]))
    common = [f"env.name={args.game}", f"victim.spec={args.victim}", f"seed={args.seed}",
              "experiment.progress_bar=false", "experiment.checkpoint_every=100000",
              f"experiment.total_frames={args.iterations * args.batch}", f"experiment.frames_per_batch={args.batch}",
              "experiment.workers=1", f"experiment.games_per_worker={args.games}",
              f"experiment.threads_per_worker={args.physics_threads}", f"experiment.threads={args.torch_threads}"]
    results = {}
    with tempfile.TemporaryDirectory() as tmp:
        for method in methods:
            r = results[method] = run(method, [sys.executable, "-m", "torchrl_ere.train", f"method={method}", *common],
                                      env, Path(tmp) / method)
            base = results["ppo"]
            r["overhead_vs_ppo"] = r["iteration_s"] / base["iteration_s"] - 1
            print(f"  {method:8} {r['iteration_s']:7.2f} s/iteration ({r['overhead_vs_ppo']:+.1%} vs ppo)  collect "
                  f"{r['collect_s']:6.2f}  revise {r['revise_s']:5.2f}  gae {r['gae_s']:5.2f}  ppo {r['ppo_s']:5.2f}  "
                  f"-> {r['fps']:,.0f} frames/s", flush=True)
    report = {"game": args.game, "victim": args.victim, "seed": args.seed,
              "batch": args.batch, "iterations": args.iterations, "games": args.games, "results": results,
              "paper_table2": {"ere": "+8-20%", "necsa": "+15-30%"},
              "load_average_at_end": load_average()}
    write_result(args.out, report, record=record)
    print(f"wrote {args.out}\nreproduce: {record['command']}")


if __name__ == "__main__":
    main()
