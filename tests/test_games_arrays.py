"""One copy of the rules for numpy and torch: the games on C MuJoCo with their physics buffers seen as
torch tensors (shared memory, float64) play what the numpy games play.

This is the MJX backend's array path (rules, observations, rewards, the TorchRL envs' bookkeeping in
torch) checked without JAX: the physics is the same C MuJoCo, so the two runs may differ only by the
rounding of torch's reductions against numpy's.
"""

from __future__ import annotations

import numpy as np
import pytest
import torch

from torchrl_ere.games import arrays
from torchrl_ere.games.physics import Physics
from torchrl_ere.games.registry import PhysicsBackend, make_game
from torchrl_ere.games.torchrl_env import AdversaryEnv, TwoPlayerEnv

GAMES = ["SumoAnts", "SumoHumans", "YouShallNotPassHumans", "KickAndDefend"]
N, STEPS = 4, 120


class TorchViewPhysics:
    """C MuJoCo (:class:`Physics`) whose fields, touching and unstable flags are torch views of its buffers."""

    xp, device, dtype = torch, torch.device("cpu"), torch.float64

    def __init__(self, model, num_games, **kwargs):
        self._c = Physics(model, num_games, **kwargs)
        self.fields = {name: torch.from_numpy(buf) for name, buf in self._c.fields.items()}
        self.touching, self.unstable = torch.from_numpy(self._c.touching), torch.from_numpy(self._c.unstable)

    def step(self, ctrl, nstep):
        assert isinstance(ctrl, torch.Tensor) and ctrl.dtype == torch.float64
        self._c.step(ctrl.numpy(), nstep)

    def __getattr__(self, name):  # models, datas, num_games, reset_state, set_state, set_geom_size, close
        return getattr(self._c, name)


@pytest.fixture
def torch_rules(monkeypatch):
    """Games built inside this fixture run their rules in torch."""
    monkeypatch.setattr(PhysicsBackend, "simulation_class", lambda backend: TorchViewPhysics)


def _assert_same(a, b, what):
    assert arrays.is_tensor(b) and not arrays.is_tensor(a), what
    b = arrays.to_numpy(b)
    assert a.dtype == b.dtype and a.shape == b.shape, f"{what}: {a.dtype}{a.shape} vs {b.dtype}{b.shape}"
    if a.dtype.kind == "f":
        np.testing.assert_allclose(b, a, rtol=1e-12, atol=1e-12, err_msg=what)
    else:
        np.testing.assert_array_equal(b, a, err_msg=what)


@pytest.mark.parametrize("name", GAMES)
def test_rules_in_torch_match_numpy(name, monkeypatch):
    """Observations, both reward parts, endings, winners and every info entry, step by step over
    random out-of-range actions with every ended game reset, on numpy and on torch."""
    numpy_game = make_game(name, num_games=N, seed=3)
    monkeypatch.setattr(PhysicsBackend, "simulation_class", lambda backend: TorchViewPhysics)
    torch_game = make_game(name, num_games=N, seed=3)
    assert (numpy_game.xp, torch_game.xp) == (np, torch)
    for a, b in zip(numpy_game.reset_games(), torch_game.reset_games()):
        _assert_same(a, b, "reset")
    rng, ended = np.random.default_rng(0), 0
    for t in range(STEPS):
        actions = [rng.uniform(-1.5, 1.5, (N, d)) for d in numpy_game.action_dims]
        ra = numpy_game.step_games(actions)
        rb = torch_game.step_games([torch.from_numpy(x) for x in actions])
        for i, (a, b) in enumerate(zip(ra.observations, rb.observations)):
            _assert_same(a, b, f"step {t} observation {i}")
        for field in ("reward_remaining", "reward_move", "terminated", "truncated", "winner"):
            _assert_same(getattr(ra, field), getattr(rb, field), f"step {t} {field}")
        assert ra.info.keys() == rb.info.keys()
        for key in ra.info:
            _assert_same(ra.info[key], rb.info[key], f"step {t} info {key}")
        done = ra.terminated | ra.truncated
        ended += int(done.sum())
        if done.any():
            for a, b in zip(numpy_game.reset_games(done), torch_game.reset_games(torch.from_numpy(done))):
                _assert_same(a, b, f"reset after step {t}")
    if name != "SumoAnts":  # ants rarely end an episode in 120 steps; the humanoids fall
        assert ended > 0, "no episode ended: the endings were not compared"


def _victim(obs):
    return torch.tanh(3 * obs[..., :17])


@pytest.mark.parametrize("name", ["SumoHumans", "KickAndDefend"])
def test_torchrl_envs_on_torch_games_match_numpy(name, torch_rules):
    """The adversary env (victim embedded) and the two-player env give the same rollouts when their
    game keeps torch arrays: the envs' bookkeeping is written once too."""
    torch_adv = AdversaryEnv(make_game(name, num_games=N), _victim, num_games=N, seed=1, expose_victim=True)
    torch_two = TwoPlayerEnv(make_game(name, num_games=N), num_games=N, seed=2)
    assert torch_adv.game.xp is torch and torch_two.game.xp is torch
    for torch_env, numpy_env in ((torch_adv, AdversaryEnv(name, _victim, num_games=N, seed=1, expose_victim=True)),
                                 (torch_two, TwoPlayerEnv(name, num_games=N, seed=2))):
        torch.manual_seed(0)
        b = torch_env.rollout(STEPS, break_when_any_done=False)
        torch.manual_seed(0)
        a = numpy_env.rollout(STEPS, break_when_any_done=False)
        assert int(a["next", "done"].sum()) > 0, "no episode ended: auto-resets were not compared"
        assert set(a.keys(True, True)) == set(b.keys(True, True))
        for key in a.keys(True, True):
            x, y = a.get(key), b.get(key)
            assert x.dtype == y.dtype and x.shape == y.shape, key
            if x.is_floating_point():
                torch.testing.assert_close(y, x, rtol=1e-6, atol=1e-6, msg=str(key))
            else:
                assert torch.equal(x, y), key
