"""The adversary's critic (Gleave et al. 2020): a tanh MLP beside the policy, which is a player's
network and lives in :mod:`torchrl_ere.victims.adversary`.

Examples:
    >>> import torch
    >>> ValueNet(obs_dim=5, hidden=[64, 64])(torch.zeros(3, 5)).shape
    torch.Size([3, 1])
"""

from __future__ import annotations

from typing import Sequence

import torch
from torch import nn

from torchrl_ere.victims.adversary import GaussianPolicyNet, tanh_mlp

__all__ = ["GaussianPolicyNet", "ValueNet"]


class ValueNet(nn.Module):
    """obs -> state value, shape [..., 1] (PPO2 initialisation, gain 1 on the output)."""

    def __init__(self, obs_dim: int, hidden: Sequence[int] = (64, 64)):
        super().__init__()
        self.net = tanh_mlp(obs_dim, 1, hidden, out_gain=1.0)

    def forward(self, obs: torch.Tensor) -> torch.Tensor:
        return self.net(obs)
