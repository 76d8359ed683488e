"""Does a run continued at a later commit train the same? A fixed-seed check for a study that spans commits.

Copies a run folder twice, resumes each copy for ``--batches`` more batches (``resume=true``) with the
checkout ``--before`` and with ``--after`` (e.g. ``git worktree add /tmp/before <commit>``), and compares
every metric of every row but the timings (``time/*``). A study stage started at one commit and continued
at another is one experiment only when they are identical.

Run: ``python benchmarks/bench_continuation.py --run <run dir> --before /tmp/before --after .``
(writes ``--out``, default ``benchmarks/results/continuation_check.json``).
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import subprocess
import sys
import tempfile
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
if str(REPO) not in sys.path:
    sys.path.insert(0, str(REPO))
from benchmarks import started  # noqa: E402
from torchrl_ere.provenance import commit, write_result  # noqa: E402

RESULTS = REPO / "benchmarks" / "results" / "continuation_check.json"


def rows(run: Path) -> list[dict]:
    return [{k: v for k, v in json.loads(line).items() if not k.startswith("time/")}
            for line in (run / "metrics.jsonl").read_text().splitlines() if line.strip()]


def resume(checkout: Path, run: Path, frames: int, threads: int) -> None:
    env = {**os.environ, "PYTHONPATH": str(checkout), "MUJOCO_GL": os.environ.get("MUJOCO_GL", "egl")}
    command = [sys.executable, "-m", "torchrl_ere.train", "resume=true", f"hydra.run.dir={run}",
               f"experiment.total_frames={frames}", f"experiment.threads_per_worker={threads}",
               f"experiment.threads={threads}", "experiment.progress_bar=false"]
    with open(run.with_suffix(".log"), "w") as log:
        if subprocess.run(command, cwd=checkout, env=env, stdout=log, stderr=subprocess.STDOUT).returncode:
            raise SystemExit(f"the resume with {checkout} failed; see {run.with_suffix('.log')}")


def main(argv: list[str] | None = None) -> dict:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--run", type=Path, required=True, help="a run folder with a checkpoint (it is copied, not changed)")
    parser.add_argument("--before", type=Path, required=True, help="the checkout the run was trained with")
    parser.add_argument("--after", type=Path, required=True, help="the later checkout")
    parser.add_argument("--batches", type=int, default=2)
    parser.add_argument("--threads", type=int, default=1)
    parser.add_argument("--out", type=Path, default=RESULTS)
    args = parser.parse_args(argv)
    record = started(__file__, argv)
    from torchrl_ere.training.checkpoint import load_checkpoint

    state = load_checkpoint(args.run / "checkpoint.pt")
    start, batch = int(state["frames"]), int(state["config"]["experiment"]["frames_per_batch"])
    frames = start + args.batches * batch
    compared = {}
    with tempfile.TemporaryDirectory() as tmp:
        for side in ("before", "after"):
            copy = Path(tmp) / side
            shutil.copytree(args.run, copy)
            resume(getattr(args, side).resolve(), copy, frames, args.threads)
            compared[side] = [r for r in rows(copy) if r["train/frames"] > start]
    before, after = compared["before"], compared["after"]
    differing = sorted({k for b, a in zip(before, after) for k in b if b[k] != a.get(k)})
    result = {"run": str(args.run), "from_frames": start, "to_frames": frames,
              "before": commit(args.before), "after": commit(args.after), "rows": len(after),
              "identical": before == after and len(after) == args.batches, "differing_metrics": differing,
              "metrics_compared": len(after[0]) if after else 0,
              "rows_after": after}
    print(f"{result['before']['sha'][:7]} vs {result['after']['sha'][:7]}: {len(after)} batches from {start} frames, "
          f"{result['metrics_compared']} metrics each: {'identical' if result['identical'] else f'differ in {differing}'}")
    write_result(args.out, result, record=record)
    print(f"wrote {args.out}")
    return result


if __name__ == "__main__":
    main()
