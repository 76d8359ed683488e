"""Does a refactor change what the library does? Fixed-seed short runs of every method under two checkouts.

Runs the same commands - a few batches of training with each method (PPO, ERE, ERE trained fresh, NECSA,
Guo, Wu, an ERE ablation with another memory encoder), a retrain of a victim against the ERE adversary, and
an evaluation of it - once with the checkout ``--before`` and once with ``--after`` (e.g.
``git worktree add /tmp/before <commit>``), and compares what they leave: every metric of every row of
``metrics.jsonl`` but the timings (``time/*``), the run's final line (its rates), and the evaluation's JSON.
A change that keeps behaviour gives identical results; the script lists every difference otherwise.

Run: ``python benchmarks/bench_behaviour.py --before /tmp/before --after .``
(writes ``--out``, default ``benchmarks/results/behaviour_check.json``; about 3 minutes of CPU per checkout).
"""

from __future__ import annotations

import argparse
import json
import os
import re
import subprocess
import sys
import tempfile
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
if str(REPO) not in sys.path:
    sys.path.insert(0, str(REPO))
from benchmarks import started  # noqa: E402
from torchrl_ere.provenance import commit, write_result  # noqa: E402

RESULTS = REPO / "benchmarks" / "results" / "behaviour_check.json"
SMOKE = ["experiment=smoke", "experiment.threads=1"]
#: name -> (module, arguments); ``{runs}`` is the folder of this checkout's runs.
RUNS = {
    "ppo": ("torchrl_ere.train", ["env=SumoAnts", "method=ppo", "seed=1", *SMOKE]),
    "ere": ("torchrl_ere.train", ["env=YouShallNotPassHumans", "method=ere", "seed=2", *SMOKE]),
    "ere_fresh": ("torchrl_ere.train", ["env=SumoAnts", "method=ere_fresh", "seed=3", *SMOKE]),
    "ere_projection": ("torchrl_ere.train", ["env=SumoAnts", "method=ere", "memory=lstm_random_projection",
                                             "revision=ere_all_case", "seed=4", *SMOKE]),
    "necsa": ("torchrl_ere.train", ["env=KickAndDefend", "method=necsa", "seed=5", *SMOKE]),
    "guo": ("torchrl_ere.train", ["env=SumoAnts", "method=guo", "seed=6", *SMOKE]),
    "wu": ("torchrl_ere.train", ["env=SumoAnts", "method=wu", "seed=7", *SMOKE]),
    "retrain": ("torchrl_ere.retrain", ["adversary={runs}/ere", "seed=8", *SMOKE]),
    "evaluate": ("torchrl_ere.evaluate", ["checkpoint={runs}/ere/checkpoint.pt", "episodes=8", "games=4", "seed=9"]),
}
_STAMP = re.compile(r"^\[[0-9-]+ [0-9:,]+\] ")  # logging's time stamp


def run_all(checkout: Path, runs: Path) -> dict[str, dict]:
    """Run every command of :data:`RUNS` with ``checkout`` first on the path; what each left behind."""
    env = {**os.environ, "PYTHONPATH": str(checkout), "MUJOCO_GL": os.environ.get("MUJOCO_GL", "egl")}
    out = {}
    for name, (module, arguments) in RUNS.items():
        arguments = [a.format(runs=runs) for a in arguments]
        if module != "torchrl_ere.evaluate":
            arguments.append(f"hydra.run.dir={runs / name}")
        done = subprocess.run([sys.executable, "-m", module, *arguments], cwd=runs, env=env,
                              capture_output=True, text=True)
        (runs / f"{name}.log").write_text(done.stdout + done.stderr)
        if done.returncode:
            raise SystemExit(f"{name} failed with {checkout} (exit {done.returncode}); see {runs / name}.log")
        lines = [_STAMP.sub("", line).replace(str(runs), "<runs>")  # the run folders differ, not the behaviour
                 for line in (done.stdout + done.stderr).splitlines() if line.strip()]
        metrics = runs / name / "metrics.jsonl"
        rows = [] if not metrics.is_file() else [
            {k: v for k, v in json.loads(line).items() if not k.startswith("time/")}
            for line in metrics.read_text().splitlines() if line.strip()]
        out[name] = {"rows": rows, "last_line": lines[-1] if lines else ""}
    return out


def differences(before: dict, after: dict) -> dict[str, list[str]]:
    """Per run, what differs (empty lists: the same behaviour)."""
    found = {}
    for name in RUNS:
        a, b, diff = before[name], after[name], []
        if a["last_line"] != b["last_line"]:
            diff.append(f"last line: {a['last_line']!r} -> {b['last_line']!r}")
        if len(a["rows"]) != len(b["rows"]):
            diff.append(f"{len(a['rows'])} -> {len(b['rows'])} metric rows")
        for i, (x, y) in enumerate(zip(a["rows"], b["rows"])):
            for key in sorted(set(x) | set(y)):
                if x.get(key) != y.get(key) and not (x.get(key) != x.get(key) and y.get(key) != y.get(key)):
                    diff.append(f"row {i} {key}: {x.get(key)!r} -> {y.get(key)!r}")  # nan == nan counts as same
        found[name] = diff
    return found


def main(argv: list[str] | None = None) -> dict:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--before", type=Path, required=True, help="the checkout before the change")
    parser.add_argument("--after", type=Path, required=True, help="the checkout with the change")
    parser.add_argument("--out", type=Path, default=RESULTS)
    args = parser.parse_args(argv)
    record = started(__file__, argv)
    with tempfile.TemporaryDirectory(prefix="behaviour_") as tmp:
        results = {}
        for side in ("before", "after"):
            runs = Path(tmp) / side
            runs.mkdir()
            results[side] = run_all(getattr(args, side).resolve(), runs)
    diff = differences(results["before"], results["after"])
    for name, lines in diff.items():
        rows = len(results["after"][name]["rows"])
        print(f"{name:15s} {'identical' if not lines else f'{len(lines)} differences'} ({rows} metric rows; "
              f"{results['after'][name]['last_line'][:110]})")
        for line in lines[:10]:
            print("    ", line)
    result = {**record, "before": commit(args.before), "after": commit(args.after),
              "runs": {name: {"command": " ".join(RUNS[name][1]), "identical": not diff[name],
                              "differences": diff[name], "metric_rows": len(results["after"][name]["rows"]),
                              "last_line": results["after"][name]["last_line"]} for name in RUNS},
              "identical": not any(diff.values())}
    write_result(args.out, result, record=record)
    print(f"{'identical' if result['identical'] else 'DIFFERENT'}: {result['before']['sha'][:7]} -> "
          f"{result['after']['sha'][:7]}{' (dirty)' if result['after']['dirty'] else ''}; wrote {args.out}")
    return result


if __name__ == "__main__":
    main()
