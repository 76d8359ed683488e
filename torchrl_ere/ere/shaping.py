"""Plain outcome shaping: a control for ERE that keeps its data path and drops its memory.

:class:`OutcomeShaping` adds the same constant to every step of a won episode and takes it from every
step of a lost one, ``r_t += eps * outcome``; ties are left alone. It assembles whole episodes, holds
unfinished ones and outputs what :class:`~torchrl_ere.ere.EpisodicRewardRevision` outputs, so a run with
it trains on data exactly as old as ERE's, with a reward change of ERE's size (set ``eps`` to ERE's mean
``eps * |delta|``) whose sign is the outcome's. What ERE gains over it is what its memory's per-pattern
scores add.
"""

from __future__ import annotations

import torch
from tensordict import TensorDictBase
from torch import Tensor, nn

from torchrl_ere.ere.patterns import PatternIndex, episode_layout
from torchrl_ere.ere.revision import RewardRevision


class OutcomeShaping(RewardRevision):
    """``r_t += eps * outcome`` on every step of every finished episode (+1 win, -1 loss, 0 tie).

    Outputs as :class:`~torchrl_ere.ere.EpisodicRewardRevision`: ``("ere", "delta")`` is the episode's
    outcome at every step, ``("ere", "h_score")`` is 0 (there is no memory), ``("ere", "revised")`` marks
    the steps of won and lost episodes.

    Args:
        eps: the constant added per step (reward units; >= 0). In the study it is sized like ERE's mean
            ``eps * |delta|`` (``conf/revision/outcome_shaping.yaml`` says from which runs).

    Keyword Args:
        As :class:`~torchrl_ere.ere.EpisodicRewardRevision`, without ``k`` and ``pad`` (no patterns).

    Examples:
        >>> from tensordict import TensorDict
        >>> shaping = OutcomeShaping(eps=0.5)
        >>> last = torch.arange(4).eq(3).unsqueeze(-1)              # one 4-step episode, lost
        >>> batch = TensorDict({
        ...     "observation": torch.zeros(4, 2),
        ...     "collector": {"traj_ids": torch.zeros(4, dtype=torch.long)},
        ...     "next": {"observation": torch.zeros(4, 2), "reward": torch.zeros(4, 1),
        ...              "done": last, "outcome": -last.long()},
        ... }, batch_size=[4])
        >>> shaping(batch)["next", "reward"].squeeze(-1).tolist()
        [-0.5, -0.5, -0.5, -0.5]
    """

    modes = ("outcome_shaping",)

    def __init__(self, eps: float = 0.15, **keys):
        for key in ("k", "pad", "group_size", "mode"):
            if key in keys:
                raise TypeError(f"OutcomeShaping takes no {key!r}: it scores no patterns")
        # no memory: an empty module stands in its place, so that checkpoints and devices work as for ERE
        super().__init__(nn.Module(), k=1, eps=eps, mode="outcome_shaping", **keys)

    @property
    def coefficient(self) -> float:
        return self.eps

    @property
    def warns_on_ties(self) -> bool:
        return True

    def _pattern_index(self, episodes: TensorDictBase, end: Tensor) -> PatternIndex:
        """Every step, without a state table: shaping reads only the episodes' layout."""
        layout = episode_layout(end)
        step = torch.arange(end.shape[0], device=end.device)
        empty = torch.zeros(0, 0, device=end.device)
        return PatternIndex(empty, step.new_zeros(end.shape[0], 0), step, layout)

    def _feedback(self, idx: PatternIndex, returns: Tensor, outcome: Tensor, reward: Tensor):
        step_outcome = outcome[idx.layout.episode].to(torch.float64)
        revised = (reward.to(torch.float64) + self.eps * step_outcome).to(reward.dtype)
        return (revised, torch.zeros_like(step_outcome), step_outcome, step_outcome != 0,
                torch.ones_like(step_outcome, dtype=torch.bool), {})

    def __repr__(self) -> str:
        return f"{type(self).__name__}(eps={self.eps}, unfinished={self.unfinished!r}, held_steps={self.held_steps})"
