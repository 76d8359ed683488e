"""ERE's overhead per training iteration: method=ere versus method=ppo, side by side in one run.

Both methods run the real loop (``torchrl_ere.training.train``) on the same game, victim, batch and
seed, alternating ere / ppo for ``--repeats`` rounds; every iteration's wall time and its split into
collection, revision, GAE and PPO updates comes from the loop's own ``time/`` metrics. Reports medians
over iterations (the first iteration of each run is warm-up and left out) and the ratio ere / ppo
(the paper's Table 2 reports +8-20%).

    python benchmarks/bench_overhead.py [--iterations 4] [--repeats 2] [--num-envs 2] [--frames-per-env 2048]
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import statistics
import sys
import tempfile
import time
from pathlib import Path

os.environ.setdefault("MUJOCO_GL", "egl")
sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # runnable from a checkout without installing

import torch  # noqa: E402

from torchrl_ere.training import TrainConfig, train  # noqa: E402
from torchrl_ere.ere.config import RevisionConfig  # noqa: E402
from torchrl_ere.games.config import EnvConfig  # noqa: E402
from torchrl_ere.training.config import ExperimentConfig  # noqa: E402
from torchrl_ere.victims.config import VictimConfig  # noqa: E402
from torchrl_ere.training.metrics import read_metrics  # noqa: E402

PHASES = ("time/collect", "time/revise", "time/gae", "time/ppo", "time/iteration")
RESULTS = Path(__file__).resolve().parent / "results" / "bench_overhead.json"


def config(method: str, args) -> TrainConfig:
    return TrainConfig(
        env=EnvConfig(name=args.game),
        victim=VictimConfig(spec=args.victim),
        revision=RevisionConfig(name=method if method == "ere" else "none", mode="two_case" if method == "ere" else "none"),
        experiment=ExperimentConfig(total_frames=args.iterations * args.num_envs * args.frames_per_env,
                                    num_envs=args.num_envs, frames_per_env=args.frames_per_env,
                                    parallel=args.parallel, checkpoint_every=10_000, progress_bar=False),
        seed=args.seed)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--game", default="SumoAnts")
    parser.add_argument("--victim", default=None, help="default zoo:1 when TORCHRL_ERE_ZOO is set, else zero")
    parser.add_argument("--iterations", type=int, default=4)
    parser.add_argument("--repeats", type=int, default=2)
    parser.add_argument("--num-envs", type=int, default=2)
    parser.add_argument("--frames-per-env", type=int, default=2048)
    parser.add_argument("--parallel", action="store_true")
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args()
    args.victim = args.victim or ("zoo:1" if os.environ.get("TORCHRL_ERE_ZOO") else "zero")
    torch.set_num_threads(1)

    rows: dict[str, list[dict]] = {"ere": [], "ppo": []}
    wall: dict[str, list[float]] = {"ere": [], "ppo": []}
    with tempfile.TemporaryDirectory() as tmp:
        for repeat in range(args.repeats):
            for method in ("ere", "ppo"):
                run = Path(tmp) / f"{method}{repeat}"
                t0 = time.perf_counter()
                train(config(method, args), run)
                wall[method].append(time.perf_counter() - t0)
                rows[method] += read_metrics(run / "metrics.jsonl")[1:]  # first iteration: warm-up

    result = {"command": "python " + " ".join(sys.argv), "machine": {
        "platform": platform.platform(), "processor": platform.processor(), "cpu_count": os.cpu_count(),
        "torch_threads": torch.get_num_threads(), "python": platform.python_version(), "torch": torch.__version__},
        "game": args.game, "victim": args.victim, "batch": args.num_envs * args.frames_per_env,
        "num_envs": args.num_envs, "parallel": args.parallel, "seed": args.seed,
        "iterations_per_run": args.iterations, "repeats": args.repeats, "methods": {}}
    for method, method_rows in rows.items():
        med = {k.split("/")[1] + "_s": statistics.median(r[k] for r in method_rows) for k in PHASES}
        med["share"] = {k.split("/")[1]: statistics.median(r[k] / r["time/iteration"] for r in method_rows)
                        for k in PHASES[:-1]}
        med["non_collection_s"] = statistics.median(r["time/iteration"] - r["time/collect"] for r in method_rows)
        med["iterations_measured"] = len(method_rows)
        med["trained_frames_mean"] = statistics.fmean(r["train/trained_frames"] for r in method_rows)
        med["run_wall_s"] = wall[method]
        med["per_iteration"] = [{k.split("/")[1]: r[k] for k in PHASES} for r in method_rows]
        result["methods"][method] = med
    ere, ppo = result["methods"]["ere"], result["methods"]["ppo"]
    result["overhead_iteration"] = ere["iteration_s"] / ppo["iteration_s"] - 1
    # Collection is most of an iteration and shares the CPU with whatever else runs: its noise can swamp
    # the difference of medians. ERE's own extra work is the revision step, timed alone:
    result["overhead_revision"] = ere["revise_s"] / ppo["iteration_s"]
    # ... and all of ERE's extra work (revision, GAE/PPO on its batch, bookkeeping): the difference of
    # the medians of non-collection time, relative to a PPO iteration.
    result["overhead_added_work"] = (ere["non_collection_s"] - ppo["non_collection_s"]) / ppo["iteration_s"]
    result["overhead_excluding_collection"] = ere["non_collection_s"] / ppo["non_collection_s"] - 1
    RESULTS.parent.mkdir(parents=True, exist_ok=True)
    RESULTS.write_text(json.dumps(result, indent=2) + "\n")

    print(f"command: {result['command']}")
    print(f"machine: {result['machine']}")
    print(f"{args.game} vs {args.victim}, batch {result['batch']} ({args.num_envs} envs, "
          f"{'ParallelEnv' if args.parallel else 'SerialEnv'}), {len(rows['ere'])} + {len(rows['ppo'])} iterations")
    print(f"{'':6}{'iteration':>11}{'collect':>10}{'revise':>10}{'gae':>9}{'ppo':>9}  trained frames")
    for method in ("ere", "ppo"):
        m = result["methods"][method]
        print(f"{method:6}{m['iteration_s']:10.2f}s{m['collect_s']:9.2f}s{m['revise_s']:9.2f}s{m['gae_s']:8.3f}s"
              f"{m['ppo_s']:8.2f}s  {m['trained_frames_mean']:.0f}")
    print(f"ERE overhead per iteration: {100 * result['overhead_iteration']:+.1f}% (ratio of medians; paper Table 2: "
          f"+8-20%)")
    print(f"ERE's added work (median non-collection time, ere - ppo): {100 * result['overhead_added_work']:+.1f}% of a "
          f"PPO iteration; revision step alone: {100 * result['overhead_revision']:+.1f}%; non-collection time ere/ppo: "
          f"{100 * result['overhead_excluding_collection']:+.1f}%")
    print(f"wrote {RESULTS}")


if __name__ == "__main__":
    main()
