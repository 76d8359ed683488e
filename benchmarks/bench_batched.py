"""Env steps per second of N games in one process, against the physics limit of the machine.

For each game, N in ``--games-per-env`` and threads in ``--threads``, in one run and interleaved so
machine load hits all alike (the reference is re-measured right before each (N, threads) pair):

* ``raw``: one game's trajectories (random actions, reset by the rules) replayed with nothing but
  ``frame_skip`` x ``mj_step`` then ``mj_rnePostConstraint`` per control step on one thread: the
  physical limit per core for the states the games visit;
* ``core``: ``make_game(name, num_games=N, threads=T)``: ``step_games`` with pre-drawn random actions
  (physics + observations + rules), finished games reset;
* ``env``: ``AdversaryEnv(name, zoo victim, num_games=N, threads=T)`` stepped as a collector steps it
  (``step_and_maybe_reset``) with pre-drawn random adversary actions; the zoo victim (deterministic)
  is called once per step for all games; ``ZeroPlayer`` if ``TORCHRL_ERE_ZOO`` is unset.

Rates are env steps (frames) per second over all N games; ``ratio = rate / (T x raw)`` per repeat,
then the median over repeats. One torch thread.

``--own-states`` adds a second reference per (N, threads): ``own``, the single-thread raw rate of the
very states the ``env`` measurement visits (each game's full integration state before each step and that
step's controls, recorded in an untimed rerun of the same seeded run, then replayed through
``mj_step`` x frame skip + ``mj_rnePostConstraint`` one by one, checked to reproduce the env's next state bit
for bit). Physics costs depend on the states
(a standing zoo victim against a flailing adversary touches more than two random players), so
``env / (T x own)`` is the share of the physical limit of that exact workload. Writes ``benchmarks/results/bench_batched.json``.

Usage::

    python benchmarks/bench_batched.py [--quick] [--repeats 3] [--frames 2000] [--games SumoAnts ...]
"""

from __future__ import annotations

import argparse
import os
import statistics
import sys
import time
from pathlib import Path

import mujoco
import numpy as np
import torch

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))  # this checkout's torchrl_ere and benchmarks, installed or not
from benchmarks import started  # noqa: E402
from torchrl_ere.games import GAME_NAMES, AdversaryEnv, make_game  # noqa: E402
from torchrl_ere.games.registry import default_adversary  # noqa: E402
from torchrl_ere.provenance import load_average, write_result  # noqa: E402

RESULTS = REPO / "benchmarks" / "results" / "bench_batched.json"


def raw_rate(name: str, frames: int) -> float:
    """Physics alone on one thread: replays one game's trajectories (random actions, reset by the
    rules, as the core plays them) with nothing but ``mj_step`` x frame skip + ``mj_rnePostConstraint``.

    Replaying matters: a game's physics costs depend on its states (contacts, PGS iterations), and
    episodes reset by the rules spend more time in the air than one endless fallen episode."""
    game = make_game(name, seed=0)
    m, d = game.model, game.data
    rng = np.random.default_rng(1)
    game.reset()
    starts, ctrls = {0: (d.qpos.copy(), d.qvel.copy(), m.geom_size.copy())}, []
    for t in range(frames):
        res = game.step([rng.uniform(-1, 1, a) for a in game.action_dims])
        ctrls.append(d.ctrl.copy())
        if res.terminated or res.truncated:
            game.reset()
            starts[t + 1] = (d.qpos.copy(), d.qvel.copy(), m.geom_size.copy())
    elapsed = 0.0
    for t, ctrl in enumerate(ctrls):
        if t in starts:  # untimed: the state the game reset to
            qpos, qvel, geom_size = starts[t]
            mujoco.mj_resetData(m, d)
            m.geom_size[:] = geom_size
            d.qpos[:], d.qvel[:] = qpos, qvel
            mujoco.mj_forward(m, d)
        start = time.perf_counter()
        d.ctrl[:] = ctrl
        mujoco.mj_step(m, d, game.frame_skip)
        mujoco.mj_rnePostConstraint(m, d)
        elapsed += time.perf_counter() - start
    return frames / elapsed


