"""Group-based episodic feedback (Eq. 4-5) and the conditional reward revision (Eq. 3)."""

from __future__ import annotations

import torch
from torch import Tensor, nn

MODES = ("two_case", "all_case", "historical_score", "memory_only")
"""Eq. 3's cases: ``two_case`` (the method), the ablations ``all_case`` and ``historical_score``, and
``memory_only`` (the memory learns and scores, no reward changes: a control)."""
OUTCOME_CONDITIONED = ("two_case", "historical_score")
"""The modes that revise only won and lost episodes."""


def check_group_size(group_size: int) -> None:
    """Validate a group size n (Eq. 4)."""
    if not isinstance(group_size, int) or isinstance(group_size, bool) or group_size < 1:
        raise ValueError(f"group size n must be an integer >= 1, got {group_size!r}")


class GroupMean(nn.Module):
    """Eq. 4: running mean of episode returns inside consecutive groups of ``group_size`` episodes.

    Episodes are numbered in the order they finish; group m holds episodes (m-1)n+1 .. mn, and the
    i-th episode of a group gets ``mean(R_1 .. R_i)`` of its group, itself included. A new group
    starts empty. The state (episodes seen, sum of the open group) is two buffers, so it is in the
    ``state_dict``. One call handles any number of episodes exactly, without a loop over them.

    Examples:
        >>> group = GroupMean(group_size=3)
        >>> group(torch.tensor([1.0, 2.0])).tolist()
        [1.0, 1.5]
        >>> group(torch.tensor([3.0, 4.0, 5.0])).tolist()
        [2.0, 4.0, 4.5]
    """

    def __init__(self, group_size: int = 100):
        super().__init__()
        check_group_size(group_size)
        self.group_size = group_size
        self.register_buffer("episodes", torch.zeros((), dtype=torch.long))
        self.register_buffer("open_sum", torch.zeros((), dtype=torch.float64))

    def forward(self, returns: Tensor) -> Tensor:
        """Group means ``[E]`` (float64) for returns ``[E]`` in finishing order; advances the state."""
        returns = returns.detach().to(torch.float64).reshape(-1)
        if not torch.isfinite(returns).all():
            raise ValueError("GroupMean: non-finite episode returns (nan/inf) would poison the open group's sum")
        e = returns.shape[0]
        if e == 0:
            return returns
        n = self.group_size
        index = self.episodes + torch.arange(e, device=returns.device)  # global 0-based episode number
        group, position = index // n, index % n
        # Sum within each group by prefix sums: the group's first episode in this call is at
        # local index max(0, group*n - episodes); the open group also carries its earlier returns.
        prefix = torch.cat([returns.new_zeros(1), torch.cumsum(returns, 0)])
        first = (group * n - self.episodes).clamp_min(0)
        group_sum = prefix[1:] - prefix[first]
        group_sum = group_sum + torch.where(group == group[0], self.open_sum, torch.zeros_like(group_sum))
        means = group_sum / (position + 1).to(torch.float64)
        self.episodes.add_(e)
        self.open_sum.fill_(0.0 if self.episodes.item() % n == 0 else group_sum[-1].item())
        return means


def conditional_revision(
    reward: Tensor,
    h_score: Tensor,
    delta: Tensor,
    outcome: Tensor,
    has_pattern: Tensor,
    *,
    eps: float,
    mode: str,
) -> tuple[Tensor, Tensor]:
    """Eq. 3 on flat per-step tensors ``[N]``; returns ``(revised reward, revised mask)``.

    ``two_case``: r += eps*delta if (win and delta > 0) or (loss and delta < 0); ties never.
    ``all_case``: r += eps*delta wherever a pattern starts. ``historical_score``: two_case with h in
    place of delta. ``memory_only``: unchanged. ``outcome`` is the step's episode outcome (+1/0/-1).
    """
    shapes = {name: tuple(t.shape) for name, t in (("reward", reward), ("h_score", h_score), ("delta", delta),
                                                    ("outcome", outcome), ("has_pattern", has_pattern))}
    if len(set(shapes.values())) != 1 or reward.ndim != 1:
        raise ValueError(f"conditional_revision needs flat per-step tensors [N] of one shape, got {shapes}")
    signal = h_score if mode == "historical_score" else delta
    if mode in OUTCOME_CONDITIONED:
        mask = ((outcome == 1) & (signal > 0)) | ((outcome == -1) & (signal < 0))
    elif mode == "all_case":
        mask = torch.ones_like(has_pattern)
    elif mode == "memory_only":
        mask = torch.zeros_like(has_pattern)
    else:
        raise ValueError(f"unknown revision mode {mode!r}; valid: {', '.join(MODES)}")
    mask = mask & has_pattern
    bonus = torch.where(mask, eps * signal.to(torch.float64), torch.zeros_like(signal, dtype=torch.float64))
    revised = (reward.to(torch.float64) + bonus).to(reward.dtype)
    return revised, mask
