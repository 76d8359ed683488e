"""The measurements of benchmarks/device/check.sh, one stage per call, each printing one JSON line.

Stages:
    imports                           imports every module the other stages need; names what fails (exit 1)
    info                              versions and JAX's devices
    steps GAME N STEPS [PHYSICS]      AdversaryEnv with the zoo victim (zoo:1), random adversary actions:
                                      compile/first-call seconds, env steps/s (N games x STEPS steps after
                                      a warm-up), physics substeps/s of the bare backend
    outcomes GAME EPISODES [PHYSICS [MAX_STEPS]]
                                      zoo1 against zoo1 (deterministic), EPISODES games side by side, one
                                      episode each: win/tie rates (episodes cut after MAX_STEPS steps count
                                      as unfinished: a quick try)
    train GAME N METHOD [BATCHES [STEPS]]
                                      python -m torchrl_ere.train experiment=gpu (MJX, everything on the GPU;
                                      on the CPU when no GPU is there), BATCHES (3) batches of N games x
                                      STEPS (32) steps: training frames/s after the first batch (which compiles)

Run from the repository root with the repo on PYTHONPATH and TORCHRL_ERE_ZOO set. The stages import
their third-party modules themselves, so that ``imports`` reports any of them missing.
"""

from __future__ import annotations

import json
import os
import sys
import time

#: What the stages import (the train stage through ``python -m torchrl_ere.train``), third-party first.
MODULES = ("numpy", "torch", "jax", "mujoco", "mujoco.mjx", "tensordict", "torchrl", "hydra", "omegaconf", "yaml",
           "tqdm", "gymnasium", "torchrl_ere.games", "torchrl_ere.games.physics_mjx", "torchrl_ere.victims",
           "torchrl_ere.ere", "torchrl_ere.training.loop", "torchrl_ere.training.metrics", "torchrl_ere.train")


def _emit(stage: str, **result) -> None:
    print(json.dumps({"stage": stage, **result}), flush=True)


def imports() -> None:
    """Import :data:`MODULES`; one line names the modules missing and every import that failed (then exit 1),
    so that a machine lacking a package costs seconds, not the stages' budget."""
    import importlib

    t0 = time.perf_counter()
    missing, failed = set(), {}
    for name in MODULES:
        try:
            importlib.import_module(name)
        except Exception as err:  # ModuleNotFoundError, or whatever a broken install raises
            failed[name] = f"{type(err).__name__}: {err}"
            if isinstance(err, ModuleNotFoundError) and err.name:
                missing.add(err.name)
    _emit("imports", modules=len(MODULES), missing=sorted(missing), failed=failed, s=round(time.perf_counter() - t0, 1))
    if failed:
        raise SystemExit(1)


def info() -> None:
    import mujoco
    import torch

    out = {"torch": torch.__version__, "mujoco": mujoco.__version__, "cuda": torch.cuda.is_available()}
    try:
        import jax

        out.update(jax=jax.__version__, jax_devices=[str(d) for d in jax.devices()])
    except ImportError as err:
        out["jax"] = f"missing: {err}"
    _emit("info", **out)


def _victim(game: str, agent: int, seed: int):
    from torchrl_ere.victims import make_player

    return make_player("zoo:1", game, agent, deterministic=True, seed=seed)


def steps(game: str, n: int, count: int, physics: str = "mjx") -> None:
    import numpy as np

    from torchrl_ere.games import AdversaryEnv
    from torchrl_ere.games.registry import default_adversary

    threads = os.cpu_count() if physics == "mujoco" else 1
    t0 = time.perf_counter()
    env = AdversaryEnv(game, _victim(game, 1 - default_adversary(game), seed=0), num_games=n, physics=physics,
                       threads=threads, seed=0)
    env.set_seed(0)
    built = time.perf_counter() - t0
    t0 = time.perf_counter()
    env.rollout(2, break_when_any_done=False)  # compiles (MJX) and warms up
    first = time.perf_counter() - t0
    t0 = time.perf_counter()
    env.rollout(count, break_when_any_done=False)
    elapsed = time.perf_counter() - t0
    sims = env.game.physics
    ctrl = np.zeros((n, sum(env.game.action_dims)))
    sims.step(ctrl, env.game.frame_skip)
    t1 = time.perf_counter()
    for _ in range(count):
        sims.step(ctrl, env.game.frame_skip)
    physics_s = time.perf_counter() - t1
    _emit("steps", game=game, n=n, physics=physics, steps=count, build_s=round(built, 2),
          first_rollout_s=round(first, 2), env_steps_per_s=round(n * count / elapsed, 1),
          substeps_per_s=round(n * count * env.game.frame_skip / physics_s, 1))
    env.close()


