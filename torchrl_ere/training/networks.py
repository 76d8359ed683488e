"""The adversary's networks (Gleave et al. 2020): separate tanh MLPs for policy and value.

The policy is a diagonal Gaussian with a state-independent log-std; weights are initialised as in the
PPO2 baselines (orthogonal, gain sqrt(2) in hidden layers, 0.01 on the action mean, 1 on the value).

Examples:
    >>> import torch
    >>> net = GaussianPolicyNet(obs_dim=5, action_dim=2, hidden=[64, 64])
    >>> loc, scale = net(torch.zeros(3, 5))
    >>> loc.shape, bool((scale == 1).all())
    (torch.Size([3, 2]), True)
"""

from __future__ import annotations

import math
from typing import Sequence

import torch
from torch import nn


def tanh_mlp(in_dim: int, out_dim: int, hidden: Sequence[int], out_gain: float) -> nn.Sequential:
    layers: list[nn.Module] = []
    for width in hidden:
        layers += [nn.Linear(in_dim, width), nn.Tanh()]
        in_dim = width
    layers.append(nn.Linear(in_dim, out_dim))
    for layer in layers:
        if isinstance(layer, nn.Linear):
            nn.init.orthogonal_(layer.weight, gain=out_gain if layer is layers[-1] else math.sqrt(2))
            nn.init.zeros_(layer.bias)
    return nn.Sequential(*layers)


class GaussianPolicyNet(nn.Module):
    """obs -> (loc, scale) of a diagonal Gaussian, scale = exp(log_std) shared across states."""

    def __init__(self, obs_dim: int, action_dim: int, hidden: Sequence[int] = (64, 64), init_log_std: float = 0.0):
        super().__init__()
        self.mean = tanh_mlp(obs_dim, action_dim, hidden, out_gain=0.01)
        self.log_std = nn.Parameter(torch.full((action_dim,), float(init_log_std)))

    def forward(self, obs: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        loc = self.mean(obs)
        return loc, self.log_std.exp().expand_as(loc)


class ValueNet(nn.Module):
    """obs -> state value, shape [..., 1]."""

    def __init__(self, obs_dim: int, hidden: Sequence[int] = (64, 64)):
        super().__init__()
        self.net = tanh_mlp(obs_dim, 1, hidden, out_gain=1.0)

    def forward(self, obs: torch.Tensor) -> torch.Tensor:
        return self.net(obs)
