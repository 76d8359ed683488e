"""EpisodeAssembler: whole finished episodes, in finishing order, out of a stream of collected batches.

A collector cuts episodes at batch boundaries. The assembler joins each batch with the fragments it
held back from earlier batches, returns every episode that is now finished, whole and in the order
the episodes finished, and keeps the unfinished steps (in its ``state_dict``) for the next batch.
It is the first job of the revision transform; it knows nothing of rewards or memories.
"""

from __future__ import annotations

import torch
from tensordict import TensorDict, TensorDictBase
from tensordict.utils import NestedKey, unravel_key
from torch import nn


class EpisodeAssembler(nn.Module):
    """Split ``held fragments + batch`` into (finished episodes, steps to hold), without a loop.

    Steps belong to one trajectory by ``traj_key`` (unique over a run, as TorchRL collectors number
    them) and an episode ends at ``done_key``. Episodes finish in the order of their last step's time
    index in the batch, ties broken by sub-env index (a ``[B, T]`` batch, time last); in a flat batch,
    by their last step's position. Held fragments always come first: they belong to earlier batches.

    Args:
        traj_key: trajectory id of every step.
        done_key: True at each episode's last step.
        mask_key: a batch carrying it (padded ``split_trajs=True`` layouts) is refused: padding loses
            the time order that the finishing order depends on.

    Examples:
        >>> last = torch.tensor([False, True, False])
        >>> batch = TensorDict({"collector": {"traj_ids": torch.tensor([0, 0, 1])},
        ...                     "next": {"done": last.unsqueeze(-1)}}, batch_size=[3])
        >>> assembler = EpisodeAssembler()
        >>> assembler(batch).batch_size, assembler.held_steps
        (torch.Size([2]), 1)
    """

    def __init__(
        self,
        *,
        traj_key: NestedKey = ("collector", "traj_ids"),
        done_key: NestedKey = ("next", "done"),
        mask_key: NestedKey = ("collector", "mask"),
    ):
        super().__init__()
        self.traj_key, self.done_key, self.mask_key = unravel_key(traj_key), unravel_key(done_key), unravel_key(mask_key)
        self._held: TensorDictBase | None = None

    @property
    def held_steps(self) -> int:
        """Steps of unfinished episodes waiting for a later batch."""
        return 0 if self._held is None else self._held.shape[0]

    def drop_held(self) -> int:
        """Forget the unfinished fragments (e.g. when a new collector restarts trajectory ids, which
        must otherwise stay unique over a run); returns how many steps were dropped."""
        dropped, self._held = self.held_steps, None
        return dropped

    def check(self, td: TensorDictBase) -> None:
        """Refuse padded batches (the keys themselves are checked by the caller)."""
        if self.mask_key in td.keys(include_nested=True, leaves_only=True):
            raise ValueError(
                f"padded batch (it has {self.mask_key}): collect with split_trajs=False (and "
                "traj_format='cat' with trajs_per_batch); padding loses the time order of the episodes' ends"
            )

    def forward(self, td: TensorDictBase) -> TensorDictBase:
        """The finished episodes of ``held + td``, flat, one after another in finishing order; holds the rest."""
        finished, self._held = self.split(td)
        return finished

    def split(self, td: TensorDictBase) -> tuple[TensorDictBase, TensorDictBase | None]:
        """``(finished episodes, steps to hold)`` of ``held + td``, changing nothing (see :meth:`hold`)."""
        finished, held, _ = self.split_rows(td)
        return finished, held

    def split_rows(self, td: TensorDictBase) -> tuple[TensorDictBase, TensorDictBase | None, torch.Tensor]:
        """:meth:`split`, plus where each finished step sits in ``td.reshape(-1)`` (``-1``: it came from a
        held fragment of an earlier batch)."""
        self.check(td)
        held = self._held
        flat = td.reshape(td.batch_size.numel())  # not reshape(-1): a [B, 0] batch has no steps
        if held is not None and held.device != flat.device:
            held = held.to(flat.device)
        n, device = flat.shape[0], flat.device
        pos = torch.arange(n, device=device)
        if td.batch_dims >= 2 and n > 0:  # [..., T]: finishing order by time step, then sub-env index
            horizon = td.shape[-1]
            order = (pos % horizon) * (n // horizon) + pos // horizon
        else:
            order = pos
        if held is not None and held.shape[0] > 0:
            held_keys, new_keys = set(held.keys(True, True)), set(flat.keys(True, True))
            if held_keys != new_keys:
                missing, new = sorted(map(str, held_keys - new_keys)), sorted(map(str, new_keys - held_keys))
                raise KeyError(f"batch keys differ from the held fragments' keys: missing {missing}, new {new}")
            flat = torch.cat([held, flat])
            order = torch.cat([torch.full((held.shape[0],), -1, dtype=torch.long, device=device), order])
        traj = flat.get(self.traj_key).reshape(-1)
        done = flat.get(self.done_key).reshape(-1).to(torch.bool)
        perm = torch.argsort(traj, stable=True)  # runs of one trajectory, in time order
        traj, done = traj[perm], done[perm]
        last = done.clone()
        last[:-1] |= traj[1:] != traj[:-1]
        last[-1] = True
        last_long = last.long()
        segment = torch.cumsum(last_long, 0) - last_long
        seg_end = last.nonzero().squeeze(-1)
        finished = done[seg_end]
        step_finished = finished[segment]
        rank = torch.full_like(seg_end, -1)
        finish_order = torch.argsort(order[perm[seg_end[finished]]])
        rank[finished.nonzero().squeeze(-1)[finish_order]] = torch.arange(finish_order.numel(), device=device)
        keep = step_finished.nonzero().squeeze(-1)
        keep = keep[torch.argsort(rank[segment[keep]], stable=True)]
        rest, rows = perm[~step_finished], perm[keep]
        n_held = flat.shape[0] - n
        return flat[rows], (flat[rest] if rest.numel() else None), torch.where(rows >= n_held, rows - n_held, -1)

    def hold(self, held: TensorDictBase | None) -> None:
        """Keep ``held`` (from :meth:`split`) for the next batch, once the caller has used the split."""
        self._held = held

    def get_extra_state(self) -> dict:
        if self._held is None:
            return {"held": None}
        return {"held": {"batch_size": int(self._held.shape[0]), "data": self._held.to_dict()}}

    def set_extra_state(self, state: dict) -> None:
        held = state["held"]
        self._held = None if held is None else TensorDict(held["data"], batch_size=[held["batch_size"]])
