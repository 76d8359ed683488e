"""VecNormalize-style normalisation in training (Gleave et al. 2020's PPO setup), state in buffers.

- The adversary's one observation normaliser (:mod:`torchrl_ere.victims.normalization`) is the first
  module of the acting policy, so training, checkpoints, ``evaluate`` and ``match`` all apply the same
  function. :func:`normalize_collected` completes a collected batch with it and then merges the
  batch's observations into its statistics, once per batch, wherever the batch was collected (in the
  training process or in collector processes, which receive the statistics with the weights).
- ``ObservationNormalizerTransform``: the same normaliser as an env ``Transform`` (statistics updated on
  every step in training mode), for pipelines that normalise in the env.
- ``ReturnNormalizer``: scales rewards by the running std of the discounted return, as VecNormalize
  does, applied to a collected (and revised) batch before GAE.

Examples:
    >>> import torch
    >>> norm = ReturnNormalizer(gamma=0.5)
    >>> norm.discounted_returns(torch.ones(1, 3, 1), torch.zeros(1, 3, 1, dtype=torch.bool)).flatten().tolist()
    [1.0, 1.5, 1.75]
"""

from __future__ import annotations

import torch
from tensordict import TensorDictBase
from tensordict.utils import NestedKey
from torch import nn
from torchrl.data import Composite, Unbounded
from torchrl.envs import Transform

from torchrl_ere.victims.normalization import ObservationNormalizer, RunningMeanStd


@torch.no_grad()
def normalize_collected(batch: TensorDictBase, normalizer: ObservationNormalizer, *, in_key: NestedKey = "observation",
                        out_key: NestedKey = "observation_norm") -> TensorDictBase:
    """Complete a collected batch and learn from it: ``("next", out_key)`` = ``normalizer(("next", in_key))``
    with the statistics the policy acted on (its ``out_key`` is already in the batch), then merge the
    batch's new observations into the statistics: every ``("next", in_key)`` and the first observation
    of every episode that started in the batch (``step_count == 0``), i.e. what a per-step normaliser
    would have seen. The next batch's policy acts on the merged statistics."""
    if out_key not in batch.keys(True):
        raise KeyError(f"normalize_collected: the batch has no {out_key!r}: the acting policy must write it")
    obs, next_obs = batch.get(in_key), batch.get(("next", in_key))
    batch.set(("next", out_key), normalizer(next_obs))
    started = batch.get("step_count").squeeze(-1) == 0
    normalizer.update(torch.cat([obs[started], next_obs.reshape(-1, next_obs.shape[-1])]))
    return batch


class ObservationNormalizerTransform(Transform):
    """Env transform: ``out_key = normalizer(in_key)``, updating the statistics with every step's
    observations and the first observation of every episode (the games a partial reset restarted)
    while in training mode (``.eval()`` freezes them). ``normalizer`` is the
    :class:`~torchrl_ere.victims.normalization.ObservationNormalizer` the checkpoint stores and the
    trained player applies; the raw observation stays in place for the episodic memory.
    """

    def __init__(self, normalizer: ObservationNormalizer, *, in_key: NestedKey = "observation",
                 out_key: NestedKey = "observation_norm"):
        super().__init__(in_keys=[in_key], out_keys=[out_key])
        self.normalizer = normalizer

    def _apply_transform(self, obs: torch.Tensor) -> torch.Tensor:
        if self.training:
            self.normalizer.update(obs)
        return self.normalizer(obs)

    def _reset(self, tensordict: TensorDictBase, tensordict_reset: TensorDictBase) -> TensorDictBase:
        obs = tensordict_reset.get(self.in_keys[0])
        if self.training:
            restarted = None if tensordict is None else tensordict.get("_reset", None)
            self.normalizer.update(obs if restarted is None else obs[restarted.reshape(obs.shape[:-1])])
        return tensordict_reset.set(self.out_keys[0], self.normalizer(obs))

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
