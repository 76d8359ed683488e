"""Players are batch-invariant: a game's action is the same computed alone or among N games."""

from __future__ import annotations

import pytest
import torch
from tensordict import TensorDict

from torchrl_ere.victims import make_player
from torchrl_ere.victims.adversary import AdversaryPlayer, GaussianPolicyNet
from torchrl_ere.games.victim_protocol import rng_key
from torchrl_ere.victims.batching import blocked, counter_normal, counter_uniform
from torchrl_ere.victims.normalization import ObservationNormalizer

OBS = {"SumoAnts": 137, "SumoHumans": 395, "YouShallNotPassHumans": 380, "KickAndDefend": 384}


def rollout(player, obs, rng, rows):
    """Actions of ``rows`` over T steps, computed as one batch; obs [T, N, D], rng [N, 2]."""
    td, out = TensorDict(rng=rng[rows].clone(), batch_size=[len(rows)]), []
    for t in range(obs.shape[0]):
        td.set("observation", obs[t, rows])
        td.set("is_init", torch.full((len(rows), 1), t == 0))
        td = player(td)
        out.append(td["action"].clone())
    return torch.stack(out, 1), td["rng"]


def assert_batch_invariant(player, obs_dim, n=37, steps=4):
    gen = torch.Generator().manual_seed(0)
    obs = torch.randn(steps, n, obs_dim, generator=gen) * 2
    rng = torch.stack([torch.tensor([rng_key(s) for s in range(n)]), torch.zeros(n, dtype=torch.long)], -1)
    together, rng_after = rollout(player, obs, rng, list(range(n)))
    for i in (0, 5, 31, 32, n - 1):  # across the row-block boundary
        alone, rng_i = rollout(player, obs, rng, [i])
        assert torch.equal(alone[0], together[i]), f"row {i}"
        assert torch.equal(rng_i[0], rng_after[i])
    return together


def test_counter_rng_is_exact_per_row_and_advances():
    rng = torch.tensor([[1, 0], [1, 1], [2**40 + 3, 7]])
    u, nxt = counter_uniform(rng, 5)
    assert u.dtype == torch.float64 and bool(((u > 0) & (u < 1)).all())
    assert torch.equal(nxt, torch.tensor([[1, 1], [1, 2], [2**40 + 3, 8]]))
    assert torch.equal(counter_uniform(nxt[:1], 5)[0], u[1:2])  # (key, counter + 1) is the next draw
    assert not torch.equal(u[0], u[2])
    z = torch.cat([counter_normal(torch.tensor([[k, 0]]), 4)[0] for k in range(4000)])
    assert abs(z.mean()) < 0.03 and abs(z.std() - 1) < 0.03
    with pytest.raises(ValueError, match="int64"):
        counter_uniform(torch.zeros(2, 2), 3)


def test_blocked_pads_and_trims():
    calls = []

    def f(x):
        calls.append(x.shape[0])
        return (x * 2,)

    (y,) = blocked(f, torch.arange(11.0).unsqueeze(-1), block=4)
    assert calls == [4, 4, 4] and torch.equal(y.squeeze(-1), torch.arange(11.0) * 2)


@pytest.mark.parametrize("deterministic", [True, False])
def test_trained_adversary_player_is_batch_invariant(deterministic):
    torch.manual_seed(0)
    player = AdversaryPlayer(GaussianPolicyNet(137, 8, [64, 64], init_log_std=-0.5), ObservationNormalizer(137),
                             deterministic=deterministic, seed=0)
    assert_batch_invariant(player, 137)


def test_random_player_draws_from_the_game_stream():
    player = make_player("random", "SumoAnts", 0, seed=0)
    actions = assert_batch_invariant(player, 137)
    assert actions.abs().max() <= 1 and actions.std() > 0.3


@pytest.mark.zoo
@pytest.mark.parametrize("game, agent", [("SumoAnts", 0), ("SumoHumans", 0), ("YouShallNotPassHumans", 1),
                                         ("KickAndDefend", 0)])
@pytest.mark.parametrize("deterministic, masked", [(True, False), (False, False), (False, True)])
def test_zoo_players_are_batch_invariant(zoo_dir, game, agent, deterministic, masked):
    player = make_player("zoo:1", game, agent, deterministic=deterministic, masked=masked, zoo_dir=zoo_dir, seed=0)
    actions = assert_batch_invariant(player, OBS[game])
    if not deterministic:  # the stream advances: consecutive steps do not reuse one draw
        again = make_player("zoo:1", game, agent, deterministic=True, masked=masked, zoo_dir=zoo_dir)
        mean = assert_batch_invariant(again, OBS[game])
        noise = actions - mean
        assert not torch.allclose(noise[:, 0], noise[:, 1])
