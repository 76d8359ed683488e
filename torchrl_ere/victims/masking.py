"""The masked victim of Gleave et al. (2020): blind to where the opponent is.

The opponent-position block of the victim's observation (``"other_qpos"`` of
``game.observation_layout(agent)``) is frozen at its value in the episode's first observation, i.e.
the scene's initial pose. Contact forces, the ball and the arena distances stay as observed.

Sumo's ``"other_relxy"`` (opponent xy minus own xy) has two readings, :data:`RELXY_MODES`:

* ``"recompute"`` (default, Gleave et al.'s code): gym_compete computes it as
  ``get_other_qpos()[:2] - qpos[:2]`` and Gleave's mask replaces ``get_other_qpos``, so it is the
  frozen opponent xy minus the victim's own *current* xy;
* ``"frozen"``: the whole block frozen at its first observation, like ``"other_qpos"``.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence

import torch
from tensordict import TensorDictBase
from tensordict.nn import TensorDictModuleBase

MASKED_BLOCKS = ("other_qpos", "other_relxy")
RELXY_MODES = ("recompute", "frozen")


def mask_indices(layout: Mapping[str, slice], blocks: Sequence[str] = MASKED_BLOCKS) -> torch.Tensor:
    """Observation indices of the opponent-position blocks present in ``layout``."""
    if "other_qpos" not in layout:
        raise ValueError(f"observation layout has no 'other_qpos' block to mask; blocks: {list(layout)}")
    idx = [i for b in blocks if b in layout for i in range(*layout[b].indices(layout[b].stop))]
    return torch.tensor(sorted(set(idx)), dtype=torch.long)


def relxy_indices(layout: Mapping[str, slice]) -> torch.Tensor | None:
    """``[3, 2]`` indices of (``other_relxy``, the opponent's xy in ``other_qpos``, the own xy in ``qpos``),
    or None when the layout has no ``other_relxy`` block."""
    if "other_relxy" not in layout:
        return None
    first = lambda block: layout[block].indices(layout[block].stop)[0]  # noqa: E731
    return torch.tensor([[first(b), first(b) + 1] for b in ("other_relxy", "other_qpos", "qpos")], dtype=torch.long)


class MaskedVictim(TensorDictModuleBase):
    """Wraps a player so it sees the opponent frozen at its initial pose.

    The frozen values live in the tensordict under ``state_key`` (victim protocol), captured
    wherever ``is_init`` is True. The wrapped player gets the masked observation; the caller's
    ``"observation"`` entry is left as observed. ``relxy`` (:func:`relxy_indices`) recomputes the
    relative xy from the frozen opponent xy and the current own xy (``"recompute"``); None keeps every
    masked index frozen.

    Examples:
        >>> from tensordict import TensorDict
        >>> from torchrl_ere.victims.players import ZeroPlayer
        >>> masked = MaskedVictim(ZeroPlayer(2), torch.tensor([1]))
        >>> td = masked(TensorDict(observation=torch.tensor([0.0, 5.0]), is_init=torch.tensor([True])))
        >>> td = masked(TensorDict(observation=torch.tensor([1.0, 7.0]), is_init=torch.tensor([False]),
        ...                        mask_frozen_obs=td["mask_frozen_obs"]))
        >>> td["mask_frozen_obs"].tolist()
        [5.0]
    """

    def __init__(self, player: TensorDictModuleBase, indices: torch.Tensor | Sequence[int], *,
                 state_key: str = "mask_frozen_obs", relxy: torch.Tensor | None = None):
        super().__init__()
        self.player = player
        self.register_buffer("indices", torch.as_tensor(indices, dtype=torch.long))
        if self.indices.ndim != 1 or self.indices.numel() == 0:
            raise ValueError(f"mask indices must be a non-empty 1-D list, got {self.indices.tolist()}")
        if relxy is not None and tuple(relxy.shape) != (3, 2):
            raise ValueError(f"relxy indices must be [3, 2] (relxy, other xy, own xy), got {tuple(relxy.shape)}")
        self.register_buffer("relxy", relxy)
        self.state_key = state_key
        self.in_keys = [*player.in_keys, state_key]
        self.out_keys = [*player.out_keys, state_key]

    @property
    def deterministic(self) -> bool:
        return getattr(self.player, "deterministic", True)

    def set_seed(self, seed: int) -> None:
        if callable(getattr(self.player, "set_seed", None)):
            self.player.set_seed(seed)

    def forward(self, td: TensorDictBase) -> TensorDictBase:
        obs = td.get("observation")
        is_init = td.get("is_init").to(torch.bool)
        current = obs[..., self.indices]
        frozen = td.get(self.state_key, None)
        if frozen is None:
            if not bool(is_init.all()):
                raise RuntimeError(f"MaskedVictim: '{self.state_key}' missing on a non-initial step; the env "
                                   "must pass the victim's extra tensordict keys back in (victim protocol)")
            frozen = current
        frozen = torch.where(is_init, current, frozen)
        masked = obs.clone()
        masked[..., self.indices] = frozen
        if self.relxy is not None:  # at the first step nothing is masked yet: keep the observed value there
            masked[..., self.relxy[0]] = torch.where(is_init, obs[..., self.relxy[0]],
                                                     masked[..., self.relxy[1]] - obs[..., self.relxy[2]])
        inner = td.clone(recurse=False)
        inner.set("observation", masked)
        inner = self.player(inner)
        for key in inner.keys():  # the action and everything the player carries (recurrent state, "rng")
            if key != "observation":
                td.set(key, inner.get(key))
        td.set(self.state_key, frozen)
        return td
