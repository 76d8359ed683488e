"""How old the steps are that ``RevisedCollector`` (the ERE drop-in for TorchRL's ``ppo_mujoco.py``) yields.

A batch leaves once enough episodes have finished to fill it, so its steps were collected some batches
(policy updates, one per yielded batch in a PPO loop) before it is trained. Every step carries
``("collector", "policy_version")``: the batches yielded before it was collected. Counted here, after the
first ``--skip`` batches, as the share of yielded steps 0, 1, 2 and >= 3 updates old, with the setting of
``tests/test_ppo_dropin.py``: YouShallNotPassHumans, a lifeless walker (episodes of ~100 steps) and a
random adversary, ``--games`` games, ``--batch`` steps per batch. Both routes: the revision holding
unfinished episodes (``unfinished="hold"``, the method) and training them at once with the env reward
(``unfinished="train"``); for each, also the share of trained steps whose reward was revised (the price
of freshness: a step trained before its episode ended is never revised).

Run: ``python benchmarks/bench_dropin_staleness.py`` (writes ``benchmarks/results/bench_dropin_staleness.json``).
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import torch
from torchrl.envs import Compose, RewardSum, StepCounter, TransformedEnv

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))  # this checkout's torchrl_ere and benchmarks, installed or not
from benchmarks import started  # noqa: E402
from torchrl_ere import EpisodicMemory, EpisodicRewardRevision, RevisedCollector  # noqa: E402
from torchrl_ere.ere.collector import POLICY_VERSION_KEY  # noqa: E402
from torchrl_ere.games import AdversaryEnv  # noqa: E402
from torchrl_ere.provenance import write_result  # noqa: E402

RESULTS = REPO / "benchmarks" / "results" / "bench_dropin_staleness.json"
GAME, OBS, ACT = "YouShallNotPassHumans", 380, 17


def staleness(args, unfinished: str) -> dict:
    """Shares of yielded steps by age in updates, and the share revised, after ``args.skip`` batches."""
    torch.manual_seed(0)
    env = TransformedEnv(AdversaryEnv(GAME, lambda obs: torch.zeros(obs.shape[0], ACT), num_games=args.games, seed=0),
                         Compose(RewardSum(), StepCounter()))
    revision = EpisodicRewardRevision(EpisodicMemory(OBS, hidden=8, mlp=8), k=3,
                                      unfinished=unfinished)
    collector = RevisedCollector(env, revision=revision, frames_per_batch=args.batch,
                                 total_frames=args.batch * args.batches, auto_register_policy_transforms=False)
    counts, revised = torch.zeros(4, dtype=torch.long), 0
    for i, batch in enumerate(collector):
        if i >= args.skip:
            age = (i - batch.get(POLICY_VERSION_KEY).reshape(-1)).clamp(0, 3)
            counts += torch.bincount(age, minlength=4)
            revised += int(batch.get(("ere", "revised")).sum())
    collector.shutdown()
    shares = (counts / counts.sum()).tolist()
    return {"steps_counted": int(counts.sum()), "share_by_age": dict(zip(("0", "1", "2", "3plus"), shares)),
            "revised_share": revised / int(counts.sum())}


def main(argv=None) -> dict:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--games", type=int, default=2)
    parser.add_argument("--batch", type=int, default=1000)
    parser.add_argument("--batches", type=int, default=20)
    parser.add_argument("--skip", type=int, default=2, help="first batches left out (no earlier batch to wait for)")
    parser.add_argument("--out", type=Path, default=RESULTS)
    args = parser.parse_args(argv)
    record = started(__file__, argv)
    out = {"game": GAME, "games": args.games, "batch": args.batch, "batches_counted": args.batches - args.skip}
    for unfinished in ("hold", "train"):
        out[unfinished] = staleness(args, unfinished)
        print(f"RevisedCollector (unfinished={unfinished}), {args.games} games, {args.batch} steps per batch: "
              + ", ".join(f"{s:.1%} {a} updates old" for a, s in out[unfinished]["share_by_age"].items())
              + f"; {out[unfinished]['revised_share']:.1%} of trained steps revised")
    out["provenance"] = record
    write_result(args.out, out, record=record)
    print(f"wrote {args.out}\nreproduce: {record['command']}")
    return out


if __name__ == "__main__":
    main()