def outcomes(game: str, episodes: int, physics: str = "mjx", max_steps: int | None = None) -> None:
    import numpy as np
    import torch
    from tensordict import TensorDict

    from torchrl_ere.games import make_game
    from torchrl_ere.games.arrays import to_numpy

    threads = os.cpu_count() if physics == "mujoco" else 1
    t0 = time.perf_counter()
    games = make_game(game, num_games=episodes, threads=threads, physics=physics)
    device = torch.device(games.device)
    players = [_victim(game, agent, seed=agent).to(device) for agent in (0, 1)]
    obs = games.reset_games(seeds=list(range(episodes)))
    finished = np.zeros(episodes, bool)
    winner = np.full(episodes, -1)
    is_init = torch.ones(episodes, 1, dtype=torch.bool, device=device)
    tds = [TensorDict(batch_size=[episodes], device=device) for _ in players]
    step = 0
    with torch.no_grad():
        while not finished.all() and (max_steps is None or step < max_steps):
            step += 1
            actions = []
            for agent, player in enumerate(players):
                td = tds[agent]
                td.set("observation", torch.as_tensor(obs[agent], dtype=torch.float32, device=device))
                td.set("is_init", is_init)
                tds[agent] = td = player(td)
                actions.append(games.asarray(td.get("action")))
            is_init = torch.zeros(episodes, 1, dtype=torch.bool, device=device)
            result = games.step_games(actions)
            ended = to_numpy(result.terminated | result.truncated) & ~finished
            winner[ended] = to_numpy(result.winner)[ended]
            finished |= ended
            obs = games.reset_games(games.needs_reset) if games.needs_reset.any() else result.observations
    elapsed = time.perf_counter() - t0
    _emit("outcomes", game=game, physics=physics, episodes=episodes, steps=step, elapsed_s=round(elapsed, 1),
          agent0_wins=float((winner == 0).mean()), agent1_wins=float((winner == 1).mean()),
          ties=float((finished & (winner < 0)).mean()), unfinished=float((~finished).mean()))
    games.close()


def train(game: str, n: int, method: str, batches: int = 3, steps: int = 32) -> None:
    import subprocess
    import tempfile

    import torch

    from torchrl_ere.training.metrics import read_metrics

    device = "cuda" if torch.cuda.is_available() else "cpu"
    batch = n * steps
    with tempfile.TemporaryDirectory() as run_dir:
        command = [sys.executable, "-m", "torchrl_ere.train", "experiment=gpu", f"env={game}", f"method={method}",
                   f"device={device}", f"experiment.total_games={n}", f"experiment.frames_per_batch={batch}",
                   f"experiment.total_frames={batches * batch}", "experiment.progress_bar=false",
                   f"hydra.run.dir={run_dir}"]
        t0 = time.perf_counter()
        done = subprocess.run(command, capture_output=True, text=True)
        wall = time.perf_counter() - t0
        if done.returncode != 0:
            _emit("train", game=game, n=n, method=method, rc=done.returncode, error=done.stderr[-2000:])
            return
        rows = read_metrics(os.path.join(run_dir, "metrics.jsonl"))
    later = rows[1:]
    fps = batch * len(later) / sum(r["time/iteration"] for r in later)
    _emit("train", game=game, n=n, method=method, device=device, batch=batch, batches=len(rows),
          wall_s=round(wall, 1), first_iteration_s=round(rows[0]["time/iteration"], 1), frames_per_s=round(fps, 1),
          collect_s=round(sum(r["time/collect"] for r in later) / len(later), 3),
          ppo_s=round(sum(r["time/ppo"] for r in later) / len(later), 3),
          revise_s=round(sum(r["time/revise"] for r in later) / len(later), 3),
          minutes_for_20M_frames=round(20e6 / fps / 60, 1))


if __name__ == "__main__":
    stage, *args = sys.argv[1:]
    if stage == "imports":
        imports()
    elif stage == "info":
        info()
    elif stage == "steps":
        steps(args[0], int(args[1]), int(args[2]), *args[3:])
    elif stage == "outcomes":
        outcomes(args[0], int(args[1]), *args[2:3], *map(int, args[3:]))
    elif stage == "train":
        train(args[0], int(args[1]), args[2], *map(int, args[3:]))
    else:
        raise SystemExit(f"unknown stage {stage!r}: imports, info, steps, outcomes or train")
