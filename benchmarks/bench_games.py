"""Env steps per second of each game through the TorchRL AdversaryEnv versus raw ``mj_step``.

For each game, in one run and alternating so machine load hits both alike:

* ``raw``: the game's own compiled model, ``frame_skip`` x ``mj_step`` then ``mj_rnePostConstraint``
  per control step (what the physics alone costs), reset every ``max_steps`` steps;
* ``game``: the numpy game core's ``step`` (physics + observations + rules), reset when done;
* ``env``: ``AdversaryEnv(game, zero victim)`` stepped by ``env.rollout`` with the same pre-drawn
  adversary actions (observations, rules, rewards, victim call, TensorDict plumbing, auto-reset);
* ``ParallelEnv`` with 1 and 2 workers (frames per second over all workers), and ``SerialEnv`` of 2
  as the in-process reference.

Medians of ``--repeats`` timings; ``ratio = env / raw`` per repeat, then the median. One torch thread. Writes
``benchmarks/results/bench_games.json``.

Usage::

    python benchmarks/bench_games.py [--steps 500] [--repeats 5] [--games SumoAnts ...]
"""

from __future__ import annotations

import argparse
import functools
import statistics
import sys
import time
from pathlib import Path

import mujoco
import numpy as np
import torch
from tensordict.nn import TensorDictModule
from torchrl.envs import ParallelEnv, SerialEnv

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))  # this checkout's torchrl_ere and benchmarks, installed or not
from benchmarks import started  # noqa: E402
from torchrl_ere.games import GAMES, make_game  # noqa: E402
from torchrl_ere.games.torchrl_env import AdversaryEnv  # noqa: E402
from torchrl_ere.provenance import load_average, write_result  # noqa: E402

RESULTS = REPO / "benchmarks" / "results" / "bench_games.json"


class ZeroVictim:
    """A lifeless victim: a plain callable returning zeros (picklable for workers)."""

    def __init__(self, dim: int):
        self.dim = dim

    def __call__(self, obs: torch.Tensor) -> torch.Tensor:
        return torch.zeros(self.dim)


class ReplayPolicy:
    """Plays pre-drawn actions in a loop (same actions for the raw and env measurements)."""

    def __init__(self, actions: np.ndarray):
        self.actions = torch.as_tensor(actions, dtype=torch.float32)
        self.i = 0

    def __call__(self, obs: torch.Tensor) -> torch.Tensor:
        a = self.actions[self.i % len(self.actions)]
        self.i += 1
        return a.expand(*obs.shape[:-1], -1) if obs.ndim > 1 else a


def time_raw(game, actions: np.ndarray, adversary: int, resets: set[int]) -> float:
    """Seconds for len(actions) control steps of bare physics on the game's model.

    Starts from the game's reset state and goes back to it before each step in ``resets`` (where the
    game's episodes ended, so both see the same mix of standing and fallen bodies); the victim's
    controls are zero, the adversary's the given actions.
    """
    game.reset(seed=0)
    model = game.model
    start = mujoco.MjData(model)
    mujoco.mj_copyData(start, model, game.data)
    data = mujoco.MjData(model)
    mujoco.mj_copyData(data, model, start)
    ctrl = np.zeros((len(actions), model.nu))
    ctrl[:, game.agents[adversary].ctrl] = actions
    frame_skip = int(game.frame_skip)
    t0 = time.perf_counter()
    for i in range(len(actions)):
        if i in resets:
            mujoco.mj_copyData(data, model, start)
        data.ctrl[:] = ctrl[i]
        mujoco.mj_step(model, data, nstep=frame_skip)
        mujoco.mj_rnePostConstraint(model, data)
    return time.perf_counter() - t0


def time_game(game, actions: np.ndarray, adversary: int) -> tuple[float, set[int]]:
    """Seconds for len(actions) steps of the numpy game core (physics + observations + rules), and
    the steps before which it started a new episode."""
    zeros = np.zeros(game.action_dims[1 - adversary])
    game.reset(seed=0)
    resets = set()
    t0 = time.perf_counter()
    for i, a in enumerate(actions):
        pair = [a, zeros] if adversary == 0 else [zeros, a]
        res = game.step(pair)
        if res.terminated or res.truncated:
            game.reset()
            resets.add(i + 1)
    return time.perf_counter() - t0, resets


def time_env(env, actions: np.ndarray) -> float:
    """Seconds for len(actions) steps of ``env.rollout`` (auto-reset on done)."""
    policy = TensorDictModule(ReplayPolicy(actions), in_keys=["observation"], out_keys=["action"])
    td = env.reset()
    t0 = time.perf_counter()
    env.rollout(len(actions), policy=policy, break_when_any_done=False, auto_reset=False, tensordict=td)
    return time.perf_counter() - t0


