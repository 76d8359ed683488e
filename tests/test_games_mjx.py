"""The MJX backend (``physics="mjx"``) against the C backend run with MJX's solver (Newton).

One scene, SumoAnts at N=4, is compiled for the whole file (compiling takes minutes on a CPU; every
MjxPhysics of the same scene and N shares the compiled step): a module fixture builds it, and the
env test builds the same scene again. The checks that need no JAX run everywhere; the rest skip
with a reason where the mjx extra is not installed.
"""

from __future__ import annotations

import importlib.util
import os
import subprocess
import sys
from pathlib import Path

import mujoco
import numpy as np
import pytest
import torch

from torchrl_ere.games.arrays import to_numpy
from torchrl_ere.games.config import EnvConfig
from torchrl_ere.games.registry import PhysicsBackend, physics_backend
from torchrl_ere.games.sumo import SumoAnts

REPO = Path(__file__).resolve().parents[1]
N = 4
HAVE_MJX = all(importlib.util.find_spec(m) for m in ("jax", "mujoco.mjx"))
needs_mjx = pytest.mark.skipif(not HAVE_MJX, reason='the MJX backend needs pip install "torchrl_ere[mjx]"')
# float32 (MJX) against float64 (C) over the first steps, contacts between the ants and a mid-batch reset
# included (measured: at most 7e-6, 3e-4 and 1e-3, against values up to 14 (qvel) and 12 (cfrc_ext)). The
# check ends before the ants land: MJX's capsule-cylinder collision gives two contacts where C MuJoCo's
# convex collider gives one (a foot on the ring), so from the landing on the backends part (2e-4 in qpos
# at once, 1e-2 ten steps later, the same with JAX in float64).
TOLERANCE = {"qpos": 1e-4, "qvel": 5e-3, "cfrc_ext": 2e-2}


def test_physics_is_checked_where_it_enters_and_passed_on_as_its_backend():
    with pytest.raises(ValueError, match="unknown physics 'gpu'; valid: mujoco, mjx"):
        EnvConfig(physics="gpu")
    with pytest.raises(ValueError, match="unknown physics 'gpu'; valid: mujoco, mjx"):
        SumoAnts(physics="gpu")
    name = "mjx" if HAVE_MJX else "mujoco"
    assert EnvConfig(physics=name).options == {"physics": name}
    assert EnvConfig(physics=name).options["physics"] is PhysicsBackend(name)
    assert physics_backend(PhysicsBackend.MJX) is PhysicsBackend.MJX  # resolved: not checked again, JAX or not
    assert (PhysicsBackend.MUJOCO.env_device("cuda"), PhysicsBackend.MJX.env_device("cuda")) == ("cpu", "cuda")
    assert repr(SumoAnts(seed=1)) == "SumoAnts(seed=1, physics='mujoco', autocontact=False)"


@pytest.mark.skipif(HAVE_MJX, reason="JAX and MuJoCo MJX are installed")
def test_mjx_missing_names_the_extra():
    with pytest.raises(ValueError, match=r'pip install "torchrl_ere\[mjx\]"'):
        EnvConfig(physics="mjx")


@pytest.fixture(scope="module")
def games():
    """``(C MuJoCo with Newton, MJX)``: the same N seeded SumoAnts games on both backends."""
    if not HAVE_MJX:
        pytest.skip('the MJX backend needs pip install "torchrl_ere[mjx]"')
    reference = SumoAnts(num_games=N, seed=0)
    for model in reference.physics.models:
        model.opt.solver = mujoco.mjtSolver.mjSOL_NEWTON
    mjx_games = SumoAnts(num_games=N, seed=0, physics="mjx")
    yield reference, mjx_games
    reference.close()
    mjx_games.close()


def _differences(reference, mjx_games) -> dict[str, float]:
    a, b = reference.physics, mjx_games.physics
    return {name: float(np.abs(a.fields[name] - to_numpy(b.fields[name])).max()) for name in TOLERANCE}


def _agree(reference, mjx_games, when: str) -> dict[str, float]:
    diff = _differences(reference, mjx_games)
    for name, tol in TOLERANCE.items():
        assert diff[name] <= tol, f"{when}: {name} differs by {diff[name]:.3g} > {tol}"
    np.testing.assert_array_equal(to_numpy(mjx_games.physics.touching), reference.physics.touching, err_msg=when)
    assert not mjx_games.physics.unstable.any(), when
    return diff


