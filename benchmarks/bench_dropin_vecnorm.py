"""What TorchRL's ``ppo_mujoco.py`` observation normalisation does to ERE's memory.

``ppo_mujoco.py`` normalises ``"observation"`` in place (``VecNorm(decay=0.99999, eps=1e-2)``, then
``ClipTransform(-10, 10)``), so a revision placed in that script learns on normalised, clipped observations
whose statistics drift while it learns; the project's own loop gives it the raw ones (the memory keeps
running normalisers of its own). Here both revisions see the same batches, of the script's env chain with a
copy of the raw observation kept before ``VecNorm``: one reads ``"observation"`` (the drop-in as written),
the other ``"observation_raw"``. After ``--train-batches`` batches, :func:`memory_accuracy` scores both on
the episodes of the next ``--heldout-batches`` (held-out: the memories are not fitted on them).

A random adversary keeps the policy fixed, so what differs is the observations alone. KickAndDefend (the
keeper against zoo kicker 1) gives decisive outcomes both ways: a random keeper wins about 1 episode in 5.

Run: ``python benchmarks/bench_dropin_vecnorm.py`` (writes ``benchmarks/results/bench_dropin_vecnorm.json``).
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import torch
from torchrl.collectors import Collector
from torchrl.envs import ClipTransform, Compose, RenameTransform, RewardSum, StepCounter, TransformedEnv, VecNorm
from torchrl.envs.utils import RandomPolicy

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))  # this checkout's torchrl_ere and benchmarks, installed or not
from benchmarks import started  # noqa: E402
from torchrl_ere import EpisodicMemory, EpisodicRewardRevision  # noqa: E402
from torchrl_ere.ere import memory_accuracy  # noqa: E402
from torchrl_ere.games import AdversaryEnv, default_adversary  # noqa: E402
from torchrl_ere.provenance import write_result  # noqa: E402
from torchrl_ere.victims import make_player  # noqa: E402

RESULTS = Path(__file__).resolve().parent / "results" / "bench_dropin_vecnorm.json"
REPORTED = ("episodes", "win_episodes", "loss_episodes", "heldout_auc", "heldout_auc_early", "heldout_auc_late",
            "heldout_r2", "heldout_corr", "heldout_win_up_frac", "heldout_loss_down_frac")


def main(argv=None) -> dict:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--game", default="KickAndDefend")
    parser.add_argument("--games", type=int, default=16)
    parser.add_argument("--steps", type=int, default=250, help="steps per game per batch")
    parser.add_argument("--train-batches", type=int, default=12)
    parser.add_argument("--heldout-batches", type=int, default=8)
    parser.add_argument("--out", type=Path, default=RESULTS)
    args = parser.parse_args(argv)
    record = started(__file__, argv)
    torch.manual_seed(0)
    adversary = default_adversary(args.game)
    victim = make_player("zoo:1", args.game, agent=1 - adversary, deterministic=False, seed=0)
    env = TransformedEnv(AdversaryEnv(args.game, victim, num_games=args.games, seed=0), Compose(
        RenameTransform(["observation"], ["observation_raw"], create_copy=True),
        VecNorm(in_keys=["observation"], decay=0.99999, eps=1e-2),  # ppo_mujoco.py's chain from here on
        ClipTransform(in_keys=["observation"], low=-10, high=10), RewardSum(), StepCounter()))
    obs_dim = env.observation_spec["observation"].shape[-1]
    revisions = {"normalised": EpisodicRewardRevision(EpisodicMemory(obs_dim)),
                 "raw": EpisodicRewardRevision(EpisodicMemory(obs_dim), observation_key="observation_raw")}
    batches = args.train_batches + args.heldout_batches
    collector = Collector(env, RandomPolicy(env.full_action_spec), frames_per_batch=args.games * args.steps,
                          total_frames=args.games * args.steps * batches, auto_register_policy_transforms=False)
    start, heldout, clipped = time.perf_counter(), [], []
    for i, batch in enumerate(collector):
        clipped.append((batch["observation"].abs() >= 10).double().mean().item())
        if i < args.train_batches:
            for revision in revisions.values():
                revision.revise(batch)
        else:
            heldout.append(batch)
    collector.shutdown()
    heldout = torch.cat(heldout, dim=1)  # [games, steps]: episodes spanning two batches come out whole
    out = {"game": args.game, "victim": "zoo:1 (stochastic)", "adversary": "random", "games": args.games,
           "frames_per_batch": args.games * args.steps, "train_batches": args.train_batches,
           "heldout_batches": args.heldout_batches, "share_of_observations_clipped": sum(clipped) / len(clipped)}
    for name, revision in revisions.items():
        accuracy = memory_accuracy(revision, heldout, refit=False)
        out[name] = {key: accuracy[f"memory/{key}"] for key in REPORTED}
        print(f"memory on {name} observations, held-out {int(out[name]['episodes'])} episodes: "
              + ", ".join(f"{key.removeprefix('heldout_')} {out[name][key]:.3f}" for key in REPORTED[3:]))
    out["seconds"] = round(time.perf_counter() - start, 1)
    write_result(args.out, out, record=record)
    print(f"{out['share_of_observations_clipped']:.2%} of normalised observation entries clipped at +-10; "
          f"{out['seconds']} s\nwrote {args.out}\nreproduce: {record['command']}")
    return out


if __name__ == "__main__":
    main()
