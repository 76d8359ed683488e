"""NECSA benchmark: wall time of one revision step (``NecsaRevision``) on a 16,384-step batch.

The batch is bench_ere's stream: ``[8, 2048]`` steps of 500-step episodes with 380-dim observations
(the humanoid games' width), random, so nearly every pattern is new and the table grows by ~16k
patterns per batch (the worst case for the table). Timed per batch after ``--warmup`` batches, for
NECSA's default (the 24-wide random projection) and without the projection (keys hashed over all
380 entries); median of ``--repeats`` batches, with the table size at the end.

Run: ``python benchmarks/bench_necsa.py`` (``--help`` for sizes). Writes benchmarks/results/bench_necsa.json.
"""

from __future__ import annotations

import argparse
import statistics
import sys
import time
from pathlib import Path

import torch

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))  # this checkout's torchrl_ere and benchmarks, installed or not
from benchmarks import started  # noqa: E402
from benchmarks.bench_ere import stream_batch  # noqa: E402
from torchrl_ere.ere import NecsaConfig, NecsaRevision  # noqa: E402
from torchrl_ere.provenance import load_average, write_result  # noqa: E402


def time_revision(necsa: NecsaConfig, args) -> dict:
    revision = NecsaRevision(necsa.make(args.obs_dim), k=args.k, eps=0.2, scale=necsa.scale)
    gen = torch.Generator().manual_seed(0)
    times, steps = [], []
    for i in range(args.warmup + args.repeats):
        batch = stream_batch(i, args.envs, args.horizon, args.episode_len, args.obs_dim, gen)
        t0 = time.perf_counter()
        out = revision(batch)
        elapsed = time.perf_counter() - t0
        if i >= args.warmup:
            times.append(elapsed)
            steps.append(out.batch_size.numel())
    return {"median_s": statistics.median(times), "times_s": times, "revised_steps": steps,
            "patterns_stored": revision.memory.size, "projection": revision.memory.abstraction.projection is not None,
            "abstract_dim": revision.memory.abstraction.dim}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--threads", type=int, default=1, help="torch intra-op threads (default 1)")
    parser.add_argument("--obs-dim", type=int, default=380)
    parser.add_argument("--episode-len", type=int, default=500)
    parser.add_argument("--envs", type=int, default=8)
    parser.add_argument("--horizon", type=int, default=2048, help="steps per sub-env per batch")
    parser.add_argument("--k", type=int, default=3)
    parser.add_argument("--warmup", type=int, default=2, help="untimed batches first (the table fills)")
    parser.add_argument("--repeats", type=int, default=5, help="timed batches (median reported)")
    parser.add_argument("--out", default=str(REPO / "benchmarks" / "results" / "bench_necsa.json"))
    args = parser.parse_args()
    record = started(__file__)
    torch.set_num_threads(args.threads)
    results = {
        "default (projection to 24)": time_revision(NecsaConfig(), args),
        "no projection (380 entries hashed)": time_revision(NecsaConfig(proj_dim=None), args),
    }
    report = {"batch_steps": args.envs * args.horizon, "obs_dim": args.obs_dim, "episode_len": args.episode_len,
              "k": args.k, "threads": args.threads, "results": results, "load_average_at_end": load_average()}
    out = write_result(args.out, report, record=record)
    for name, r in results.items():
        print(f"{name}: {1000 * r['median_s']:.1f} ms per {args.envs * args.horizon}-step batch "
              f"(median of {args.repeats}; {r['patterns_stored']} patterns stored)")
    print(f"load average {record['machine']['load_average']} -> {report['load_average_at_end']}; wrote {out}")
    print(f"reproduce: {record['command']}")


if __name__ == "__main__":
    main()
