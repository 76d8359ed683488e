"""Fault injection: SIGKILL real training runs at random moments, resume each time, check nothing was lost or repeated.

Each run is the real command (``python -m torchrl_ere.train``, smoke scale, ERE against zoo SumoAnts
victim 1) with checkpoints every ``--checkpoint-every`` iterations. A seeded schedule kills it
``--kills`` times, each kill either after a random delay or the moment ``checkpoint.pt.tmp`` appears
(inside a checkpoint write), and resumes it each time with only ``resume=true hydra.run.dir=R``. After
every kill the checkpoint must load; at the end the run must have reached its frame count, with
``metrics.jsonl`` holding every iteration exactly once, and the counters that live in the checkpoint
must equal what the kept metric rows add up to (the group statistics' episodes, the optimiser's
steps) or grow across resumes (the observation normaliser's count): the learners continued rather
than restarted. Frames lost are the frames of iterations logged after the last checkpoint (discarded
on resume); each kill also loses the batch it was collecting, at most one batch (the upper bound).

    python benchmarks/bench_faults.py [--runs 4] [--kills 6] [--seed 0] [--victim zoo:1]
"""

from __future__ import annotations

import argparse
import json
import os
import random
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))  # this checkout's torchrl_ere and benchmarks, installed or not
from benchmarks import started  # noqa: E402
from torchrl_ere.provenance import load_average, write_result  # noqa: E402
from torchrl_ere.training.checkpoint import load_checkpoint  # noqa: E402
from torchrl_ere.training.metrics import read_metrics  # noqa: E402

RESULTS = REPO / "benchmarks" / "results" / "bench_faults.json"


def train_command(run_dir: Path, overrides: list[str], resume: bool) -> list[str]:
    base = [sys.executable, "-m", "torchrl_ere.train"]
    return base + (["resume=true"] if resume else overrides) + [f"hydra.run.dir={run_dir}"]


def kill_when(proc: subprocess.Popen, run_dir: Path, mode: str, delay: float, timeout: float) -> str:
    """SIGKILL ``proc`` after ``delay`` s (``mode="delay"``) or as soon as a checkpoint write is under way
    (``mode="tmp"``: ``checkpoint.pt.tmp`` exists). Returns what happened: killed-*, or finished."""
    tmp = run_dir / "checkpoint.pt.tmp"
    start = time.monotonic()
    while proc.poll() is None and time.monotonic() - start < timeout:
        if (mode == "delay" and time.monotonic() - start >= delay) or (mode == "tmp" and tmp.exists()):
            os.killpg(proc.pid, signal.SIGKILL)
            proc.wait()
            return f"killed-{mode}" + ("-during-write" if tmp.exists() else "")
        time.sleep(0.0005 if mode == "tmp" else 0.01)
    if proc.poll() is None:
        os.killpg(proc.pid, signal.SIGKILL)
        proc.wait()
        return "killed-timeout"
    return "finished"


def snapshot(run_dir: Path) -> dict:
    """What survived a kill: does the checkpoint load, at which iteration, what metrics lie beyond it."""
    try:
        state = load_checkpoint(run_dir)
    except Exception as err:  # noqa: BLE001 - a failure to load is the result being measured
        return {"loads": False, "error": str(err)}
    rows = read_metrics_lenient(run_dir / "metrics.jsonl")
    beyond = [r for r in rows if r["train/iteration"] > state["iteration"]]
    return {"loads": True, "frames": int(state["frames"]), "iteration": int(state["iteration"]),
            "obs_count": float(state["obs_norm_state"]["rms.count"]),
            "rows_beyond": [json.dumps(r, sort_keys=True) for r in beyond]}


def read_metrics_lenient(path: Path) -> list[dict]:
    """Rows of metrics.jsonl, leaving out a line torn by the kill (the loop drops it on resume too)."""
    if not path.is_file():
        return []
    rows = []
    for line in path.read_text().splitlines():
        try:
            rows.append(json.loads(line))
        except json.JSONDecodeError:
            pass
    return rows


def fault_run(run_dir: Path, overrides: list[str], kills: int, rng: random.Random, *, batch: int, total: int,
              max_delay: float, tmp_share: float = 0.4, timeout: float = 600) -> dict:
    """One run killed ``kills`` times and resumed until it finishes; returns the kills and the final checks."""
    env = {**os.environ, "PYTHONPATH": str(REPO), "MUJOCO_GL": "egl"}
    log = (run_dir.parent / f"{run_dir.name}.log").open("w")
    events, resume = [], False
    for k in range(kills + 1):
        proc = subprocess.Popen(train_command(run_dir, overrides, resume), cwd=run_dir.parent, env=env, stdout=log,
                                stderr=subprocess.STDOUT, start_new_session=True)
        if k == kills:  # the last launch runs to the end
            outcome = "finished" if proc.wait(timeout=timeout) == 0 else f"failed rc={proc.returncode}"
            events.append({"launch": k, "outcome": outcome})
            break
        if not resume:  # the first launch: kill only once it has a checkpoint to resume from
            while not (run_dir / "checkpoint.pt").exists() and proc.poll() is None:
                time.sleep(0.01)
        mode = "tmp" if rng.random() < tmp_share else "delay"
        outcome = kill_when(proc, run_dir, mode, rng.uniform(0.0, max_delay), timeout)
        events.append({"launch": k, "mode": mode, "outcome": outcome, **snapshot(run_dir)})
        if outcome == "finished":
            break
        resume = True
    log.close()
    return {"events": events, **final_checks(run_dir, events, batch=batch, total=total)}


