"""ERE benchmark: batched memory update vs a literal Algorithm 3, and the whole revision step.

1. Patterns per second of the memory update on the same patterns: the batched update
   (``EpisodicMemory.fit``, minibatch Adam steps, one epoch over all patterns) versus a
   literal Algorithm 3 (one forward, one backward and one Adam step per pattern). The literal loop
   is timed on a subset of the patterns and its per-pattern time extrapolated, as reported.
2. Wall time of one whole revision step (``revision(batch)``: assemble, patterns, fit (default: one
   epoch over every pattern), predict, group means, revise), and its split, on a 16,384-step ``[8, 2048]`` batch
   of 500-step episodes with 380-dim observations, in steady state (held fragments from the
   previous batch completed by this one); median of several batches; for each encoder and each memory
   ``--precisions`` (float32, bfloat16), every configuration revising the same batches in turn, with the
   fit's and the prediction's achieved GFLOP/s (the products the memory computes, counted from the layer
   sizes; backward = 2x forward) beside the rate of one large matrix product in the same precision on the
   same threads (the practical peak), measured before every batch.

Run: ``python benchmarks/bench_ere.py`` (``--help`` for sizes). Writes benchmarks/results/bench_ere.json.
"""

from __future__ import annotations

import argparse
import statistics
import sys
import time
from pathlib import Path

import torch
import torch.nn.functional as F
from tensordict import TensorDict

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))  # this checkout's torchrl_ere and benchmarks, installed or not
from benchmarks import started  # noqa: E402
from torchrl_ere.ere import EpisodicMemory, EpisodicRewardRevision  # noqa: E402
from torchrl_ere.ere.episodes import EpisodeAssembler  # noqa: E402
from torchrl_ere.ere.patterns import pattern_index  # noqa: E402
from torchrl_ere.provenance import load_average, write_result  # noqa: E402


