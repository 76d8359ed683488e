"""The episodic memory M (Section 3.3.1, Appendix A.4, Table 4): patterns -> historical scores."""

from __future__ import annotations

import math

import torch
import torch.nn.functional as F
from tensordict.nn import TensorDictModule
from tensordict.utils import NestedKey
from torch import Tensor, nn

from torchrl_ere.running_moments import merge_moments

ENCODERS = ("identity", "random_projection")
PRECISIONS = ("float32", "bfloat16")


def check_memory_args(*, obs_dim: int = 1, hidden: int = 1, mlp: int = 1, encoder: str = "identity",
                      proj_dim: int = 1, fit_steps: int | None = None, fit_batch_size: int | None = None,
                      lr: float = 1e-3, precision: str = "float32") -> None:
    """Validate :class:`EpisodicMemory`'s arguments (also used by its config, before any build)."""
    for name, value in (("obs_dim", obs_dim), ("hidden", hidden), ("mlp", mlp), ("proj_dim", proj_dim)):
        if not isinstance(value, int) or value < 1:
            raise ValueError(f"memory: {name} must be a positive integer, got {value!r}")
    if encoder not in ENCODERS:
        raise ValueError(f"memory: unknown encoder {encoder!r}; valid: {', '.join(ENCODERS)}")
    if fit_steps is not None and (not isinstance(fit_steps, int) or fit_steps < 0):
        raise ValueError(f"memory: fit_steps must be null (one epoch) or an integer >= 0, got {fit_steps!r}")
    if fit_batch_size is not None and (not isinstance(fit_batch_size, int) or fit_batch_size < 1):
        raise ValueError(f"memory: fit_batch_size must be null (all patterns) or an integer >= 1, got {fit_batch_size!r}")
    if not (isinstance(lr, (int, float)) and lr > 0):
        raise ValueError(f"memory: lr must be > 0, got {lr!r}")
    if precision not in PRECISIONS:
        raise ValueError(f"memory: unknown precision {precision!r}; valid: {', '.join(PRECISIONS)}")


def to_memory(memory: nn.Module, states: Tensor, *tensors: Tensor) -> tuple[Tensor, ...]:
    """States (as the memory's dtype) and the other tensors on the memory's device; a memory without
    parameters keeps the states' device (and dtype, float32 for integer states)."""
    param = next(memory.parameters(), None)
    if param is not None:
        device, dtype = param.device, param.dtype
    else:
        device, dtype = states.device, states.dtype if states.is_floating_point() else torch.float32
    return (states.to(device, dtype), *(t.to(device) for t in tensors))


class _RunningMoments(nn.Module):
    """Count, mean and sum of squared deviations of a stream of vectors (float64 buffers)."""

    def __init__(self, shape: tuple[int, ...]):
        super().__init__()
        self.register_buffer("count", torch.zeros((), dtype=torch.float64))
        self.register_buffer("mean", torch.zeros(shape, dtype=torch.float64))
        self.register_buffer("m2", torch.zeros(shape, dtype=torch.float64))

    def update(self, x: Tensor) -> None:
        """Merge a batch ``[M, *shape]`` in (:func:`~torchrl_ere.running_moments.merge_moments`)."""
        merged = merge_moments(self.count, self.mean, self.m2, x)
        if merged is not None:
            for buffer, value in zip((self.count, self.mean, self.m2), merged):
                buffer.copy_(value)

    def std(self, floor: float) -> Tensor:
        var = self.m2 / self.count.clamp_min(1.0)
        return var.sqrt().clamp_min(floor)


