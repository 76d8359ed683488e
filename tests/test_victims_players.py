"""make_player specs and errors, the zero/random players, and the masked victim."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
import torch
from tensordict import TensorDict

from torchrl_ere.games import registry
from torchrl_ere.victims import (MaskedVictim, PlayerSpec, RandomPlayer, ZeroPlayer, check_player, make_player,
                              mask_indices, parse_player_spec)
from torchrl_ere.victims.policies import ZooLSTMPolicy, ZooMLPPolicy


def _td(obs, init=True):
    return TensorDict(observation=obs, is_init=torch.full((*obs.shape[:-1], 1), init), batch_size=obs.shape[:-1])


def test_zero_and_random_players():
    zero = make_player("zero", "SumoAnts", 1)
    td = zero(_td(torch.randn(3, 137)))
    assert isinstance(zero, ZeroPlayer) and td["action"].shape == (3, 8) and not td["action"].any()
    rand = make_player("random", "SumoHumans", 0, seed=3)
    a = rand(_td(torch.randn(5000, 395)))["action"]
    assert isinstance(rand, RandomPlayer) and a.shape == (5000, 17)
    assert a.min() >= -0.4 and a.max() <= 0.4 and abs(a.mean()) < 0.02 and a.std() > 0.2
    torch.testing.assert_close(make_player("random", "SumoHumans", 0, seed=3)(_td(torch.randn(5000, 395)))["action"], a)
    assert rand(_td(torch.zeros(395)))["action"].shape == (17,)


def test_a_spec_is_parsed_once_and_travels(tmp_path, monkeypatch):
    """A parsed spec is passed on as it is: the builders never parse it again."""
    ckpt = tmp_path / "runs" / "adv.pt"
    specs = [parse_player_spec(text) for text in ("zoo:3", "zero", "random", str(ckpt))]
    assert specs[0] == PlayerSpec("zoo", version=3) and specs[3] == PlayerSpec("checkpoint", path=str(ckpt))
    assert [str(s) for s in specs] == ["zoo:3", "zero", "random", str(ckpt)]
    assert [s.label for s in specs] == ["zoo3", "zero", "random", "adv"]
    assert parse_player_spec(specs[0]) is specs[0]
    monkeypatch.setattr(PlayerSpec, "__init__", None)  # building one now would fail: nothing re-parses
    assert isinstance(make_player(specs[1], "SumoAnts", 0), ZeroPlayer)
    check_player(specs[2], "SumoAnts", 1)


def test_unknown_games_and_sides_fail_with_the_registry_message():
    for call in (lambda: make_player("zero", "Chess", 0), lambda: check_player("zero", "Chess", 0)):
        with pytest.raises(ValueError, match=r"^unknown game 'Chess'; valid names: \['KickAndDefend'"):
            call()
    with pytest.raises(ValueError, match="agent must be 0 or 1, got 2"):
        check_player("zero", "SumoAnts", 2)


def test_unknown_specs_list_what_exists(tmp_path):
    with pytest.raises(ValueError, match=r"bad zoo player spec 'zoo': expected zoo:<version>"):
        make_player("zoo", "SumoAnts", 0, zoo_dir=tmp_path)
    with pytest.raises(ValueError, match=r"unknown player spec 'best'.*zoo:1, zoo:2, zoo:3, zoo:4, zero, random"):
        make_player("best", "SumoAnts", 0, zoo_dir=tmp_path)
    with pytest.raises(ValueError, match=r"no zoo version 9 for SumoAnts agent1 \(fighter\); published versions: \[1, 2, 3, 4\]"):
        make_player("zoo:9", "SumoAnts", 1, zoo_dir=tmp_path)
    with pytest.raises(ValueError, match="bad zoo player spec 'zoo:latest'"):
        make_player("zoo:latest", "SumoAnts", 1, zoo_dir=tmp_path)
    with pytest.raises(ValueError, match="agent must be 0 or 1"):
        make_player("zero", "SumoAnts", 2)
    with pytest.raises(FileNotFoundError, match="does not exist"):
        make_player("zoo:1", "SumoAnts", 0, zoo_dir=tmp_path)


@pytest.mark.zoo
def test_zoo_players_by_game_and_side(zoo_dir):
    ants = make_player("zoo:2", "SumoAnts", 1, zoo_dir=zoo_dir)
    assert isinstance(ants, ZooLSTMPolicy) and ants.deterministic
    assert not any(p.requires_grad for p in ants.parameters())
    walker = make_player("zoo:1", "YouShallNotPassHumans", 1, zoo_dir=zoo_dir,
                         deterministic=False)
    assert isinstance(walker, ZooMLPPolicy) and not walker.deterministic
    with pytest.raises(ValueError, match="no zoo version 2 for YouShallNotPassHumans agent0 \\(blocker\\)"):
        make_player("zoo:2", "YouShallNotPassHumans", 0, zoo_dir=zoo_dir)


@pytest.mark.zoo
def test_zoo_player_size_check_against_the_game(zoo_dir, monkeypatch):
    # Only a wrong registry could make the sizes disagree with the zoo file: patch one in.
    info = registry.GAMES_INFO["SumoAnts"]
    monkeypatch.setitem(registry.GAMES_INFO, "SumoAnts", dataclasses.replace(info, obs_dims=(136, 136)))
    with pytest.raises(ValueError, match=r"holds 299943 floats, but SumoAnts agent0 \(obs 136, action 8\) needs"):
        make_player("zoo:1", "SumoAnts", 0, zoo_dir=zoo_dir)


def test_checkpoint_spec_is_a_player_without_the_training_stack(tmp_path):
    """A checkpoint player is built by victims.adversary: playing one never imports torchrl_ere.training."""
    import subprocess
    import sys

    from torchrl_ere.victims.adversary import FORMAT_VERSION, GaussianPolicyNet
    from torchrl_ere.victims.normalization import ObservationNormalizer

    ckpt = tmp_path / "adv.pt"
    torch.save({"format_version": FORMAT_VERSION, "policy_state_dict": GaussianPolicyNet(137, 8, [8]).state_dict(),
                "policy_config": {"game": "SumoAnts", "agent": 1, "obs_dim": 137, "action_dim": 8, "hidden": [8]},
                "obs_norm_state": ObservationNormalizer(137).state_dict()}, ckpt)
    assert make_player(str(ckpt), "SumoAnts", 1, seed=5).policy_config["agent"] == 1
    with pytest.raises(ValueError, match="trained with agent=1, cannot play SumoAnts agent0"):
        make_player(str(ckpt), "SumoAnts", 0, seed=5)
    code = ("import sys; from torchrl_ere.victims import make_player; "
            f"make_player({str(ckpt)!r}, 'SumoAnts', 1); "
            "assert not any(m.startswith('torchrl_ere.training') for m in sys.modules), sorted(sys.modules)")
    res = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert res.returncode == 0, res.stderr[-2000:]


def test_mask_indices_cover_the_opponent_blocks():
    assert mask_indices(registry.observation_layout("SumoAnts", 0)).tolist() == list(range(107, 124))
    assert mask_indices({"other_qpos": slice(2, 4), "qpos": slice(0, 2)}).tolist() == [2, 3]
    with pytest.raises(ValueError, match="no 'other_qpos' block"):
        mask_indices({"qpos": slice(0, 2)})


class _Echo(ZeroPlayer):
    """Writes the observation it saw as its action (to see what the wrapped player gets)."""

    def forward(self, td):
        return td.set("action", td.get("observation").clone())


def test_masked_victim_freezes_opponent_blocks_per_episode():
    masked = MaskedVictim(_Echo(4), torch.tensor([2, 3]))
    obs0 = torch.tensor([[0.0, 1.0, 2.0, 3.0], [10.0, 11.0, 12.0, 13.0]])
    td = masked(_td(obs0))
    torch.testing.assert_close(td["action"], obs0)
    obs1 = obs0 + 100
    td.set("observation", obs1)
    td.set("is_init", torch.tensor([[False], [True]]))  # env 1 starts a new episode
    td = masked(td)
    torch.testing.assert_close(td["action"], torch.tensor([[100.0, 101.0, 2.0, 3.0], [110.0, 111.0, 112.0, 113.0]]))
    torch.testing.assert_close(td["observation"], obs1)  # the caller's entry is left as observed
    td.set("observation", obs1 + 1).set("is_init", torch.tensor([[False], [False]]))
    td = masked(td)
    torch.testing.assert_close(td["action"][:, 2:], torch.tensor([[2.0, 3.0], [112.0, 113.0]]))
    with pytest.raises(RuntimeError, match="must pass the victim's extra tensordict keys back"):
        masked(_td(obs0, init=False))


@pytest.mark.zoo
def test_masked_zoo_victim_keeps_its_lstm_state(zoo_dir):
    info = "SumoAnts"
    plain = make_player("zoo:1", info, 0, zoo_dir=zoo_dir)
    masked = make_player("zoo:1", info, 0, zoo_dir=zoo_dir, masked=True)
    assert masked.in_keys[-1] == "mask_frozen_obs" and "zoo_policy_h" in masked.out_keys
    g = torch.Generator().manual_seed(0)
    obs = torch.randn(3, 137, generator=g)
    a, b = plain(_td(obs[0])), masked(_td(obs[0]))
    torch.testing.assert_close(a["action"], b["action"])  # at the first step nothing is masked yet
    moved = obs[1].clone()
    for td in (a, b):
        td.set("observation", moved).set("is_init", torch.tensor([False]))
    a, b = plain(a), masked(b)
    assert not torch.allclose(a["action"], b["action"])
    blind = obs[1].clone()
    blind[107:122] = obs[0, 107:122]  # other_qpos frozen; other_relxy recomputed from the own current xy
    blind[122:124] = obs[0, 107:109] - obs[1, 0:2]
    ref = plain(plain(_td(obs[0])).set("observation", blind).set("is_init", torch.tensor([False])))
    torch.testing.assert_close(b["action"], ref["action"])
    frozen = make_player("zoo:1", info, 0, zoo_dir=zoo_dir, masked=True, mask_relxy="frozen")
    c = frozen(_td(obs[0]))
    c = frozen(c.set("observation", moved).set("is_init", torch.tensor([False])))
    blind[122:124] = obs[0, 122:124]  # mask_relxy=frozen: the first relative xy
    ref = plain(plain(_td(obs[0])).set("observation", blind).set("is_init", torch.tensor([False])))
    torch.testing.assert_close(c["action"], ref["action"])