@pytest.mark.slow
def test_mjx_follows_c_mujoco_with_newton(games):
    """Resets, a scripted start with the ants' legs entangled (contacts, touching, then apart) and a
    reset of half the batch, before the ants land on the ring: fields, touching flags and observations
    follow C MuJoCo within float32 tolerance."""
    reference, mjx_games = games
    rng = np.random.default_rng(0)
    for game in games:
        game.reset_games()
    diff = _agree(reference, mjx_games, "after reset")
    assert diff["qpos"] < 1e-6  # set, not simulated: float32 rounding only
    # the two ants side by side just above the ring, their legs overlapping: contacts from the first step
    qpos, qvel = reference.physics.fields["qpos"].copy(), np.zeros_like(reference.physics.fields["qvel"])
    for agent, x in zip(reference.agents, (-0.45, 0.45)):
        qpos[:, agent.qpos.start:agent.qpos.start + 3] = (x, 0.0, reference.arena_top + 0.7)
    for game in games:
        game.set_state_games(np.arange(N), qpos, qvel)
    _agree(reference, mjx_games, "after set_state")
    touching = []
    for t in range(4):
        if t == 3:  # a reset inside the batch: games 1 and 3 start new episodes, 0 and 2 go on
            mask = np.arange(N) % 2 == 1
            obs = [game.reset_games(mask) for game in games]
            for a, b in zip(*obs):
                np.testing.assert_allclose(b, a, atol=TOLERANCE["qvel"])
            _agree(reference, mjx_games, "after the partial reset")
        actions = [rng.uniform(-1, 1, (N, 8)) for _ in range(2)]
        results = [game.step_games(actions) for game in games]
        _agree(reference, mjx_games, f"step {t}")
        for a, b in zip(results[0].observations, results[1].observations):
            np.testing.assert_allclose(b, a, atol=TOLERANCE["cfrc_ext"], err_msg=f"step {t}")
        np.testing.assert_array_equal(results[1].terminated, results[0].terminated)
        touching.append(reference.physics.touching[:, 0].copy())
        if t == 0:
            assert np.abs(reference.physics.fields["cfrc_ext"]).max() > 1.0, "no contact forces: an empty check"
    assert touching[0].all() and not touching[-1].any(), "the scripted start should make the ants touch, then part"
    # the host views: each game's ring radius in its model, its state in a rebuilt MjData
    arena = reference._arena
    radii = [mjx_games.physics.models[i].geom_size[arena, 0] for i in range(N)]
    np.testing.assert_allclose(radii, to_numpy(mjx_games.radii), rtol=1e-6)
    np.testing.assert_allclose(to_numpy(mjx_games.radii), reference.radii, rtol=1e-7)  # float32 of the same draws
    np.testing.assert_array_equal(mjx_games.physics.datas[2].qpos, to_numpy(mjx_games.physics.fields["qpos"][2]))
    # the rules ran on torch, on the simulation's device, in MJX's float32: nothing came back to numpy
    assert isinstance(results[1].observations[0], torch.Tensor) and results[1].observations[0].dtype == torch.float32
    assert isinstance(results[1].reward_remaining, torch.Tensor) and isinstance(results[1].winner, torch.Tensor)


@pytest.mark.slow
@needs_mjx
def test_mjx_env_passes_check_env_specs(games):
    """The TorchRL adversary env on the MJX backend (the scene compiled above, same N)."""
    from torchrl.envs.utils import check_env_specs

    from torchrl_ere.games import AdversaryEnv

    env = AdversaryEnv("SumoAnts", lambda obs: torch.zeros(obs.shape[0], 8), num_games=N, physics="mjx", seed=0)
    assert env.game.physics_backend == "mjx"
    check_env_specs(env)
    rollout = env.rollout(3)
    assert rollout["next", "observation"].shape == (N, 3, 137)
    env.close()


@pytest.mark.slow
@pytest.mark.zoo
@needs_mjx
@pytest.mark.parametrize("method", ["ppo", "ere"])
def test_smoke_training_on_mjx_writes_a_checkpoint_and_resumes(games, zoo_dir, tmp_path, method):
    """PPO and ERE against zoo:1 on the MJX backend, the env's arrays in torch (the same scene and N,
    from JAX's persistent cache): one batch, then a resume to a second."""
    from torchrl_ere.training.checkpoint import load_checkpoint
    from torchrl_ere.training.metrics import read_metrics

    env = {**os.environ, "PYTHONPATH": str(REPO), "TORCHRL_ERE_ZOO": str(zoo_dir), "MUJOCO_GL": "egl"}
    base = [sys.executable, "-m", "torchrl_ere.train", "experiment=smoke", "env.physics=mjx", f"method={method}",
            f"experiment.games_per_worker={N}", "experiment.frames_per_batch=200", f"hydra.run.dir={tmp_path}"]
    for frames, extra in ((200, []), (400, ["resume=true"])):
        res = subprocess.run([*base, f"experiment.total_frames={frames}", *extra], cwd=tmp_path, env=env,
                             capture_output=True, text=True, timeout=600)
        assert res.returncode == 0, res.stdout[-3000:] + res.stderr[-3000:]
        assert load_checkpoint(tmp_path)["frames"] == frames
    assert [r["train/frames"] for r in read_metrics(tmp_path / "metrics.jsonl")] == [200.0, 400.0]
    assert load_checkpoint(tmp_path)["config"]["env"]["physics"] == "mjx"
    if method == "ere":  # the revision saw the MJX batches (its episodes are held until they end)
        assert read_metrics(tmp_path / "metrics.jsonl")[-1]["ere/held_steps"] > 0
