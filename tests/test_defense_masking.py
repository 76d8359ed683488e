"""The masked victim's relative-xy readings (Gleave et al.'s code recomputes it; frozen is the alternative)."""

from __future__ import annotations

import pytest
import torch
from tensordict import TensorDict
from tensordict.nn import TensorDictModuleBase

from torchrl_ere.victims.masking import MaskedVictim, mask_indices, relxy_indices
from torchrl_ere.victims.players import game_info, make_player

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
    layout = game_info("SumoAnts").layouts[0]
    player = make_player("zoo:1", "SumoAnts", 0, masked=True, zoo_dir=zoo_dir)
    assert player.relxy.tolist() == relxy_indices(layout).tolist()
    assert make_player("zoo:1", "SumoAnts", 0, masked=True, zoo_dir=zoo_dir, mask_relxy="frozen").relxy is None
    assert make_player("zoo:1", "KickAndDefend", 0, masked=True, zoo_dir=zoo_dir).relxy is None  # no relxy block
    with pytest.raises(ValueError, match="mask_relxy must be one of recompute, frozen, got 'live'"):
        make_player("zoo:1", "SumoAnts", 0, masked=True, zoo_dir=zoo_dir, mask_relxy="live")
