"""Running count, mean and variance of a stream of tensors: the one update both normalisers share.

:class:`~torchrl_ere.victims.normalization.RunningMeanStd` (the adversary's observations and rewards)
and the episodic memory's input and target statistics (:mod:`torchrl_ere.ere.memory`) both merge each
batch in with :func:`merge_moments`; each keeps its own buffers (and so its checkpoint keys).

Examples:
    >>> import torch
    >>> zero = torch.zeros((), dtype=torch.float64)
    >>> count, mean, m2 = merge_moments(zero, zero, zero, torch.tensor([1.0, 3.0]))
    >>> count.item(), mean.item(), (m2 / count).item()
    (2.0, 2.0, 1.0)
"""

from __future__ import annotations

import torch
from torch import Tensor


@torch.no_grad()
def merge_moments(count: Tensor, mean: Tensor, m2: Tensor, x: Tensor) -> tuple[Tensor, Tensor, Tensor] | None:
    """``(count, mean, m2)`` with the batch ``x`` ``[M, *mean.shape]`` merged in (Chan et al.'s parallel
    update, float64 on ``mean``'s device); ``m2`` is the sum of squared deviations (population variance
    ``m2 / count``). None for an empty batch (nothing changes); a non-finite value raises ``ValueError``."""
    x = x.detach().to(mean.device, torch.float64).reshape(-1, *mean.shape)
    if not torch.isfinite(x).all():
        raise ValueError("running statistics: non-finite values (nan/inf) in the update")
    n = x.shape[0]
    if n == 0:
        return None
    delta = x.mean(0) - mean
    total = count + n
    return total, mean + delta * n / total, m2 + x.var(0, unbiased=False) * n + delta.pow(2) * count * n / total
