"""How old the steps are that ``RevisedCollector`` (the ERE drop-in for TorchRL's ``ppo_mujoco.py``) yields.

A batch leaves once enough episodes have finished to fill it, so its steps were collected some batches
(policy updates, one per yielded batch in a PPO loop) before it is trained. Every step carries
``("collector", "policy_version")``: the batches yielded before it was collected. Counted here, after the
first ``--skip`` batches, as the share of yielded steps 0, 1, 2 and >= 3 updates old, with the setting of
``tests/test_ppo_dropin.py``: YouShallNotPassHumans, a lifeless walker (episodes of ~100 steps) and a
random adversary, ``--games`` games, ``--batch`` steps per batch.

Run: ``python benchmarks/bench_dropin_staleness.py`` (writes ``benchmarks/results/bench_dropin_staleness.json``).
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import torch
from torchrl.envs import Compose, RewardSum, StepCounter, TransformedEnv

from torchrl_ere import EpisodicMemory, EpisodicRewardRevision, RevisedCollector
from torchrl_ere.ere.collector import POLICY_VERSION_KEY
from torchrl_ere.games import AdversaryEnv

RESULTS = Path(__file__).resolve().parent / "results" / "bench_dropin_staleness.json"
GAME, OBS, ACT = "YouShallNotPassHumans", 380, 17


def main(argv=None) -> dict:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--games", type=int, default=2)
    parser.add_argument("--batch", type=int, default=1000)
    parser.add_argument("--batches", type=int, default=20)
    parser.add_argument("--skip", type=int, default=2, help="first batches left out (no earlier batch to wait for)")
    parser.add_argument("--out", type=Path, default=RESULTS)
    args = parser.parse_args(argv)
    torch.manual_seed(0)
    env = TransformedEnv(AdversaryEnv(GAME, lambda obs: torch.zeros(obs.shape[0], ACT), num_games=args.games, seed=0),
                         Compose(RewardSum(), StepCounter()))
    revision = EpisodicRewardRevision(EpisodicMemory(OBS, hidden=8, mlp=8), k=3)
    collector = RevisedCollector(env, revision=revision, frames_per_batch=args.batch,
                                 total_frames=args.batch * args.batches, auto_register_policy_transforms=False)
    counts = torch.zeros(4, dtype=torch.long)
    for i, batch in enumerate(collector):
        if i >= args.skip:
            age = (i - batch.get(POLICY_VERSION_KEY).reshape(-1)).clamp(0, 3)
            counts += torch.bincount(age, minlength=4)
    collector.shutdown()
    shares = (counts / counts.sum()).tolist()
    command = "python benchmarks/bench_dropin_staleness.py " + " ".join(argv if argv is not None else sys.argv[1:])
    out = {"command": command.strip(), "game": GAME, "games": args.games, "batch": args.batch,
           "batches_counted": args.batches - args.skip, "steps_counted": int(counts.sum()),
           "share_by_age": dict(zip(("0", "1", "2", "3plus"), shares))}
    print(f"RevisedCollector, {args.games} games, {args.batch} steps per batch: "
          + ", ".join(f"{s:.1%} {a} updates old" for a, s in out["share_by_age"].items()))
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(out, indent=2) + "\n")
    print(f"wrote {args.out}\nreproduce: {out['command']}")
    return out


if __name__ == "__main__":
    main()
