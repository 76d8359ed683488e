"""Recurrent PPO on TorchRL's ``LSTMModule``: hidden states live in the tensordict, reset at ``is_init``.

Collection runs the policy one step at a time (``LSTMModule`` in sequential mode reads the stored
state ``h_t``, zeroes it where ``is_init`` is set, and writes ``("next", h_{t+1})``); every step's
input state is kept in the batch. Training cuts each game's ``[T]`` frames into sequences of
``sequence_length`` and runs the networks over them in recurrent mode from the state stored at each
sequence's first step (and from zero at every ``is_init`` inside a sequence), as stable-baselines'
recurrent PPO2 does with its per-env rollouts.

Values for GAE are computed once per batch with the collection-time parameters, one step per frame
from the stored states (:func:`bootstrap_values`), so GAE itself needs no value network.

Examples:
    >>> import torch
    >>> from tensordict import TensorDict
    >>> data = TensorDict({"h": torch.ones(2, 4, 1, 3), "is_init": torch.tensor([[1, 0, 1, 0], [0] * 4]).bool()[..., None]},
    ...                   batch_size=[2, 4])
    >>> seq = sequences(data, 2, state_keys=["h"])
    >>> seq.batch_size, seq["h"][:, :, 0, 0].tolist()
    (torch.Size([4, 2]), [[0.0, 1.0], [0.0, 1.0], [1.0, 1.0], [1.0, 1.0]])
"""

from __future__ import annotations

from typing import Sequence

import torch
from tensordict import TensorDictBase
from tensordict.nn import TensorDictModuleBase
from torch import nn
from torchrl.modules import LSTMModule


def lstm_module(cell: nn.LSTMCell, *, in_key: str, out_key: str, state_keys: tuple[str, str]) -> LSTMModule:
    """A single-layer ``LSTMModule`` carrying the weights of ``cell``; states ``state_keys`` = (h, c)."""
    module = LSTMModule(input_size=cell.input_size, hidden_size=cell.hidden_size,
                        in_keys=[in_key, *state_keys], out_keys=[out_key, *(("next", k) for k in state_keys)])
    with torch.no_grad():
        for name in ("weight_ih", "weight_hh", "bias_ih", "bias_hh"):
            getattr(module.lstm, f"{name}_l0").copy_(getattr(cell, name))
    return module


def recurrent_state_keys(module: nn.Module) -> list[str]:
    """The hidden-state keys of every ``LSTMModule`` inside ``module`` (their input keys)."""
    return [k for m in module.modules() if isinstance(m, LSTMModule) for k in m.in_keys[1:3]]


@torch.no_grad()
def bootstrap_values(data: TensorDictBase, critic: TensorDictModuleBase, value_key: str = "state_value") -> TensorDictBase:
    """Write ``value_key`` and ``("next", value_key)`` of ``data`` ``[..., T]``, one critic step per frame.

    Root values start from the stored state of each frame (zeroed at ``is_init``); next values run the
    next observation from the state the critic left after that frame (``("next", h)``), which is the
    state the following frame of the same episode starts from, and what a truncated episode needs.
    """
    keys = [k for k in critic.in_keys if k != "is_init"]
    root = data.select(*keys, "is_init", strict=False)
    nxt = data.get("next").select(*keys, strict=False)
    nxt.set("is_init", torch.zeros_like(data.get("is_init")))
    for td, target in ((root, data), (nxt, data.get("next"))):
        flat = td.reshape(-1)
        target.set(value_key, critic(flat).get(value_key).reshape(*td.batch_size, -1))
    return data


def sequences(data: TensorDictBase, length: int, *, state_keys: Sequence[str]) -> TensorDictBase:
    """``[N, T]`` frames -> ``[N * T / length, length]`` sequences; stored states zeroed at ``is_init``.

    Each sequence starts from the state stored at its first frame (the collection-time state).
    """
    if data.ndim != 2:
        raise ValueError(f"sequences need a [games, frames] batch, got batch size {tuple(data.batch_size)}")
    n, t = data.batch_size
    if length < 1 or t % length:
        raise ValueError(f"sequence length {length} must divide the {t} frames each game plays per batch")
    data = data.clone(recurse=False)
    keep = ~data.get("is_init").bool()
    for key in state_keys:
        state = data.get(key)
        data.set(key, state * keep.reshape(*keep.shape[:2], *([1] * (state.ndim - 2))).to(state.dtype))
    return data.reshape(n, t // length, length).reshape(n * (t // length), length)
