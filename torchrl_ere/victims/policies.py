"""PyTorch ports of the zoo networks (gym_compete's ``MlpPolicyValue`` and ``LSTMPolicy``).

Both follow the victim protocol: ``td = policy(td)`` reads ``"observation"`` and ``"is_init"`` and
writes ``"action"``; the LSTM keeps its ``(c, h)`` state in the same tensordict (keys
``"zoo_policy_c"``/``"zoo_policy_h"``), zeroed wherever ``is_init`` is True. Batch dims ``[]`` and
``[B]`` (or more) are supported, and each row's action is independent of the batch it is computed in
(:mod:`torchrl_ere.victims.batching`): sampled actions draw from the row's ``"rng"`` stream when the
tensordict carries one (an env seeds one per game), else from the policy's private generator.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
import torch
from tensordict import TensorDictBase
from tensordict.nn import TensorDictModuleBase
from torch import nn

from torchrl_ere.victims.batching import RNG_KEY, blocked, counter_normal
from torchrl_ere.victims.zoo import Architecture


def split_flat(flat: np.ndarray, shapes: Sequence[tuple[int, ...]]) -> list[np.ndarray]:
    """Cut a flat parameter vector into arrays of ``shapes``, in order; the sizes must add up exactly."""
    total = sum(int(np.prod(s)) for s in shapes)
    if flat.ndim != 1 or flat.size != total:
        raise ValueError(f"parameter vector has {flat.size} floats (shape {flat.shape}), the layout needs {total}")
    out, start = [], 0
    for shape in shapes:
        size = int(np.prod(shape))
        out.append(flat[start:start + size].reshape(shape))
        start += size
    return out


def tf_lstm_to_torch(kernel: np.ndarray, bias: np.ndarray, input_size: int,
                     forget_bias: float = 1.0) -> dict[str, torch.Tensor]:
    """Convert a TF ``BasicLSTMCell`` (kernel ``[in+h, 4h]``, gates i, j, f, o) to ``nn.LSTMCell`` weights.

    PyTorch orders the gates i, f, g, o, so chunks 1 and 2 swap; TF adds ``forget_bias`` to the
    forget gate inside the cell, PyTorch keeps it in the bias.
    """
    hidden = kernel.shape[1] // 4
    if kernel.shape != (input_size + hidden, 4 * hidden) or bias.shape != (4 * hidden,):
        raise ValueError(f"LSTM kernel {kernel.shape} / bias {bias.shape} do not fit input {input_size}")
    order = np.r_[0:hidden, 2 * hidden:3 * hidden, hidden:2 * hidden, 3 * hidden:4 * hidden]
    weight = kernel.T[order]
    b = bias[order].astype(np.float32).copy()
    b[hidden:2 * hidden] += forget_bias
    as_t = lambda a: torch.as_tensor(np.ascontiguousarray(a), dtype=torch.float32)  # noqa: E731
    return {
        "weight_ih": as_t(weight[:, :input_size]),
        "weight_hh": as_t(weight[:, input_size:]),
        "bias_ih": as_t(b),
        "bias_hh": torch.zeros(4 * hidden),
    }


class RunningStatsFilter(nn.Module):
    """gym_compete's frozen ``RunningMeanStd``: mean = sum/count, std = sqrt(max(sumsq/count - mean^2, 1e-2)).

    Computed in float32 as TF did.
    """

    def __init__(self, sum_: np.ndarray, sumsq: np.ndarray, count: np.ndarray):
        super().__init__()
        s, ss, n = (torch.as_tensor(np.asarray(a, np.float32)) for a in (sum_, sumsq, count))
        mean = s / n
        std = torch.sqrt(torch.clamp(ss / n - mean.square(), min=1e-2))
        self.register_buffer("mean", mean)
        self.register_buffer("std", std)

    def normalize(self, x: torch.Tensor, clip: float = 5.0) -> torch.Tensor:
        return ((x - self.mean) / self.std).clamp(-clip, clip)

    def denormalize(self, z: torch.Tensor) -> torch.Tensor:
        return z * self.std + self.mean


def _dense(w: np.ndarray, b: np.ndarray) -> nn.Linear:
    layer = nn.Linear(w.shape[0], w.shape[1])
    with torch.no_grad():
        layer.weight.copy_(torch.as_tensor(w.T.copy()))
        layer.bias.copy_(torch.as_tensor(b.copy()))
    return layer


class ZooPolicy(TensorDictModuleBase):
    """Shared parts: the observation/return filters, the diagonal Gaussian head and the RNG.

    Args:
        arch: the network's kind and dims.
        deterministic: act with the mean (True) or sample ``mean + exp(logstd) * N(0, 1)``.
        seed: seeds a private ``torch.Generator`` for the samples; None uses torch's global RNG.
        compute_value: also run the value tower and write ``"state_value"`` (rescaled by the return
            filter); off by default since the victim only needs actions.
    """

    state_keys: tuple[str, ...] = ()

    def __init__(self, arch: Architecture, *, deterministic: bool = True, seed: int | None = None,
                 compute_value: bool = False):
        super().__init__()
        self.arch = arch
        self.deterministic = bool(deterministic)
        self.compute_value = bool(compute_value)
        self.generator = None if seed is None else torch.Generator().manual_seed(int(seed))
        self.in_keys = ["observation", "is_init", *self.state_keys]
        self.out_keys = ["action", *self.state_keys] + (["state_value"] if compute_value else [])

    def set_seed(self, seed: int) -> None:
        """Restart the private sample stream (e.g. once per ParallelEnv worker)."""
        self.generator = torch.Generator().manual_seed(int(seed))

    def _load_filters(self, retfilter: list[np.ndarray], obsfilter: list[np.ndarray], logstd: np.ndarray):
        self.ret_filter = RunningStatsFilter(*retfilter)
        self.obs_filter = RunningStatsFilter(*obsfilter)
        self.logstd = nn.Parameter(torch.as_tensor(logstd.reshape(-1).copy()))

    def _observation(self, td: TensorDictBase) -> tuple[torch.Tensor, torch.Tensor, torch.Size]:
        obs = td.get("observation", None)
        if obs is None:
            raise KeyError(f"{type(self).__name__} needs an 'observation' entry; got keys {list(td.keys())}")
        if obs.shape[-1] != self.arch.obs_dim:
            raise ValueError(f"{type(self).__name__}: observation has {obs.shape[-1]} entries, "
                             f"the zoo network expects {self.arch.obs_dim}")
        is_init = td.get("is_init", None)
        if is_init is None:
            raise KeyError(f"{type(self).__name__} needs 'is_init' (True at episode start) to reset its state")
        obz = self.obs_filter.normalize(obs.to(torch.float32).reshape(-1, self.arch.obs_dim))
        return obz, is_init.reshape(-1, 1), obs.shape[:-1]

    def _act(self, mean: torch.Tensor, td: TensorDictBase, batch: torch.Size) -> torch.Tensor:
        if self.deterministic:
            return mean
        rng = td.get(RNG_KEY, None)
        if rng is None:
            noise = torch.randn(mean.shape, generator=self.generator, dtype=mean.dtype).to(mean.device)
        else:
            noise, rng = counter_normal(rng.reshape(-1, 2), mean.shape[-1])
            td.set(RNG_KEY, rng.reshape(*batch, 2))
        return mean + self.logstd.exp() * noise

    @staticmethod
    def _write(td: TensorDictBase, name: str, value: torch.Tensor, batch: torch.Size) -> None:
        td.set(name, value.reshape(*batch, *value.shape[1:]))


class ZooMLPPolicy(ZooPolicy):
    """``MlpPolicyValue``, hiddens 64-64, tanh: separate value and policy towers, state-free.

    Flat layout: retfilter(3), obsfilter(2*obs+1), vffc1, vffc2, vffinal, polfc1, polfc2, polfinal
    (each w then b), logstd[1, act].
    """

    def __init__(self, flat: np.ndarray, arch: Architecture, **kwargs):
        super().__init__(arch, **kwargs)
        o, a, h = arch.obs_dim, arch.action_dim, arch.hidden
        shapes = [(), (), (), (o,), (o,), ()]
        for i, j in ((o, h), (h, h), (h, 1), (o, h), (h, h), (h, a)):
            shapes += [(i, j), (j,)]
        p = split_flat(flat, shapes + [(1, a)])
        self._load_filters(p[0:3], p[3:6], p[18])
        self.value_net = nn.Sequential(_dense(*p[6:8]), nn.Tanh(), _dense(*p[8:10]), nn.Tanh(), _dense(*p[10:12]))
        self.policy_net = nn.Sequential(_dense(*p[12:14]), nn.Tanh(), _dense(*p[14:16]), nn.Tanh(), _dense(*p[16:18]))

    def forward(self, td: TensorDictBase) -> TensorDictBase:
        obz, _, batch = self._observation(td)
        if self.compute_value:
            mean, value = blocked(lambda o: (self.policy_net(o), self.value_net(o)), obz)
            self._write(td, "state_value", self.ret_filter.denormalize(value), batch)
        else:
            (mean,) = blocked(lambda o: (self.policy_net(o),), obz)
        self._write(td, "action", self._act(mean, td, batch), batch)
        return td


class _LSTMTower(nn.Module):
    """fc(obs -> 128) + ReLU, BasicLSTMCell(128), fc(128 -> out): one tower of ``LSTMPolicy``."""

    def __init__(self, fc_w, fc_b, kernel, bias, out_w, out_b):
        super().__init__()
        self.fc = _dense(fc_w, fc_b)
        hidden = fc_w.shape[1]
        self.cell = nn.LSTMCell(hidden, kernel.shape[1] // 4)
        self.cell.load_state_dict(tf_lstm_to_torch(kernel, bias, hidden))
        self.out = _dense(out_w, out_b)

    def forward(self, obz, c, h):
        h, c = self.cell(torch.relu(self.fc(obz)), (h, c))
        return self.out(h), c, h


class ZooLSTMPolicy(ZooPolicy):
    """``LSTMPolicy``, hiddens [128, 128]: value and policy towers, each with its own LSTM state.

    Flat layout: retfilter(3), obsfilter(2*obs+1), value tower (fc w, b; LSTM kernel, bias; out w, b),
    policy tower (same, out to act), logstd[1, act].
    """

    state_keys = ("zoo_policy_c", "zoo_policy_h")

    def __init__(self, flat: np.ndarray, arch: Architecture, **kwargs):
        if kwargs.get("compute_value"):
            self.state_keys = self.state_keys + ("zoo_value_c", "zoo_value_h")
        super().__init__(arch, **kwargs)
        o, a, h = arch.obs_dim, arch.action_dim, arch.hidden
        tower = lambda out: [(o, h), (h,), (2 * h, 4 * h), (4 * h,), (h, out), (out,)]  # noqa: E731
        p = split_flat(flat, [(), (), (), (o,), (o,), ()] + tower(1) + tower(a) + [(1, a)])
        self._load_filters(p[0:3], p[3:6], p[18])
        self.value_tower = _LSTMTower(*p[6:12])
        self.policy_tower = _LSTMTower(*p[12:18])

    def _state(self, td: TensorDictBase, key: str, keep: torch.Tensor) -> torch.Tensor:
        n = keep.shape[0]
        s = td.get(key, None)
        if s is None:
            if bool(keep.any()):
                raise RuntimeError(f"{type(self).__name__}: '{key}' missing on a non-initial step; the env must "
                                   "pass the victim's extra tensordict keys back in (victim protocol)")
            return torch.zeros(n, self.arch.hidden, device=keep.device)
        s = s.reshape(n, self.arch.hidden)
        return s * keep

    def forward(self, td: TensorDictBase) -> TensorDictBase:
        obz, is_init, batch = self._observation(td)
        keep = (~is_init.to(torch.bool)).to(obz.dtype)
        mean, c, h = blocked(self.policy_tower, obz, self._state(td, "zoo_policy_c", keep),
                             self._state(td, "zoo_policy_h", keep))
        self._write(td, "action", self._act(mean, td, batch), batch)
        self._write(td, "zoo_policy_c", c, batch)
        self._write(td, "zoo_policy_h", h, batch)
        if self.compute_value:
            v, vc, vh = blocked(self.value_tower, obz, self._state(td, "zoo_value_c", keep),
                                self._state(td, "zoo_value_h", keep))
            self._write(td, "state_value", self.ret_filter.denormalize(v), batch)
            self._write(td, "zoo_value_c", vc, batch)
            self._write(td, "zoo_value_h", vh, batch)
        return td


def build_zoo_policy(flat: np.ndarray, arch: Architecture, **kwargs) -> ZooPolicy:
    """The frozen network of ``arch.kind`` loaded from ``flat`` (its size is checked first)."""
    if flat.size != arch.n_params:
        raise ValueError(f"zoo parameters have {flat.size} floats; a {arch.kind.upper()} policy with obs "
                         f"{arch.obs_dim} and action {arch.action_dim} needs {arch.n_params}")
    cls = {"mlp": ZooMLPPolicy, "lstm": ZooLSTMPolicy}[arch.kind]
    return cls(flat, arch, **kwargs).requires_grad_(False).eval()
