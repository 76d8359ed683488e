"""The masked victim's relative-xy readings (Gleave et al.'s code recomputes it; frozen is the alternative)."""

from __future__ import annotations

import pytest
import torch
from tensordict import TensorDict
from tensordict.nn import TensorDictModuleBase

from torchrl_ere.victims.masking import MaskedVictim, mask_indices, relxy_indices
from torchrl_ere.games.registry import observation_layout
from torchrl_ere.victims.players import make_player

# own qpos (x, y, z) | other qpos (x, y, z) | other_relxy (x, y)
LAYOUT = {"qpos": slice(0, 3), "other_qpos": slice(3, 6), "other_relxy": slice(6, 8)}


class Seen(TensorDictModuleBase):
    """Records the observation it is given."""

    def __init__(self):
        super().__init__()
        self.in_keys, self.out_keys, self.seen = ["observation"], ["action"], []

    def forward(self, td):
        self.seen.append(td["observation"].clone())
        return td.set("action", torch.zeros(*td.batch_size, 1))


def _play(relxy):
    inner = Seen()
    masked = MaskedVictim(inner, mask_indices(LAYOUT), relxy=relxy)
    first = torch.tensor([[1.0, 2.0, 0.5, 4.0, 6.0, 0.75, 3.0, 4.0]])
    second = torch.tensor([[1.5, 1.0, 0.25, 9.0, 9.0, 0.125, 7.5, 8.0]])  # both moved
    td = masked(TensorDict(observation=first, is_init=torch.ones(1, 1, dtype=torch.bool), batch_size=[1]))
    masked(TensorDict(observation=second, is_init=torch.zeros(1, 1, dtype=torch.bool),
                      mask_frozen_obs=td["mask_frozen_obs"], batch_size=[1]))
    return inner.seen[1][0].tolist()


def test_recompute_uses_the_frozen_opponent_and_the_victims_current_position():
    relxy = relxy_indices(LAYOUT)
    assert relxy.tolist() == [[6, 7], [3, 4], [0, 1]]
    # other xy frozen at (4, 6); own xy now (1.5, 1): relxy = (2.5, 5)
    assert _play(relxy) == [1.5, 1.0, 0.25, 4.0, 6.0, 0.75, 2.5, 5.0]


def test_frozen_keeps_the_first_relative_xy():
    assert _play(None) == [1.5, 1.0, 0.25, 4.0, 6.0, 0.75, 3.0, 4.0]


def test_players_default_to_gleaves_reading(zoo_dir):
    layout = observation_layout("SumoAnts", 0)
    player = make_player("zoo:1", "SumoAnts", 0, masked=True, zoo_dir=zoo_dir)
    assert player.relxy.tolist() == relxy_indices(layout).tolist()
    assert make_player("zoo:1", "SumoAnts", 0, masked=True, zoo_dir=zoo_dir, mask_relxy="frozen").relxy is None
    assert make_player("zoo:1", "KickAndDefend", 0, masked=True, zoo_dir=zoo_dir).relxy is None  # no relxy block
    with pytest.raises(ValueError, match="mask_relxy must be one of recompute, frozen, got 'live'"):
        make_player("zoo:1", "SumoAnts", 0, masked=True, zoo_dir=zoo_dir, mask_relxy="live")


class Const(TensorDictModuleBase):
    def __init__(self, value: float):
        super().__init__()
        self.value, self.in_keys, self.out_keys = value, ["observation"], ["action"]

    def forward(self, td):
        return td.set("action", torch.full((*td.batch_size, 2), self.value))


def test_dual_opponents_are_drawn_per_episode_from_each_games_stream():
    from torchrl_ere.defense.opponents import OpponentMix
    from torchrl_ere.games.victim_protocol import rng_key

    mix = OpponentMix([Const(0.0), Const(1.0)], [0.25, 0.75])
    rng = torch.tensor([[rng_key(s), 0] for s in range(400)])
    start = TensorDict(observation=torch.zeros(400, 3), is_init=torch.ones(400, 1, dtype=torch.bool), rng=rng,
                       batch_size=[400])
    td = mix(start.clone())
    choice = td["opponent"].squeeze(-1)
    assert 0.65 < choice.float().mean() < 0.85  # P(zoo opponent) = 0.75
    assert torch.equal(td["action"][:, 0], choice.float())  # each row played by the player it drew
    assert torch.equal(td["rng"][:, 1], torch.ones(400, dtype=torch.long))  # one draw consumed per game
    alone = mix(start[7:8].clone())  # a game draws the same alone as in a batch
    assert alone["opponent"].item() == choice[7].item()
    # Mid-episode the choice holds; a reset redraws only the games that start again.
    step = td.clone().set("is_init", torch.zeros(400, 1, dtype=torch.bool))
    assert torch.equal(mix(step)["opponent"].squeeze(-1), choice)
    again = td.clone().set("is_init", (torch.arange(400) < 200)[:, None])
    redrawn = mix(again)
    assert torch.equal(redrawn["opponent"].squeeze(-1)[200:], choice[200:])
    assert torch.equal(redrawn["rng"][:, 1], torch.cat([torch.full((200,), 2), torch.ones(200, dtype=torch.long)]))
