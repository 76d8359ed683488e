"""End-to-end training speed: PPO and ERE at the paper's batch, layouts side by side, against the physical limit.

Runs the real training command (``python -m torchrl_ere.train``) for a few iterations of
``--batch`` frames (default 16,384, the paper's) per configuration, side by side in one run, and
reads the per-iteration split (collect / revise / GAE / PPO) from each run's ``metrics.jsonl``. The
iterations in which the games play their first ``--warmup-steps`` steps are left out, so every
configuration is measured on whole episodes in steady state (ERE's revision included: its held
fragments have reached their steady size). Configurations, PPO and ERE each, for every game count
in ``--games``:

* ``single``: this checkout, the games in the training process on ``--physics-threads`` threads
  (``experiment.collector=single``, the default layout), ``--torch-threads`` for the updates;
* ``multi_sync``: this checkout, ``--workers`` collector processes (default: one per core) with
  ``games / workers`` games each on one physics thread (``experiment.collector=multi_sync``);
* ``baseline`` (with ``--baseline-checkout DIR``): the ``single`` command on another checkout, e.g. the
  commit before a change (``git worktree add /tmp/before <commit>``).

The physical limit, measured in the same run: cores x the single-thread raw rate of ``frame skip x
mj_step + mj_rnePostConstraint`` replayed on states the game visits against the run's victim
(``bench_batched.own_states_rate``, random adversary actions). Two references are printed and stored:

* ``whole_episode`` (the one ratios use): ``--reference-games`` games over ``--reference-steps`` steps
  each, so every game plays through whole episodes (resets included);
* ``landing``: the first ``--landing-steps`` steps after all games reset together, the most expensive
  phase of an episode on some CPUs and the cheapest on others; a reference taken there alone misstates
  every ratio.

Run: ``python benchmarks/bench_training.py --games 32 128 --baseline-checkout /tmp/before`` (``--help``).
Writes ``benchmarks/results/bench_training.json``.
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
from benchmarks.bench_batched import own_states_rate  # noqa: E402  (the same physical reference as the env benchmark)
from torchrl_ere.provenance import load_average, write_result  # noqa: E402

RESULTS = REPO / "benchmarks" / "results" / "bench_training.json"
PHASES = ("time/collect", "time/revise", "time/gae", "time/ppo", "time/iteration")


def run(name: str, cmd: list[str], env: dict, out_dir: Path, warmup: int) -> dict:
    """One training run; medians over its iterations after the first ``warmup``."""
    out_dir.mkdir(parents=True, exist_ok=True)
    start = time.perf_counter()
    res = subprocess.run(cmd + [f"hydra.run.dir={out_dir}"], cwd=out_dir, env=env, capture_output=True, text=True)
    wall = time.perf_counter() - start
    if res.returncode != 0:
        raise SystemExit(f"{name} failed:\n{res.stdout[-3000:]}\n{res.stderr[-3000:]}")
    rows = [json.loads(line) for line in (out_dir / "metrics.jsonl").read_text().splitlines()][warmup:]
    med = {k.split("/")[1] + "_s": statistics.median(r[k] for r in rows) for k in PHASES}
    med["fps"] = statistics.median(r["time/fps"] for r in rows)
    med["collect_fps"] = statistics.median(r["train/frames"] / r["train/iteration"] / r["time/collect"] for r in rows)
    for key in ("train/stale_0", "train/stale_1", "train/stale_2", "train/stale_3plus", "train/mean_age"):
        if key in rows[0]:  # share of trained steps collected that many updates before (this checkout only)
            med[key.split("/")[1]] = statistics.fmean(r[key] for r in rows)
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
    parser.add_argument("--iterations", type=int, default=3, help="measured iterations per run, after the warm-up")
    parser.add_argument("--warmup-steps", type=int, default=600,
                        help="steps every game plays before the measured iterations (past its first episode: the "
                             "physics of the first steps after a reset costs differently from the rest)")
    parser.add_argument("--layouts", nargs="+", default=["single", "multi_sync"], choices=["single", "multi_sync"])
    parser.add_argument("--games", type=int, nargs="+", default=[32], help="games in all (multi_sync: split over the workers)")
    parser.add_argument("--methods", nargs="+", default=["ppo", "ere"], choices=["ppo", "ere", "ere_fresh"])
    parser.add_argument("--physics-threads", type=int, default=2, help="single: physics threads")
    parser.add_argument("--workers", type=int, default=os.cpu_count() or 1, help="multi_sync: collector processes")
    parser.add_argument("--torch-threads", type=int, default=2, help="threads of the memory / PPO updates")
    parser.add_argument("--baseline-checkout", default=None, help="another checkout to run the single layout on")
    parser.add_argument("--baseline-games", type=int, nargs="*", default=None,
                        help="game counts to run the baseline at (default: all of --games)")
    parser.add_argument("--reference-games", type=int, default=8)
    parser.add_argument("--reference-steps", type=int, default=1000, help="steps per game of the whole-episode reference")
    parser.add_argument("--landing-steps", type=int, default=31)
    parser.add_argument("--set", nargs="*", default=[], help="extra overrides for every run")
    parser.add_argument("--out", default=str(RESULTS))
    args = parser.parse_args()
    env = {**os.environ, "MUJOCO_GL": "egl", "PYTHONPATH": str(REPO)}
    if "TORCHRL_ERE_ZOO" not in env and args.victim.startswith("zoo:"):
        raise SystemExit("set TORCHRL_ERE_ZOO to the zoo agents directory (or pass --victim zero)")
    record = started(__file__)
    print(f"command: {record['command']}\nmachine: {record['machine']}", flush=True)
    cores = os.cpu_count() or 1
    references = {
        "whole_episode": own_states_rate(args.game, args.reference_games, 1,
                                         args.reference_games * args.reference_steps, victim=args.victim),
        "landing": own_states_rate(args.game, 32, 1, 32 * args.landing_steps, victim=args.victim)}
    raw = references["whole_episode"]
    print(f"raw mj_step rate (one thread, frame skip + rnePostConstraint, on the game's states vs {args.victim}): "
          f"whole episodes ({args.reference_games} games x {args.reference_steps} steps) {raw:,.0f} steps/s, "
          f"landing (32 games x {args.landing_steps} steps after a common reset) {references['landing']:,.0f} steps/s; "
          f"limit {cores} x whole-episode raw = {cores * raw:,.0f}", flush=True)

    def layout(name: str, games: int) -> list[str]:
        if name == "multi_sync":
            return ["experiment.collector=multi_sync", f"experiment.workers={args.workers}",
                    f"experiment.games_per_worker={games // args.workers}", "experiment.threads_per_worker=1"]
        return ["experiment.collector=single", "experiment.workers=1", f"experiment.games_per_worker={games}",
                f"experiment.threads_per_worker={args.physics_threads}"]

    common = [f"env.name={args.game}", f"victim.spec={args.victim}", "experiment.progress_bar=false",
              "experiment.checkpoint_every=100000", f"experiment.frames_per_batch={args.batch}",
              f"experiment.threads={args.torch_threads}", *args.set]
    checkouts = {name: None for name in args.layouts}
    if args.baseline_checkout:
        checkouts["baseline"] = str(Path(args.baseline_checkout).resolve())
    results = {}
    with tempfile.TemporaryDirectory() as tmp:
        for games in args.games:
            warmup = max(1, -(-args.warmup_steps * games // args.batch))  # iterations
            total = [f"experiment.total_frames={(warmup + args.iterations) * args.batch}"]
            for method in args.methods:
                for name, checkout in checkouts.items():
                    if name == "baseline" and args.baseline_games is not None and games not in args.baseline_games:
                        continue
                    run_env = env if checkout is None else {**env, "PYTHONPATH": checkout}
                    key = f"{name}/{method}/N{games}"
                    results[key] = run(key, [sys.executable, "-m", "torchrl_ere.train", *common, *total,
                                             f"method={method}", *layout("single" if name == "baseline" else name, games)],
                                       run_env, Path(tmp) / key.replace("/", "_"), warmup)
    for r in results.values():
        r["collect_fps_over_limit"] = r["collect_fps"] / (cores * raw)
        r["fps_over_limit"] = r["fps"] / (cores * raw)
    summary = {}
    for games in args.games:
        for name in checkouts:
            for m in ("ere", "ere_fresh"):
                if all(f"{name}/{x}/N{games}" in results for x in ("ppo", m)):
                    ppo, ere = results[f"{name}/ppo/N{games}"], results[f"{name}/{m}/N{games}"]
                    summary[f"{m}_overhead_{name}_N{games}"] = ere["iteration_s"] / ppo["iteration_s"] - 1
                    summary[f"{m}_step_share_{name}_N{games}"] = ((ere["revise_s"] + ere["gae_s"] - ppo["gae_s"])
                                                                   / ppo["iteration_s"])
            if name != "baseline" and f"baseline/{args.methods[0]}/N{games}" in results:
                for m in args.methods:
                    summary[f"{m}_speedup_{name}_vs_baseline_N{games}"] = (results[f"{name}/{m}/N{games}"]["fps"]
                                                                          / results[f"baseline/{m}/N{games}"]["fps"])
    report = {"game": args.game, "victim": args.victim, "batch": args.batch,
              "raw_references_per_s": references, "raw_mj_step_per_s": raw, "physical_limit_per_s": cores * raw,
              "baseline_checkout": args.baseline_checkout, "results": results, "summary": summary,
              "load_average_at_end": load_average()}
    print(f"{'run':22} {'frames/s':>9} {'of limit':>9}")
    for key, r in results.items():
        print(f"{key:22} {r['fps']:9,.0f} {r['fps_over_limit']:9.2f}")
    for key, value in summary.items():
        print(f"{key}: {value:+.1%}" if "overhead" in key or "share" in key else f"{key}: {value:.2f}x")
    write_result(args.out, report, record=record)
    print(f"wrote {args.out}\nreproduce: {record['command']}")


if __name__ == "__main__":
    main()
