"""VecNormalize-style normalisers (Gleave et al. 2020's PPO setup), with their state in buffers.

- ``RunningMeanStd``: exact running mean/variance (Chan et al.'s parallel update, float64).
- ``ObservationNormalizer``: an env ``Transform`` writing ``clip((obs - mean) / sqrt(var + eps), +-10)`` to
  a new key, updating its statistics on every step while in training mode; the raw observation stays
  in place for the episodic memory and the victim protocol.
- ``ReturnNormalizer``: scales rewards by the running std of the discounted return, as VecNormalize
  does, applied to a collected (and revised) batch before GAE.

Examples:
    >>> import torch
    >>> rms = RunningMeanStd(shape=(1,))
    >>> rms.update(torch.tensor([[1.0], [3.0]]))
    >>> round(rms.mean.item(), 3), round(rms.var.item(), 3)  # a 1e-4-count prior at (0, 1), as SB3's
    (2.0, 1.0)
"""

from __future__ import annotations

import torch
from tensordict import TensorDictBase
from tensordict.utils import NestedKey
from torch import nn
from torchrl.data import Composite, Unbounded
from torchrl.envs import Transform


class RunningMeanStd(nn.Module):
    """Running mean and (population) variance over the leading dims of every update."""

    def __init__(self, shape: tuple[int, ...] = ()):
        super().__init__()
        self.register_buffer("mean", torch.zeros(shape, dtype=torch.float64))
        self.register_buffer("var", torch.ones(shape, dtype=torch.float64))
        self.register_buffer("count", torch.tensor(1e-4, dtype=torch.float64))

    @torch.no_grad()
    def update(self, x: torch.Tensor) -> None:
        x = x.detach().to(self.mean.device, torch.float64).reshape(-1, *self.mean.shape)
        if not torch.isfinite(x).all():
            raise ValueError("RunningMeanStd.update: non-finite values in the input")
        n = x.shape[0]
        if n == 0:
            return
        batch_mean, batch_var = x.mean(0), x.var(0, unbiased=False)
        delta = batch_mean - self.mean
        total = self.count + n
        m2 = self.var * self.count + batch_var * n + delta.pow(2) * self.count * n / total
        self.mean.add_(delta * n / total)
        self.var.copy_(m2 / total)
        self.count.copy_(total)

    def normalize(self, x: torch.Tensor, clip: float, eps: float = 1e-8) -> torch.Tensor:
        out = (x.to(self.mean.device, torch.float64) - self.mean) / torch.sqrt(self.var + eps)
        return out.clamp(-clip, clip).to(x.device, x.dtype)


class ObservationNormalizer(Transform):
    """Env transform: ``out_key = clip((in_key - mean) / std, +-clip)`` with running statistics.

    Statistics update on every reset and step while the transform is in training mode (call
    ``.eval()`` to freeze them for evaluation); they are buffers, so they live in ``state_dict()``.
    """

    def __init__(self, obs_dim: int, *, in_key: NestedKey = "observation", out_key: NestedKey = "observation_norm",
                 clip: float = 10.0, eps: float = 1e-8, update: bool = True):
        super().__init__(in_keys=[in_key], out_keys=[out_key])
        self.rms = RunningMeanStd((obs_dim,))
        self.clip, self.eps, self.update = clip, eps, update

    def _apply_transform(self, obs: torch.Tensor) -> torch.Tensor:
        if self.update and self.training:
            self.rms.update(obs)
        return self.rms.normalize(obs, self.clip, self.eps)

    def _reset(self, tensordict: TensorDictBase, tensordict_reset: TensorDictBase) -> TensorDictBase:
        return self._call(tensordict_reset)

    def transform_observation_spec(self, observation_spec: Composite) -> Composite:
        spec = observation_spec[self.in_keys[0]]
        observation_spec[self.out_keys[0]] = Unbounded(shape=spec.shape, dtype=spec.dtype, device=spec.device)
        return observation_spec


class ReturnNormalizer(nn.Module):
    """VecNormalize's reward scaling: ``r / sqrt(Var[G] + eps)`` clipped, G_t = gamma G_{t-1} + r_t.

    ``reward`` and ``done`` are shaped as TorchRL stores them, ``[*B, T, 1]`` with time the last batch
    dim (``[B, T, 1]`` from a collector, ``[N, 1]`` for concatenated finished episodes): each row carries
    its running return into the next batch, reset at ``done``.
    """

    def __init__(self, gamma: float, clip: float = 10.0, eps: float = 1e-8):
        super().__init__()
        self.gamma, self.clip, self.eps = gamma, clip, eps
        self.rms = RunningMeanStd(())
        self.register_buffer("carry", torch.zeros(0, dtype=torch.float64))

    def discounted_returns(self, reward: torch.Tensor, done: torch.Tensor) -> torch.Tensor:
        """Forward discounted sums G_t per row, restarting after each done, vectorised over time."""
        if reward.ndim < 2 or reward.shape[-1] != 1 or done.shape != reward.shape:
            raise ValueError(f"ReturnNormalizer expects reward and done of shape [*B, T, 1], got "
                             f"{tuple(reward.shape)} and {tuple(done.shape)}")
        rows = reward.reshape(-1, reward.shape[-2]).to(torch.float64)
        ends = done.reshape(rows.shape).bool()
        n_rows, T = rows.shape
        carry = self.carry if self.carry.shape == (n_rows,) else rows.new_zeros(n_rows)
        carry = carry.to(rows.device)
        starts = torch.zeros_like(ends)
        starts[:, 1:] = ends[:, :-1]
        t = torch.arange(T, device=rows.device).expand(n_rows, T)
        seg_start = torch.where(starts, t, torch.zeros_like(t)).cummax(-1).values
        tau = (t - seg_start).to(torch.float64)  # steps since the segment began
        weighted = rows * self.gamma ** (-tau)
        csum = weighted.cumsum(-1)
        returns = self.gamma**tau * (csum - (csum - weighted).gather(-1, seg_start))
        first_segment = seg_start == 0
        returns = returns + torch.where(first_segment, carry[:, None] * self.gamma ** (tau + 1), 0.0)
        self.carry = torch.where(ends[:, -1], 0.0, returns[:, -1])
        return returns.reshape(reward.shape)

    def _load_from_state_dict(self, state_dict, prefix, *args, **kwargs):
        if prefix + "carry" in state_dict:  # its shape is the number of rows of the last batch
            self.carry = torch.empty_like(state_dict[prefix + "carry"])
        super()._load_from_state_dict(state_dict, prefix, *args, **kwargs)

    @torch.no_grad()
    def forward(self, reward: torch.Tensor, done: torch.Tensor) -> torch.Tensor:
        returns = self.discounted_returns(reward, done)
        self.rms.update(returns.reshape(-1))
        scaled = reward.to(torch.float64) / torch.sqrt(self.rms.var.to(reward.device) + self.eps)
        return scaled.clamp(-self.clip, self.clip).to(reward.dtype)
