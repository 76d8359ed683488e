"""End-to-end training speed: PPO and ERE at the paper's batch, batched games vs the previous env path.

Runs the real training command (``python -m torchrl_ere.train``) for a few iterations of
``--batch`` frames (default 16,384, the paper's) per configuration, side by side in one run, and
reads the per-iteration split (collect / revise / GAE / PPO) from each run's ``metrics.jsonl``; the
first iteration is warm-up and is left out. Configurations, PPO and ERE each:

* ``single``: this checkout, ``--games`` games in the training process on ``--physics-threads``
  threads (``experiment.collector=single``, the default layout), ``--torch-threads`` for the updates;
* ``multi_sync``: this checkout, ``--workers`` collector processes (default: one per core) with
  ``--games / --workers`` games each on one physics thread (``experiment.collector=multi_sync``);
* ``previous`` (with ``--previous-checkout DIR``): the same command on a checkout of the release
  before batched games (one TorchRL env per game in a ``SerialEnv``, the victim called per game),
  e.g. ``git worktree add /tmp/previous 68201f9``.

Also measured in the same run: the single-thread raw ``mj_step`` rate of the scene on the states the
game visits (``bench_batched.raw_rate``: frame skip x ``mj_step`` + ``mj_rnePostConstraint``), so
frames/s are reported against the physical limit, cores x raw.

Run: ``python benchmarks/bench_training.py --previous-checkout /tmp/previous`` (``--help``).
Writes ``benchmarks/results/bench_training.json``.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO / "benchmarks"))
from bench_batched import raw_rate  # noqa: E402  (the same physical reference as the env benchmark)
RESULTS = REPO / "benchmarks" / "results" / "bench_training.json"
PHASES = ("time/collect", "time/revise", "time/gae", "time/ppo", "time/iteration")


def run(name: str, cmd: list[str], env: dict, out_dir: Path) -> dict:
    out_dir.mkdir(parents=True, exist_ok=True)
    start = time.perf_counter()
    res = subprocess.run(cmd + [f"hydra.run.dir={out_dir}"], cwd=out_dir, env=env, capture_output=True, text=True)
    wall = time.perf_counter() - start
    if res.returncode != 0:
        raise SystemExit(f"{name} failed:\n{res.stdout[-3000:]}\n{res.stderr[-3000:]}")
    rows = [json.loads(line) for line in (out_dir / "metrics.jsonl").read_text().splitlines()][1:]  # warm-up out
    med = {k.split("/")[1] + "_s": statistics.median(r[k] for r in rows) for k in PHASES}
    med["fps"] = statistics.median(r["time/fps"] for r in rows)
    med["collect_fps"] = statistics.median(r["train/frames"] / r["train/iteration"] / r["time/collect"] for r in rows)
    med.update(iterations_measured=len(rows), wall_s=wall, command=" ".join(cmd), final_line=res.stdout.splitlines()[-1])
    print(f"  {name:16} {med['iteration_s']:7.2f} s/iteration  collect {med['collect_s']:6.2f}  revise "
          f"{med['revise_s']:5.2f}  gae {med['gae_s']:5.2f}  ppo {med['ppo_s']:5.2f}  -> {med['fps']:,.0f} frames/s",
          flush=True)
    return med


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--game", default="SumoAnts")
    parser.add_argument("--victim", default="zoo:1")
    parser.add_argument("--batch", type=int, default=16_384)
    parser.add_argument("--iterations", type=int, default=3, help="per run, the first is warm-up")
    parser.add_argument("--layouts", nargs="+", default=["single", "multi_sync"], choices=["single", "multi_sync"])
    parser.add_argument("--games", type=int, default=32, help="games in all (multi_sync: split over the workers)")
    parser.add_argument("--physics-threads", type=int, default=2, help="single: physics threads")
    parser.add_argument("--workers", type=int, default=os.cpu_count() or 1, help="multi_sync: collector processes")
    parser.add_argument("--torch-threads", type=int, default=2, help="batched: threads of the memory / PPO updates")
    parser.add_argument("--previous-checkout", default=None, help="checkout of the release before batched games")
    parser.add_argument("--previous-envs", type=int, default=8, help="previous: sub-envs (paper: 8 x 2048)")
    parser.add_argument("--out", default=str(RESULTS))
    args = parser.parse_args()
    env = {**os.environ, "MUJOCO_GL": "egl", "PYTHONPATH": str(REPO)}
    if "TORCHRL_ERE_ZOO" not in env and args.victim.startswith("zoo:"):
        raise SystemExit("set TORCHRL_ERE_ZOO to the zoo agents directory (or pass --victim zero)")
    command = "python " + " ".join([sys.argv[0], *sys.argv[1:]])
    machine = {"platform": platform.platform(), "cpu_count": os.cpu_count(), "python": platform.python_version(),
               "load_average_1min_at_start": os.getloadavg()[0]}
    print(f"command: {command}\nmachine: {machine}", flush=True)
    raw = statistics.median(raw_rate(args.game, 2000) for _ in range(3))
    cores = os.cpu_count() or 1
    print(f"raw mj_step (single thread, frame skip + rnePostConstraint, median of 3): {raw:,.0f} steps/s; "
          f"limit {cores} x raw = {cores * raw:,.0f}")
    layouts = {
        "single": ["experiment.collector=single", "experiment.workers=1", f"experiment.games_per_worker={args.games}",
                   f"experiment.threads_per_worker={args.physics_threads}"],
        "multi_sync": ["experiment.collector=multi_sync", f"experiment.workers={args.workers}",
                       f"experiment.games_per_worker={args.games // args.workers}", "experiment.threads_per_worker=1"]}

    total = args.iterations * args.batch
    common = [f"env.name={args.game}", f"victim.spec={args.victim}", "experiment.progress_bar=false",
              "experiment.checkpoint_every=100000", f"experiment.total_frames={total}"]
    results = {}
    with tempfile.TemporaryDirectory() as tmp:
        for method, new_override, old_override in (("ppo", "revision=none", "method=ppo"), ("ere", "revision=ere", "method=ere")):
            for layout in args.layouts:
                results[f"{layout}/{method}"] = run(f"{layout} {method}", [
                    sys.executable, "-m", "torchrl_ere.train", *common, new_override,
                    f"experiment.frames_per_batch={args.batch}", *layouts[layout],
                    f"experiment.threads={args.torch_threads}"], env, Path(tmp) / f"{layout}_{method}")
            if args.previous_checkout:
                old_env = {**env, "PYTHONPATH": str(Path(args.previous_checkout).resolve())}
                results[f"previous/{method}"] = run(f"previous {method}", [
                    sys.executable, "-m", "torchrl_ere.train", *common, old_override,
                    f"experiment.num_envs={args.previous_envs}",
                    f"experiment.frames_per_env={args.batch // args.previous_envs}", "experiment.parallel=false"],
                    old_env, Path(tmp) / f"previous_{method}")
    for r in results.values():
        r["collect_fps_over_limit"] = r["collect_fps"] / (cores * raw)
        r["fps_over_limit"] = r["fps"] / (cores * raw)
    summary = {}
    for layout in [*args.layouts, *(["previous"] if args.previous_checkout else [])]:
        summary[f"ere_overhead_{layout}"] = (results[f"{layout}/ere"]["iteration_s"]
                                             / results[f"{layout}/ppo"]["iteration_s"] - 1)
        if args.previous_checkout and layout != "previous":
            for method in ("ppo", "ere"):
                summary[f"{method}_speedup_{layout}_vs_previous"] = (results[f"{layout}/{method}"]["fps"]
                                                                     / results[f"previous/{method}"]["fps"])
    machine["load_average_1min_at_end"] = os.getloadavg()[0]
    report = {"command": command, "machine": machine, "game": args.game, "victim": args.victim, "batch": args.batch,
              "raw_mj_step_per_s": raw, "physical_limit_per_s": cores * raw, "results": results, "summary": summary}
    for key, value in summary.items():
        print(f"{key}: {value:+.1%}" if "overhead" in key else f"{key}: {value:.2f}x")
    Path(args.out).parent.mkdir(parents=True, exist_ok=True)
    Path(args.out).write_text(json.dumps(report, indent=2) + "\n")
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