class EpisodicMemory(nn.Module):
    """LSTM + MLP regressor from a k-step pattern to the average return of episodes containing it.

    ``[N, k, D]`` patterns -> ``[N]`` historical scores h(p) (Eq. 1). Architecture per Table 4: one-layer
    LSTM (hidden 256) over the k states, last hidden state -> Linear(256, 512) -> Tanh -> Linear(512, 1).

    Two running normalisers live in the module's buffers (and so in its ``state_dict``), updated by
    :meth:`update_stats` - the revision calls it with each batch of finished episodes before fitting:

    * inputs: states are standardised per dimension, ``(x - mean) / std`` clipped to +-``clip``;
    * targets (``target_norm=True``): the head predicts a standardised return and the module outputs
      ``mean_R + std_R * head``. Game returns reach +-1000 (sparse win/loss rewards), a scale a few
      Adam steps at lr 1e-3 cannot reach from a freshly initialised head; this rescaling gives
      scale-free learning and starts h near the average return (so delta starts near 0).

    The paper's LSTM input is 64 wide, "the length of the state"; no game observation has 64 entries,
    so ``encoder="identity"`` (default) feeds the standardised observation and
    ``encoder="random_projection"`` first multiplies it by a fixed seeded Gaussian ``[D, proj_dim]``
    matrix (NECSA-style).

    ``precision="bfloat16"`` runs the memory's products and its LSTM in bfloat16 under autocast (weights,
    Adam and the normalisers stay float32), for CPUs and GPUs with native bfloat16 arithmetic; scores differ
    from float32 ones by about 0.3% of their spread on average. In bfloat16 the LSTM's recurrence is written
    out (on ``self.lstm``'s weights): a pattern starts from the zero state, so its first step needs no
    hidden-state product, and :meth:`score_indexed` computes each state's input projection once for the up
    to k patterns that contain it.

    Args:
        obs_dim: state dimension D.
        hidden: LSTM hidden size.
        mlp: width of the MLP's hidden layer.
        encoder: ``"identity"`` or ``"random_projection"``.
        proj_dim: output width of the random projection.

    Keyword Args:
        target_norm: rescale outputs by the running return statistics (see above).
        clip: clip standardised inputs to +-clip.
        fit_steps: Adam steps per :meth:`fit` call (one call per batch of finished episodes); ``None``
            (default) = one epoch, ``ceil(P / fit_batch_size)`` steps covering every pattern once
            (Algorithm 3's batched form); 0 freezes the memory.
        fit_batch_size: patterns per Adam step, drawn without replacement (``None``: all). Default
            1024, the fastest per pattern of 256 / 1024 / 4096 on 16k-pattern batches here.
        lr: Adam learning rate (paper: 1e-3).
        precision: ``"float32"`` (default) or ``"bfloat16"`` (see above).
        seed: seed of the random projection matrix and of the minibatch draws (in the ``state_dict``).

    Examples:
        >>> memory = EpisodicMemory(obs_dim=4, hidden=16, mlp=32)
        >>> memory(torch.zeros(10, 3, 4)).shape
        torch.Size([10])
        >>> module = memory.as_tensordict_module("pattern")
        >>> from tensordict import TensorDict
        >>> module(TensorDict(pattern=torch.zeros(10, 3, 4), batch_size=[10]))["ere", "h_score"].shape
        torch.Size([10])
    """

    def __init__(
        self,
        obs_dim: int,
        hidden: int = 256,
        mlp: int = 512,
        encoder: str = "identity",
        proj_dim: int = 64,
        *,
        target_norm: bool = True,
        clip: float = 10.0,
        fit_steps: int | None = None,
        fit_batch_size: int | None = 1024,
        lr: float = 1e-3,
        precision: str = "float32",
        seed: int = 0,
    ):
        super().__init__()
        check_memory_args(obs_dim=obs_dim, hidden=hidden, mlp=mlp, encoder=encoder, proj_dim=proj_dim,
                          fit_steps=fit_steps, fit_batch_size=fit_batch_size, lr=lr, precision=precision)
        if not clip > 0:
            raise ValueError(f"EpisodicMemory: clip must be > 0, got {clip!r}")
        self.obs_dim, self.encoder, self.target_norm, self.clip = obs_dim, encoder, target_norm, clip
        self.precision = precision
        self.obs_stats = _RunningMoments((obs_dim,))
        self.target_stats = _RunningMoments(())
        in_dim = obs_dim
        if encoder == "random_projection":
            gen = torch.Generator().manual_seed(seed)
            self.register_buffer("projection", torch.randn(obs_dim, proj_dim, generator=gen) / obs_dim**0.5)
            in_dim = proj_dim
        self.lstm = nn.LSTM(in_dim, hidden, num_layers=1, batch_first=True)
        self.head = nn.Sequential(nn.Linear(hidden, mlp), nn.Tanh(), nn.Linear(mlp, 1))
        self.fit_steps, self.fit_batch_size, self.lr = fit_steps, fit_batch_size, lr
        self.optimizer = torch.optim.Adam(self.parameters(), lr=lr) if fit_steps != 0 else None
        self._generator = torch.Generator().manual_seed(seed)

    def standardise(self, x: Tensor) -> Tensor:
        """Standardise states (any shape ``[..., D]``) with the running input statistics."""
        if self.obs_stats.count.item() == 0:
            return x
        mean = self.obs_stats.mean.to(x.dtype)
        std = self.obs_stats.std(1e-4).to(x.dtype)
        return ((x - mean) / std).clamp(-self.clip, self.clip)

    def forward(self, patterns: Tensor) -> Tensor:
        if patterns.ndim != 3 or patterns.shape[-1] != self.obs_dim:
            raise ValueError(
                f"EpisodicMemory expects patterns [N, k, {self.obs_dim}], got {tuple(patterns.shape)}"
            )
        with self._autocast():
            return self._score_encoded(self._encode(patterns))

    def score_indexed(self, states: Tensor, index: Tensor, *, chunk: int = 2048) -> Tensor:
        """``self(states[index])`` for patterns given as rows ``index [P, k]`` of a state table.

        Each state is standardised once (in bfloat16, its input projection too); the LSTM runs ``chunk``
        patterns at a time on cache-sized blocks gathered from the table, never on all ``[P, k, D]`` at once.
        """
        if states.ndim != 2 or states.shape[-1] != self.obs_dim or index.ndim != 2:
            raise ValueError(
                f"score_indexed expects states [S, {self.obs_dim}] and index [P, k], got "
                f"{tuple(states.shape)} and {tuple(index.shape)}"
            )
        if index.shape[0] == 0:
            return states.new_zeros(0)
        with self._autocast():
            table = self._encode(states)
            if self.precision == "bfloat16":
                table = self._input_gates(table)
                return torch.cat([self._score(self._last_hidden(table[index[i:i + chunk]]))
                                  for i in range(0, index.shape[0], chunk)])
            return torch.cat([self._score_encoded(table[index[i:i + chunk]]) for i in range(0, index.shape[0], chunk)])

    def _autocast(self) -> torch.autocast:
        return torch.autocast(self.obs_stats.mean.device.type, dtype=torch.bfloat16,
                              enabled=self.precision == "bfloat16")

    def _encode(self, x: Tensor) -> Tensor:
        x = self.standardise(x)
        return x @ self.projection.to(x.dtype) if self.encoder == "random_projection" else x

    def _input_gates(self, x: Tensor) -> Tensor:
        """``[..., in_dim]`` encoded states -> ``[..., 4 * hidden]``: the LSTM's input product and both biases."""
        return F.linear(x, self.lstm.weight_ih_l0, self.lstm.bias_ih_l0 + self.lstm.bias_hh_l0)

    def _score_encoded(self, x: Tensor) -> Tensor:
        """``[N, k, in_dim]`` encoded patterns -> their ``[N]`` scores: PyTorch's fused LSTM in float32 (the
        fastest there), the written-out recurrence in bfloat16 (2-3x faster there than the fused one)."""
        if self.precision == "bfloat16":
            return self._score(self._last_hidden(self._input_gates(x)))
        _, (h, _) = self.lstm(x)
        return self._score(h[-1])

    def _last_hidden(self, gates: Tensor) -> Tensor:
        """The LSTM's last hidden state ``[N, hidden]`` over ``[N, k, 4 * hidden]`` input gates, from the zero
        state (PyTorch's gate order i, f, g, o)."""
        i, _, g, o = gates[:, 0].chunk(4, dim=-1)
        cell = i.sigmoid() * g.tanh()
        hidden = o.sigmoid() * cell.tanh()
        for t in range(1, gates.shape[1]):
            i, f, g, o = (gates[:, t] + F.linear(hidden, self.lstm.weight_hh_l0)).chunk(4, dim=-1)
            cell = f.sigmoid() * cell + i.sigmoid() * g.tanh()
            hidden = o.sigmoid() * cell.tanh()
        return hidden

    def _score(self, hidden: Tensor) -> Tensor:
        score = self.head(hidden).squeeze(-1).float()
        if self.target_norm and self.target_stats.count.item() > 0:
            score = score * self.target_stats.std(1e-3).to(score.dtype) + self.target_stats.mean.to(score.dtype)
        return score

    def fit(self, states: Tensor, index: Tensor, targets: Tensor) -> float:
        """Regress every pattern ``states[index]`` to its episode's return (Algorithm 3, batched).

        Merges the batch into the normalisers (each state once), then takes ``fit_steps`` Adam steps
        of MSE on minibatches drawn without replacement. Returns the last minibatch loss (nan if
        frozen or given no pattern).
        """
        if self.optimizer is None or index.shape[0] == 0:
            return float("nan")
        states, index, targets = to_memory(self, states, index, targets)
        self.update_stats(states, targets)
        p = index.shape[0]
        size = p if self.fit_batch_size is None else min(self.fit_batch_size, p)
        steps = math.ceil(p / size) if self.fit_steps is None else self.fit_steps
        repeats = math.ceil(steps * size / p)
        draws = torch.rand(repeats, p, generator=self._generator).argsort(dim=1).reshape(-1)
        draws = draws[: steps * size].reshape(steps, size).to(states.device)
        targets = targets.to(states.dtype)
        with self._autocast():
            encoded = self._encode(states)  # the normalisers are fixed for the epoch: each state once
        with torch.enable_grad():
            for batch in draws:
                with self._autocast():
                    scores = self._score_encoded(encoded[index[batch]])
                loss = F.mse_loss(scores, targets[batch])
                self.optimizer.zero_grad(set_to_none=True)
                loss.backward()
                self.optimizer.step()
        return loss.item()

    @torch.no_grad()
    def update_stats(self, states: Tensor | None = None, targets: Tensor | None = None) -> None:
        """Merge states ``[M, D]`` (each once) and regression targets ``[P]`` into the normalisers."""
        if states is not None:
            if states.ndim != 2 or states.shape[-1] != self.obs_dim:
                raise ValueError(f"update_stats expects states [M, {self.obs_dim}], got {tuple(states.shape)}")
            self.obs_stats.update(states)
        if targets is not None:
            self.target_stats.update(targets.reshape(-1))

    def get_extra_state(self) -> dict:
        return {"optimizer": None if self.optimizer is None else self.optimizer.state_dict(),
                "generator": self._generator.get_state()}

    def set_extra_state(self, state: dict) -> None:
        if self.optimizer is not None and state["optimizer"] is not None:
            self.optimizer.load_state_dict(state["optimizer"])
        self._generator.set_state(state["generator"])

    def as_tensordict_module(
        self, in_key: NestedKey = "pattern", out_key: NestedKey = ("ere", "h_score")
    ) -> TensorDictModule:
        """This memory as a ``TensorDictModule`` reading ``[N, k, D]`` patterns at ``in_key``."""
        return TensorDictModule(self, in_keys=[in_key], out_keys=[out_key])
