"""Does a replay measure what training pays for its physics? In-run CPU time and a replay of the same states.

Three references of the physics' cost per step had disagreed on this VM (issue: the study at the machine's
limit): ``bench_training.py``'s whole-episode replay, an independent replay, and the in-run CPU time training
logs (``time/physics``). This script measures the in-run one and a replay of exactly the states it stepped,
in the same process on the same thread, in alternating blocks, so that a VM whose speed drifts over minutes
moves both alike:

* ``in_run``: ``Physics.cpu_seconds`` (each thread's CPU clock around ``frame_skip`` x ``mj_step`` +
  ``mj_rnePostConstraint``) over a block of ``--block`` env steps of ``--games`` games (random adversary
  actions against the victim, resets included), per game-step;
* ``replay``: every step of that block replayed from its recorded integration state (``mj_setState``,
  warm start included) into the env's own ``MjData``, timed with the same CPU clock around the same calls.

The median ratio replay / in-run over ``--blocks`` blocks says whether replaying a state costs what stepping
it costs in the run. (It does, within a few percent: the disagreement came from references taken minutes apart
on a VM whose speed drifts by up to 1.7x, from wall-clock timing under load, and from the states: random
actions against training's policy.)

Run: ``python benchmarks/bench_reference.py`` (about a minute per game; writes
``benchmarks/results/bench_reference.json``).
"""

from __future__ import annotations

import argparse
import statistics
import sys
import time
from pathlib import Path

import mujoco
import numpy as np
import torch

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))
from benchmarks import started  # noqa: E402
from benchmarks.bench_batched import _adversary_env, replay_step  # noqa: E402
from torchrl_ere.provenance import write_result  # noqa: E402


def blocks_of(game: str, games: int, block: int, blocks: int, victim: str) -> list[dict[str, float]]:
    """Per block: in-run and replay CPU microseconds per game-step on the same states."""
    env, actions, _ = _adversary_env(game, games, 1, games * (block * blocks + 3), victim)
    physics, spec = env.game.physics, mujoco.mjtState.mjSTATE_INTEGRATION
    models, frame_skip, size = physics.models, env.game.frame_skip, mujoco.mj_stateSize(physics.models[0], spec)
    td, t = env.reset(), 0
    for t in range(3):  # past the first reset
        _, td = env.step_and_maybe_reset(td.set("action", actions[t]))
    rows = []
    for _ in range(blocks):
        recorded, cpu_before = [], physics.cpu_seconds
        for _ in range(block):
            states = np.empty((games, size))
            for i in range(games):
                mujoco.mj_getState(models[i], physics.datas[i], states[i], spec)
            radii = np.stack([m.geom_size.copy() for m in models])  # Sumo's ring radius changes at resets
            t += 1
            _, td = env.step_and_maybe_reset(td.set("action", actions[t]))
            recorded.append((states, physics.ctrl.copy(), radii))
        in_run = (physics.cpu_seconds - cpu_before) / (block * games)
        now = np.empty((games, size))
        for i in range(games):
            mujoco.mj_getState(models[i], physics.datas[i], now[i], spec)
        spent = sum(replay_step(m, d, states[i], ctrl[i], radii[i], frame_skip, time.thread_time)
                    for states, ctrl, radii in recorded for i, (m, d) in enumerate(zip(models, physics.datas)))
        for i in range(games):  # the env goes on from where it was
            mujoco.mj_setState(models[i], physics.datas[i], now[i], spec)
        rows.append({"in_run_us": 1e6 * in_run, "replay_us": 1e6 * spent / (block * games)})
    env.game.close()
    return rows


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--games-names", nargs="+", default=["SumoAnts", "YouShallNotPassHumans"])
    parser.add_argument("--victim", default="zoo:1")
    parser.add_argument("--games", type=int, default=8, help="games stepped together")
    parser.add_argument("--block", type=int, default=250, help="env steps per block")
    parser.add_argument("--blocks", type=int, default=5)
    parser.add_argument("--out", default=str(REPO / "benchmarks" / "results" / "bench_reference.json"))
    args = parser.parse_args()
    torch.set_num_threads(1)
    record = started(__file__)
    print(f"command: {record['command']}\nmachine: {record['machine']}")
    results = {}
    for game in args.games_names:
        rows = blocks_of(game, args.games, args.block, args.blocks, args.victim)
        ratio = statistics.median(r["replay_us"] / r["in_run_us"] for r in rows)
        results[game] = {"blocks": rows, "median_replay_over_in_run": ratio,
                         "in_run_us_median": statistics.median(r["in_run_us"] for r in rows)}
        print(f"{game}: " + "; ".join(f"in-run {r['in_run_us']:.0f} / replay {r['replay_us']:.0f}" for r in rows)
              + f" us per game-step; replay / in-run median {ratio:.3f}", flush=True)
    write_result(args.out, {"games": args.games, "block_steps": args.block, "victim": args.victim,
                            "results": results}, record=record)
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