def core_rate(name: str, n: int, threads: int, frames: int) -> float:
    game = make_game(name, num_games=n, threads=threads, seed=0)
    steps = max(2, frames // n)
    rng = np.random.default_rng(1)
    actions = [rng.uniform(-1, 1, (steps, n, a)) for a in game.action_dims]
    game.reset_games()
    start = time.perf_counter()
    for t in range(steps):
        res = game.step_games([a[t] for a in actions])
        done = res.terminated | res.truncated
        if done.any():
            game.reset_games(done)
    rate = steps * n / (time.perf_counter() - start)
    game.close()
    return rate


def own_states_rate(name: str, n: int, threads: int, frames: int, victim: str | None = None) -> float:
    """Single-thread raw rate of the states ``env_rate(name, n, threads, frames)`` visits (see module doc);
    ``victim``: a player spec (e.g. ``"zoo:1"``, stochastic) instead of the last zoo version, deterministic."""
    env, actions, steps = _adversary_env(name, n, threads, frames, victim)
    physics, spec = env.game.physics, mujoco.mjtState.mjSTATE_INTEGRATION  # physics + applied forces, mocap, eq
    size = mujoco.mj_stateSize(physics.models[0], spec)
    td = env.reset()
    for t in range(3):
        _, td = env.step_and_maybe_reset(td.set("action", actions[t]))
    recorded = []
    for t in range(3, steps + 3):
        before = np.empty((n, size))
        for i in range(n):
            mujoco.mj_getState(physics.models[i], physics.datas[i], before[i], spec)
        sizes = np.stack([m.geom_size.copy() for m in physics.models])  # Sumo's ring radius changes at resets
        out, td = env.step_and_maybe_reset(td.set("action", actions[t]))
        recorded.append((before, physics.ctrl.copy(), out["next", "done"].reshape(n).numpy(), sizes))
    models, frame_skip = physics.models, env.game.frame_skip
    datas = {id(m): mujoco.MjData(m) for m in models}
    after = np.empty(size)
    elapsed = 0.0
    for t, (before, ctrl, done, sizes) in enumerate(recorded):
        for i, m in enumerate(models):
            d = datas[id(m)]
            elapsed += replay_step(m, d, before[i], ctrl[i], sizes[i], frame_skip)
            if t + 1 < len(recorded) and not done[i]:  # the replay is the env's own step, bit for bit
                mujoco.mj_getState(m, d, after, spec)
                if not np.array_equal(after, recorded[t + 1][0][i]):
                    raise RuntimeError(f"{name}: replaying game {i} step {t} did not reproduce the env's next state")
    env.game.close()
    return steps * n / elapsed


def replay_step(m: mujoco.MjModel, d: mujoco.MjData, state: np.ndarray, ctrl: np.ndarray, geom_size: np.ndarray,
                frame_skip: int, clock=time.perf_counter) -> float:
    """Step ``d`` from a recorded integration ``state`` (``mjSTATE_INTEGRATION``, warm start included) with
    ``ctrl`` and the model's ``geom_size`` of that step; the ``clock`` time of ``frame_skip`` x ``mj_step`` +
    ``mj_rnePostConstraint``."""
    m.geom_size[:] = geom_size
    mujoco.mj_setState(m, d, state, mujoco.mjtState.mjSTATE_INTEGRATION)
    d.ctrl[:] = ctrl
    start = clock()
    mujoco.mj_step(m, d, frame_skip)
    mujoco.mj_rnePostConstraint(m, d)
    return clock() - start


def make_victim(name: str, agent: int):
    from torchrl_ere.victims import make_player
    from torchrl_ere.victims.zoo import zoo_versions

    if not os.environ.get("TORCHRL_ERE_ZOO"):
        return make_player("zero", name, agent), "zero"
    version = zoo_versions(name, agent)[-1]
    return make_player(f"zoo:{version}", name, agent, deterministic=True), f"zoo:{version}"


def _adversary_env(name: str, n: int, threads: int, frames: int, victim_spec: str | None = None):
    adv = default_adversary(name)
    if victim_spec is None:
        victim, _ = make_victim(name, 1 - adv)
    else:
        from torchrl_ere.victims import make_player

        victim = make_player(victim_spec, name, 1 - adv, deterministic=False, seed=0)
    env = AdversaryEnv(name, victim, num_games=n, threads=threads, seed=0)
    steps = max(2, frames // n)
    dim = env.action_spec.shape[-1]
    actions = torch.as_tensor(np.random.default_rng(0).uniform(-1, 1, (steps + 3, n, dim)), dtype=torch.float32)
    return env, actions, steps


def env_rate(name: str, n: int, threads: int, frames: int) -> float:
    env, actions, steps = _adversary_env(name, n, threads, frames)
    td = env.reset()
    for t in range(3):  # warm-up (first calls of torch kernels)
        _, td = env.step_and_maybe_reset(td.set("action", actions[t]))
    start = time.perf_counter()
    for t in range(3, steps + 3):
        _, td = env.step_and_maybe_reset(td.set("action", actions[t]))
    rate = steps * n / (time.perf_counter() - start)
    env.game.close()
    return rate


def main(argv=None) -> dict:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--games", nargs="+", default=list(GAME_NAMES), choices=GAME_NAMES)
    parser.add_argument("--games-per-env", nargs="+", type=int, default=[1, 8, 16, 32, 64])
    parser.add_argument("--threads", nargs="+", type=int, default=[1, 2])
    parser.add_argument("--frames", type=int, default=2000, help="frames per measurement")
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--quick", action="store_true", help="a short run: 600 frames, 1 repeat, N in 1, 32")
    parser.add_argument("--own-states", action="store_true",
                        help="also the raw rate of the env run's own states as a reference (module doc)")
    parser.add_argument("--out", type=Path, default=RESULTS)
    args = parser.parse_args(argv)
    if args.quick:
        args.frames, args.repeats, args.games_per_env = 600, 1, [1, 32]
    torch.set_num_threads(1)
    configs = [(n, t) for n in args.games_per_env for t in args.threads if t <= n]
    record = started(__file__, argv)
    results = {}
    for name in args.games:
        samples = {"raw": [], **{f"{kind}_N{n}_T{t}": [] for kind in ("core", "env") for n, t in configs}}
        ratios = {key: [] for key in samples if key != "raw"}
        if args.own_states:
            samples.update({f"own_N{n}_T{t}": [] for n, t in configs})
            ratios.update({f"env_vs_own_N{n}_T{t}": [] for n, t in configs})
        for _ in range(args.repeats):
            for n, t in configs:  # the reference right beside each pair: load drifts within seconds
                raw = raw_rate(name, max(200, args.frames // 2))
                samples["raw"].append(raw)
                for kind, fn in (("core", core_rate), ("env", env_rate)):
                    key = f"{kind}_N{n}_T{t}"
                    rate = fn(name, n, t, args.frames)
                    samples[key].append(rate)
                    ratios[key].append(rate / (t * raw))
                if args.own_states:
                    own = own_states_rate(name, n, t, args.frames)
                    samples[f"own_N{n}_T{t}"].append(own)
                    ratios[f"env_vs_own_N{n}_T{t}"].append(samples[f"env_N{n}_T{t}"][-1] / (t * own))
        results[name] = {
            "victim": make_victim(name, 1 - default_adversary(name))[1],
            "raw_steps_per_s": statistics.median(samples["raw"]),
            "ratios": {key: statistics.median(v) for key, v in ratios.items()},
            "steps_per_s": {key: statistics.median(v) for key, v in samples.items()},
            "samples": samples,
        }
        print(f"{name}: raw {results[name]['raw_steps_per_s']:.0f} steps/s", flush=True)
    out = {"torch_threads": torch.get_num_threads(), "frames": args.frames, "repeats": args.repeats, "games": results,
           "load_average_at_end": load_average(), "provenance": record}
    print_table(out)
    write_result(args.out, out, record=record)
    print(f"wrote {args.out}\nreproduce: {record['command']}")
    return out


def print_table(out: dict) -> None:
    """Ratios to threads x raw, one row per (N, threads), one column pair (core, env) per game."""
    games = list(out["games"])
    keys = sorted({k.removeprefix("core_") for g in games for k in out["games"][g]["ratios"] if k.startswith("core_")},
                  key=lambda k: tuple(int(p[1:]) for p in k.split("_")))
    print(f"load average at start {out['provenance']['machine']['load_average']}, at end {out['load_average_at_end']}")
    print("ratio to (threads x single-thread raw);   " + "  ".join(
        f"{g[:14]:>14} raw {out['games'][g]['raw_steps_per_s']:.0f}/s" for g in games))
    print(f"{'config':<10}" + "".join(f"{g[:14] + ' core/env':>24}" for g in games))
    for key in keys:
        cells = "".join(f"{out['games'][g]['ratios'].get('core_' + key, float('nan')):>14.2f}"
                        f"{out['games'][g]['ratios'].get('env_' + key, float('nan')):>10.2f}" for g in games)
        print(f"{key:<10}{cells}")
    if any(k.startswith("env_vs_own_") for g in games for k in out["games"][g]["ratios"]):
        print("AdversaryEnv against threads x the raw rate of its own states: " + "  ".join(
            f"{g} {key} {out['games'][g]['ratios'].get('env_vs_own_' + key, float('nan')):.2f}"
            for g in games for key in keys if 'env_vs_own_' + key in out["games"][g]["ratios"]))


if __name__ == "__main__":
    main()
