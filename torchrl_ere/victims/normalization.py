"""The adversary's observation normaliser (VecNormalize-style), one class for training and every later use.

``ObservationNormalizer`` is what a trained adversary sees through: ``clip((obs - mean) / sqrt(var + eps),
+-clip)`` with running statistics, or the raw observation when disabled (``norm_obs=false``). The
training env applies it as a TorchRL transform (``torchrl_ere.training.normalization``), the
checkpoint stores its ``state_dict``, and :class:`~torchrl_ere.victims.adversary.AdversaryPlayer`
(``evaluate``, ``match``) applies the same module frozen, so a policy gets the same input everywhere.

Examples:
    >>> import torch
    >>> rms = RunningMeanStd(shape=(1,))
    >>> rms.update(torch.tensor([[1.0], [3.0]]))
    >>> round(rms.mean.item(), 3), round(rms.var.item(), 3)  # a 1e-4-count prior at (0, 1), as SB3's
    (2.0, 1.0)
    >>> norm = ObservationNormalizer(1, clip=10.0)
    >>> norm(torch.tensor([[3.0]])).tolist()  # statistics at their prior: (3 - 0) / 1
    [[3.0]]
    >>> ObservationNormalizer(1, enabled=False)(torch.tensor([[500.0]])).tolist()
    [[500.0]]
"""

from __future__ import annotations

import torch
from torch import nn

from torchrl_ere.running_moments import merge_moments


class RunningMeanStd(nn.Module):
    """Running mean and (population) variance over the leading dims of every update (float64 buffers)."""

    def __init__(self, shape: tuple[int, ...] = ()):
        super().__init__()
        self.register_buffer("mean", torch.zeros(shape, dtype=torch.float64))
        self.register_buffer("var", torch.ones(shape, dtype=torch.float64))
        self.register_buffer("count", torch.tensor(1e-4, dtype=torch.float64))

    def update(self, x: torch.Tensor) -> None:
        """Merge a batch in (:func:`~torchrl_ere.running_moments.merge_moments`)."""
        merged = merge_moments(self.count, self.mean, self.var * self.count, x)
        if merged is None:
            return
        count, mean, m2 = merged
        self.mean.copy_(mean)
        self.var.copy_(m2 / count)
        self.count.copy_(count)

    def normalize(self, x: torch.Tensor, clip: float, eps: float = 1e-8) -> torch.Tensor:
        out = (x.to(self.mean.device, torch.float64) - self.mean) / torch.sqrt(self.var + eps)
        return out.clamp(-clip, clip).to(x.device, x.dtype)


class ObservationNormalizer(nn.Module):
    """``obs -> clip((obs - mean) / std, +-clip)`` (or ``obs`` itself when ``enabled=False``).

    ``update(obs)`` merges observations into the statistics; the caller decides when (the training
    transform: every step in training mode). Statistics, ``clip``, ``eps`` and ``enabled`` are all in
    the ``state_dict``, so a checkpoint restores exactly the function the policy was trained with.
    """

    def __init__(self, obs_dim: int, *, clip: float = 10.0, eps: float = 1e-8, enabled: bool = True):
        super().__init__()
        if not clip > 0:
            raise ValueError(f"ObservationNormalizer: clip must be > 0, got {clip!r}")
        self.rms = RunningMeanStd((obs_dim,))
        self.register_buffer("clip", torch.tensor(float(clip), dtype=torch.float64))
        self.register_buffer("eps", torch.tensor(float(eps), dtype=torch.float64))
        self.register_buffer("enabled", torch.tensor(bool(enabled)))

    @property
    def obs_dim(self) -> int:
        return self.rms.mean.shape[-1]

    def update(self, obs: torch.Tensor) -> None:
        if bool(self.enabled):
            self.rms.update(obs)

    def forward(self, obs: torch.Tensor) -> torch.Tensor:
        if obs.shape[-1] != self.obs_dim:
            raise ValueError(f"ObservationNormalizer: observation has {obs.shape[-1]} entries, expected {self.obs_dim}")
        if not bool(self.enabled):
            return obs
        return self.rms.normalize(obs, float(self.clip), float(self.eps))