def stream_batch(index: int, envs: int, horizon: int, episode_len: int, obs_dim: int, gen: torch.Generator):
    """Batch ``index`` of a stream from ``envs`` sub-envs, each running fixed-length episodes, out of phase."""
    t = index * horizon + torch.arange(horizon)
    offset = (torch.arange(envs) * episode_len // envs).unsqueeze(-1)
    clock = t.unsqueeze(0) + offset  # [envs, horizon]
    done = (clock % episode_len == episode_len - 1).unsqueeze(-1)
    outcome = torch.randint(-1, 2, (envs, horizon, 1), generator=gen) * done
    reward = 0.1 * torch.randn(envs, horizon, 1, generator=gen) + 1000.0 * outcome
    return TensorDict({
        "observation": torch.randn(envs, horizon, obs_dim, generator=gen),
        "action": torch.randn(envs, horizon, 8, generator=gen),
        "collector": {"traj_ids": torch.arange(envs).unsqueeze(-1) * 10**6 + clock // episode_len},
        "next": {"observation": torch.randn(envs, horizon, obs_dim, generator=gen), "reward": reward,
                 "done": done, "terminated": done, "outcome": outcome.long()},
    }, batch_size=[envs, horizon])


class PhaseTimer:
    """Times revisions' components on every call (episode assembly, patterns, fit, predict), one dict of
    phase lists per attached revision. ``pattern_index`` is a module function, wrapped once for all: it
    times into the phases of the revision named in :attr:`current`."""

    def __init__(self):
        import torchrl_ere.ere.revision as module

        self.current: dict[str, list[float]] | None = None
        module.pattern_index = self._timed("patterns", module.pattern_index)

    def _timed(self, name, fn, into=None):
        def wrapper(*a, **k):
            t0 = time.perf_counter()
            out = fn(*a, **k)
            phases = into if into is not None else self.current
            if phases is not None:
                phases[name].append(time.perf_counter() - t0)
            return out
        return wrapper

    def attach(self, revision: EpisodicRewardRevision) -> dict[str, list[float]]:
        phases: dict[str, list[float]] = {"assemble": [], "patterns": [], "fit": [], "predict": []}
        revision.assembler.split_rows = self._timed("assemble", revision.assembler.split_rows, phases)
        revision.memory.fit = self._timed("fit", revision.memory.fit, phases)
        revision.score = self._timed("predict", revision.score, phases)
        return phases


def memory_flops(memory: EpisodicMemory, patterns: int, states: int, k: int) -> dict[str, float]:
    """FLOPs of the LSTM's and the head's products in one epoch's fit (forward + backward) and in one
    prediction, over ``patterns`` patterns of ``k`` states from a table of ``states`` states, as
    :class:`EpisodicMemory` computes them: in float32 PyTorch's fused LSTM (input and hidden product at every
    position of every pattern); in bfloat16 the written-out one (no hidden product at the zero state, and in
    the prediction the input product once per state)."""
    lstm, (first, _, last) = memory.lstm, memory.head
    gates = 4 * lstm.hidden_size
    input_product, hidden_product = 2 * lstm.input_size * gates, 2 * lstm.hidden_size * gates
    head = 2 * (first.in_features * first.out_features + last.in_features * last.out_features)
    if memory.precision == "float32":
        per_pattern = k * (input_product + hidden_product) + head
        return {"fit": 3.0 * patterns * per_pattern, "predict": float(patterns * per_pattern)}
    per_pattern = (k - 1) * hidden_product + head
    return {"fit": 3.0 * patterns * (k * input_product + per_pattern),
            "predict": float(states * input_product + patterns * per_pattern)}


def matmul_peak(dtype: torch.dtype, size: int = 2048, repeats: int = 5) -> float:
    """GFLOP/s of a ``size``-square matrix product in ``dtype`` on this process's threads."""
    a, b = torch.randn(size, size, dtype=dtype), torch.randn(size, size, dtype=dtype)
    a @ b
    start = time.perf_counter()
    for _ in range(repeats):
        a @ b
    return 2 * size**3 * repeats / (time.perf_counter() - start) / 1e9


def literal_algorithm_3(memory, optimizer, patterns, targets) -> float:
    """Appendix A.4, Algorithm 3 as written: for p in P: h = M(p); MSE(h, R).backward(); step."""
    start = time.perf_counter()
    for p, r in zip(patterns, targets):
        loss = F.mse_loss(memory(p.unsqueeze(0)), r.reshape(1))
        optimizer.zero_grad(set_to_none=True)
        loss.backward()
        optimizer.step()
    return time.perf_counter() - start


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--threads", type=int, default=1, help="torch intra-op threads (default 1)")
    parser.add_argument("--obs-dim", type=int, default=380)
    parser.add_argument("--episode-len", type=int, default=500)
    parser.add_argument("--envs", type=int, default=8)
    parser.add_argument("--horizon", type=int, default=2048, help="steps per sub-env per batch")
    parser.add_argument("--k", type=int, default=3)
    parser.add_argument("--literal-subset", type=int, default=300, help="patterns timed in the literal loop")
    parser.add_argument("--repeats", type=int, default=5, help="timed revision steps (median reported)")
    parser.add_argument("--precisions", nargs="+", default=["float32", "bfloat16"], choices=["float32", "bfloat16"])
    parser.add_argument("--out", default=str(REPO / "benchmarks" / "results" / "bench_ere.json"))
    args = parser.parse_args()
    torch.set_num_threads(args.threads)
    gen = torch.Generator().manual_seed(0)
    record = started(__file__)  # the box is shared: contention shows in its load average (and at the end)
    steps = args.envs * args.horizon
    print(f"command: {record['command']}\nmachine: {record['machine']}")

    # ---- 1. memory update: batched vs literal Algorithm 3, on the same patterns
    torch.manual_seed(0)
    assembler = EpisodeAssembler()
    assembler(stream_batch(0, args.envs, args.horizon, args.episode_len, args.obs_dim, gen))
    episodes = assembler(stream_batch(1, args.envs, args.horizon, args.episode_len, args.obs_dim, gen))
    # episodes: the finished 500-step episodes of one steady-state batch, flat
    end = episodes["next", "done"].reshape(-1)
    idx = pattern_index(episodes["observation"], episodes["next", "observation"], end, args.k)
    returns = torch.zeros(idx.layout.length.numel(), dtype=torch.float64)
    returns.index_add_(0, idx.layout.episode, episodes["next", "reward"].reshape(-1).double())
    patterns, targets = idx.patterns(), returns[idx.layout.episode[idx.step]]
    n_patterns = patterns.shape[0]  # the literal loop gets them materialised, [P, k, D]
    memory = EpisodicMemory(args.obs_dim, fit_steps=2)
    memory.fit(idx.states, idx.index, targets)  # warm-up
    memory.fit_steps = None  # the default: one epoch over all patterns
    start = time.perf_counter()
    memory.fit(idx.states, idx.index, targets)
    batched_s = time.perf_counter() - start
    size = memory.fit_batch_size
    adam_steps = -(-n_patterns // size)
    batched_rate = n_patterns / batched_s

    literal = EpisodicMemory(args.obs_dim)
    literal.update_stats(idx.states, targets)
    optimizer = torch.optim.Adam(literal.parameters(), lr=1e-3)
    subset = torch.randperm(n_patterns, generator=gen)[: args.literal_subset]
    literal_algorithm_3(literal, optimizer, patterns[subset[:20]], targets[subset[:20]].float())  # warm-up
    literal_s = literal_algorithm_3(literal, optimizer, patterns[subset], targets[subset].float())
    literal_rate = subset.numel() / literal_s
    memory_update = {
        "patterns": n_patterns,
        "batched": {"minibatch": size, "adam_steps": adam_steps, "seconds": batched_s, "patterns_per_s": batched_rate},
        "literal_algorithm_3": {"timed_patterns": subset.numel(), "seconds_timed": literal_s,
                                "patterns_per_s": literal_rate,
                                "extrapolated_seconds_all_patterns": n_patterns / literal_rate},
        "speedup": batched_rate / literal_rate,
    }
    print(f"memory update on {n_patterns} patterns ({args.k} x {args.obs_dim}):")
    print(f"  batched  (minibatch {size}, {adam_steps} Adam steps = 1 epoch): {batched_s:.2f} s, "
          f"{batched_rate:,.0f} patterns/s")
    print(f"  literal Algorithm 3 (1 forward+backward+step per pattern), {subset.numel()} patterns timed: "
          f"{literal_rate:,.0f} patterns/s, extrapolated {n_patterns / literal_rate:.1f} s for all")
    print(f"  speedup: {batched_rate / literal_rate:.1f}x")

    # ---- 2. whole revision step, steady state, default settings (full-epoch fit), with its phases
    configs = [(e, p) for e in ("identity", "random_projection") for p in args.precisions]
    revisions, phases, timer = {}, {}, PhaseTimer()
    warm_up = stream_batch(0, args.envs, args.horizon, args.episode_len, args.obs_dim, gen)
    for encoder, precision in configs:
        torch.manual_seed(0)
        revision = EpisodicRewardRevision(EpisodicMemory(args.obs_dim, encoder=encoder, precision=precision), k=args.k)
        revision(warm_up.clone())
        revisions[encoder, precision], phases[encoder, precision] = revision, timer.attach(revision)
    # every configuration revises the same batches, in turn, batch after batch: a slow phase of the VM hits all
    times = {c: [] for c in configs}
    finished, patterns, peaks = [], [], {name: [] for name in args.precisions}
    for i in range(1, args.repeats + 1):
        batch = stream_batch(i, args.envs, args.horizon, args.episode_len, args.obs_dim, gen)
        for name in args.precisions:
            peaks[name].append(matmul_peak(getattr(torch, name)))
        for config in configs:
            timer.current = phases[config]
            start = time.perf_counter()
            out = revisions[config](batch.clone())
            times[config].append(time.perf_counter() - start)
        finished.append(int(out["next", "done"].sum()))
        patterns.append(out.shape[0] - max(0, args.k - 2) * finished[-1])  # min(T, T - k + 2) per episode
    results = {}
    for config in configs:
        (encoder, precision), revision, median = config, revisions[config], statistics.median(times[config])
        split = {name: statistics.median(ts) for name, ts in phases[config].items()}
        split["rest"] = median - sum(split.values())
        flops = memory_flops(revision.memory, statistics.median(patterns), out.shape[0] + statistics.median(finished),
                             args.k)
        gflops = {phase: flops[phase] / split[phase] / 1e9 for phase in ("fit", "predict")}
        peak = statistics.median(peaks[precision])
        results[f"{encoder}/{precision}"] = {
            "encoder": encoder, "precision": precision, "median_s": median, "times_s": times[config],
            "phases_median_s": split, "us_per_frame": 1e6 * median / steps,
            "gflop": {phase: value / 1e9 for phase, value in flops.items()}, "gflop_per_s": gflops,
            "matmul_peak_gflop_per_s": peak, "speedup_over_float32": statistics.median(
                a / b for a, b in zip(times[encoder, "float32"], times[config])) if (encoder, "float32") in times else None,
            "finished_episodes": finished, "steps_out": out.shape[0], "patterns": statistics.median(patterns),
            "fit_steps": "one epoch" if revision.memory.fit_steps is None else revision.memory.fit_steps,
            "fit_batch_size": revision.memory.fit_batch_size, "held_steps": revision.held_steps}
        print(f"revision step, {steps} steps [{args.envs}, {args.horizon}], {args.episode_len}-step episodes, "
              f"encoder={encoder}, {precision}: median {median:.2f} s over {args.repeats} "
              f"({1e6 * median / steps:.0f} us/frame; ~{statistics.median(finished)} episodes "
              f"finished per batch); phases: " + ", ".join(f"{k} {v:.3f} s" for k, v in split.items())
              + f"; fit {gflops['fit']:.0f} GFLOP/s, predict {gflops['predict']:.0f} GFLOP/s "
              f"(a {precision} matrix product: {peak:.0f})")

    report = {"torch_threads": torch.get_num_threads(), "obs_dim": args.obs_dim, "k": args.k,
              "batch_steps": steps, "episode_len": args.episode_len, "memory_update": memory_update,
              "revision_step": results, "load_average_at_end": load_average()}
    write_result(args.out, report, record=record)
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