def final_checks(run_dir: Path, events: list[dict], *, batch: int, total: int) -> dict:
    """The run reached ``total`` frames, each iteration logged once, and the learners' counters continued."""
    state = load_checkpoint(run_dir)
    rows = read_metrics(run_dir / "metrics.jsonl")
    iterations = [int(r["train/iteration"]) for r in rows]
    trained = sum(1 for r in rows if "loss/grad_norm" in r)
    cfg = state["config"]
    steps = {int(s["step"]) for s in state["optimizer_state_dict"]["state"].values()}
    counts = [e["obs_count"] for e in events if e.get("loads")] + [float(state["obs_norm_state"]["rms.count"])]
    revision = state["revision_state"]
    checks = {
        "reached_total_frames": state["frames"] == total,
        "iterations_once_each": iterations == list(range(1, total // batch + 1)),
        "frames_match_iterations": [int(r["train/frames"]) for r in rows] == [batch * i for i in iterations],
        "group_episodes_continued": revision is None
        or int(revision["group.episodes"]) == sum(int(r["ere/episodes"]) for r in rows),
        "optimizer_steps_continued": steps == {trained * cfg["ppo"]["epochs"] * cfg["ppo"]["num_minibatches"]},
        "obs_normaliser_count_grew": all(b >= a for a, b in zip(counts, counts[1:])) and counts[-1] >= total,
    }
    kills = [e for e in events if e["outcome"].startswith("killed")]
    # A row is one logged iteration (its wall times make it unique): those seen beyond a checkpoint after a
    # kill and absent at the end were collected, then discarded. A kill that lands before the resume has
    # dropped them sees the same rows again: counted once.
    final_rows = {json.dumps(r, sort_keys=True) for r in rows}
    discarded = {r for e in kills for r in e.pop("rows_beyond", [])} - final_rows
    return {"checks": checks, "kills_tried": len(kills), "kills_survived": sum(bool(e.get("loads")) for e in kills),
            "kills_during_write": sum("during-write" in e["outcome"] for e in kills),
            "frames_lost_logged": batch * len(discarded), "frames_lost_upper": batch * (len(discarded) + len(kills))}


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--runs", type=int, default=4)
    parser.add_argument("--kills", type=int, default=6, help="kills per run")
    parser.add_argument("--seed", type=int, default=0, help="seeds the kill schedule and the runs")
    parser.add_argument("--victim", default="zoo:1")
    parser.add_argument("--batch", type=int, default=500, help="experiment.frames_per_batch")
    parser.add_argument("--iterations", type=int, default=12, help="iterations of each run")
    parser.add_argument("--checkpoint-every", type=int, default=2)
    parser.add_argument("--max-delay", type=float, default=25.0, help="longest random delay before a kill, s")
    parser.add_argument("--out", type=Path, default=RESULTS)
    args = parser.parse_args(argv)
    rng = random.Random(args.seed)
    total = args.batch * args.iterations
    overrides = ["experiment=smoke", f"victim.spec={args.victim}", f"experiment.frames_per_batch={args.batch}",
                 f"experiment.total_frames={total}", f"experiment.checkpoint_every={args.checkpoint_every}",
                 "logger.backend=csv"]
    t0, record = time.time(), started(__file__, argv)
    runs = []
    with tempfile.TemporaryDirectory(prefix="bench_faults_") as root:
        for r in range(args.runs):
            run_dir = Path(root) / f"run{r}"
            run_dir.mkdir()
            result = fault_run(run_dir, [*overrides, f"seed={args.seed + r}"], args.kills, rng, batch=args.batch,
                               total=total, max_delay=args.max_delay)
            runs.append(result)
            print(f"run {r}: {result['kills_survived']}/{result['kills_tried']} kills survived "
                  f"({result['kills_during_write']} during a checkpoint write), frames lost "
                  f"{result['frames_lost_logged']} logged (<= {result['frames_lost_upper']}), checks "
                  f"{'all pass' if all(result['checks'].values()) else result['checks']}", flush=True)
    summary = {
        "kills_tried": sum(r["kills_tried"] for r in runs), "kills_survived": sum(r["kills_survived"] for r in runs),
        "kills_during_write": sum(r["kills_during_write"] for r in runs),
        "frames_lost_logged": sum(r["frames_lost_logged"] for r in runs),
        "frames_lost_upper": sum(r["frames_lost_upper"] for r in runs),
        "runs_passing_all_checks": sum(all(r["checks"].values()) for r in runs), "runs": len(runs),
    }
    result = {"train_overrides": overrides, "load_average_at_end": load_average(),
              "elapsed_s": round(time.time() - t0, 1), "summary": summary, "runs": runs}
    write_result(args.out, result, record=record)
    print(json.dumps(summary))
    return 0 if summary["kills_survived"] == summary["kills_tried"] and summary["runs_passing_all_checks"] == len(runs) \
        else 1


if __name__ == "__main__":
    raise SystemExit(main())