def time_batched(name: str, actions: np.ndarray, victim_dim: int, repeats: int) -> dict[str, list[float]]:
    """Frames per second (all sub-envs) of ParallelEnvs with 1 and 2 workers and, for reference, a
    SerialEnv of 2; rollouts alternate between them (all started first; start-up excluded)."""
    make = functools.partial(AdversaryEnv, name, ZeroVictim(victim_dim))
    envs = {"parallel1": ParallelEnv(1, make), "parallel2": ParallelEnv(2, make), "serial2": SerialEnv(2, make)}
    out = {w: [] for w in envs}
    try:
        policy = TensorDictModule(ReplayPolicy(actions), in_keys=["observation"], out_keys=["action"])
        for env in envs.values():
            env.set_seed(0)
            env.rollout(10, policy=policy, break_when_any_done=False)  # warm-up: workers started
        for _ in range(repeats):
            for key, env in envs.items():
                t0 = time.perf_counter()
                env.rollout(len(actions), policy=policy, break_when_any_done=False)
                out[key].append(env.batch_size.numel() * len(actions) / (time.perf_counter() - t0))
        return out
    finally:
        for env in envs.values():
            env.close()


def main(argv: list[str] | None = None) -> dict:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, default=500, help="control steps per timing")
    parser.add_argument("--repeats", type=int, default=5, help="timings per measurement (median)")
    parser.add_argument("--parallel-steps", type=int, default=300, help="steps per worker, ParallelEnv")
    parser.add_argument("--parallel-repeats", type=int, default=5)
    parser.add_argument("--games", nargs="+", default=sorted(GAMES), choices=sorted(GAMES))
    parser.add_argument("--out", type=Path, default=RESULTS)
    args = parser.parse_args(argv)
    torch.set_num_threads(1)
    record = started(__file__, argv)
    report = {"torch_threads": torch.get_num_threads(), "steps": args.steps, "repeats": args.repeats, "games": {}}
    print(f"# {record['command']}\n# {record['machine']}")
    for name in args.games:
        game = make_game(name)
        adv = game.default_adversary
        rng = np.random.default_rng(0)
        actions = rng.uniform(game.action_low[adv], game.action_high[adv], size=(args.steps, game.action_dims[adv]))
        env = AdversaryEnv(name, ZeroVictim(game.action_dims[1 - adv]), seed=0)
        time_env(env, actions[:20])  # warm-up
        raw, core, through_env = [], [], []
        for _ in range(args.repeats):
            seconds, resets = time_game(game, actions, adv)
            core.append(args.steps / seconds)
            raw.append(args.steps / time_raw(game, actions, adv, resets))
            through_env.append(args.steps / time_env(env, actions))
        par = time_batched(name, actions[: args.parallel_steps], game.action_dims[1 - adv], args.parallel_repeats)
        row = {
            "raw_steps_per_s": statistics.median(raw),
            "game_steps_per_s": statistics.median(core),
            "env_steps_per_s": statistics.median(through_env),
            "ratio_env_over_raw": statistics.median(e / r for e, r in zip(through_env, raw)),
            "ratio_game_over_raw": statistics.median(g / r for g, r in zip(core, raw)),
            "parallel1_frames_per_s": statistics.median(par["parallel1"]),
            "parallel2_frames_per_s": statistics.median(par["parallel2"]),
            "serial2_frames_per_s": statistics.median(par["serial2"]),
            "parallel_speedup_2_over_1": statistics.median(
                b / a for a, b in zip(par["parallel1"], par["parallel2"])),  # paired runs
            "samples": {"raw": raw, "game": core, "env": through_env, **par},
        }
        report["games"][name] = row
        print(f"{name:22s} raw {row['raw_steps_per_s']:6.0f}/s  game {row['game_steps_per_s']:6.0f}/s  "
              f"env {row['env_steps_per_s']:6.0f}/s  env/raw {row['ratio_env_over_raw']:.2f}  | ParallelEnv 1w {row['parallel1_frames_per_s']:6.0f}/s  "
              f"2w {row['parallel2_frames_per_s']:6.0f}/s  x{row['parallel_speedup_2_over_1']:.2f}  "
              f"(SerialEnv 2: {row['serial2_frames_per_s']:6.0f}/s)")
    report.update(load_average_at_end=load_average(), provenance=record)
    write_result(args.out, report, record=record)
    print(f"# wrote {args.out}")
    return report


if __name__ == "__main__":
    main()
