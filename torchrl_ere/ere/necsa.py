"""NECSA (Li et al. 2023) as a second memory behind the revision transform: the Table 8 baseline.

A tabular episodic memory on a grid abstraction of the state. Each step's state (the observation,
optionally with the action appended, optionally after NECSA's fixed random projection) is clipped to
a range and binned uniformly into ``grid_num`` bins per entry. A pattern is k consecutive abstract
states; its score is the running mean of the returns of the episodes it occurred in, min-max
normalised over all stored patterns. NECSA's revision is unconditional:
``r_t += (score(p_t) - mean score) * eps * scale`` (``scale = 10`` in NECSA's code) for every step
whose pattern is already stored. ERE's two-case rule and group mean (Eq. 3-5) are not used.

Everything is vectorised on int64 keys: the bin tuple of a pattern (its k abstract states, one after
another) is read as one mixed-radix number c = sum_i b_i * grid_num**i, and its key is the pair of
residues ``(c mod A) * 2**31 + (c mod B)`` for two primes A, B < 2**31, computed without ever forming
c. Distinct patterns share a key only if c - c' is a multiple of A * B (about 2**62). The table is a
sorted key tensor with running sums and counts, queried with ``searchsorted``.

Examples:
    >>> grid = GridAbstraction(2, grid_num=4, low=[-2.0, -2.0], high=[2.0, 2.0])
    >>> grid.bins(torch.tensor([[-3.0, 0.5], [1.9, -0.1]])).tolist()
    [[0, 2], [3, 1]]
    >>> grid.state_codes(torch.tensor([[0, 2], [3, 1]]))[:, 0].tolist()   # 0 + 2*4, 3 + 1*4
    [8, 7]
"""

from __future__ import annotations

from typing import Sequence

import torch
from tensordict import TensorDictBase
from tensordict.utils import NestedKey, unravel_key
from torch import Tensor, nn

from torchrl_ere.ere.patterns import PatternIndex, pattern_index
from torchrl_ere.ere.revision import RewardRevision

PRIME_A, PRIME_B = 2_147_483_647, 2_147_483_629  # the two largest primes below 2**31
_SHIFT = 31


def check_necsa_args(*, grid_num: int = 6, low: float = -6.0, high: float = 6.0, proj_dim: int | None = None,
                     action_low: float = -1.0, action_high: float = 1.0, scale: float = 10.0) -> None:
    """Validate NECSA's settings (also used by its config, before anything is built)."""
    if not isinstance(grid_num, int) or isinstance(grid_num, bool) or grid_num < 2:
        raise ValueError(f"necsa: grid_num must be an integer >= 2, got {grid_num!r}")
    for name, lo, hi in (("low/high", low, high), ("action_low/action_high", action_low, action_high)):
        if not lo < hi:
            raise ValueError(f"necsa: {name} must satisfy low < high, got {lo!r} and {hi!r}")
    if proj_dim is not None and (not isinstance(proj_dim, int) or proj_dim < 1):
        raise ValueError(f"necsa: proj_dim must be null (no projection) or a positive integer, got {proj_dim!r}")
    if not scale > 0:
        raise ValueError(f"necsa: scale must be > 0, got {scale!r}")


def _powers(base: int, n: int, prime: int) -> Tensor:
    """``[base**i mod prime for i in range(n)]`` as int64 (exact: every product stays below 2**62)."""
    out, value = [], 1
    for _ in range(n):
        out.append(value)
        value = value * base % prime
    return torch.tensor(out, dtype=torch.int64)


class GridAbstraction(nn.Module):
    """NECSA's abstract state: optional fixed random projection, clipping, uniform bins.

    ``bins(x)`` maps states ``[..., in_dim]`` to bin indices ``[..., dim]`` in ``0..grid_num-1``:
    ``floor((x - low) / unit)`` clipped, ``unit = (high - low) / grid_num``. With ``proj_dim`` the
    state is first multiplied by a fixed ``[in_dim, proj_dim]`` matrix drawn uniformly from [0, 0.1)
    (NECSA's projection, seeded), and the range is projected with it (``low @ P``, ``high @ P``).

    Args:
        in_dim: state width (observation, plus action when appended).
        grid_num: bins per entry.
        low, high: per-entry range ``[in_dim]`` (or one number for all entries).
        proj_dim: width after the projection; ``None``: no projection.
        seed: seed of the projection matrix.
    """

    def __init__(self, in_dim: int, *, grid_num: int = 6, low: float | Sequence[float] = -6.0,
                 high: float | Sequence[float] = 6.0, proj_dim: int | None = None, seed: int = 0):
        super().__init__()
        low_t = torch.as_tensor(low, dtype=torch.float64).expand(in_dim).clone()
        high_t = torch.as_tensor(high, dtype=torch.float64).expand(in_dim).clone()
        if not bool((low_t < high_t).all()):
            raise ValueError("GridAbstraction: every entry needs low < high")
        check_necsa_args(grid_num=grid_num, proj_dim=proj_dim)
        self.in_dim, self.grid_num = in_dim, grid_num
        if proj_dim is not None:
            gen = torch.Generator().manual_seed(seed)
            projection = torch.rand(in_dim, proj_dim, generator=gen, dtype=torch.float64) * 0.1
            self.register_buffer("projection", projection)
            low_t, high_t = low_t @ projection, high_t @ projection
        else:
            self.projection = None
        self.dim = low_t.shape[0]
        if self.dim * (grid_num - 1) >= 2**22:
            raise ValueError(f"GridAbstraction: {self.dim} entries x {grid_num} bins is too wide for exact keys")
        self.register_buffer("low", low_t)
        self.register_buffer("inv_unit", grid_num / (high_t - low_t))
        # Place values of a state's bins in its mixed-radix code, mod A and mod B: [dim, 2]. A code's two
        # residues are one float64 product, exact while every partial sum stays below 2**53.
        self.register_buffer("place", torch.stack([_powers(grid_num, self.dim, PRIME_A),
                                                   _powers(grid_num, self.dim, PRIME_B)], -1).double())
        self.register_buffer("primes", torch.tensor([PRIME_A, PRIME_B], dtype=torch.int64))
        self.register_buffer("state_shift", torch.tensor([pow(grid_num, self.dim, PRIME_A),
                                                          pow(grid_num, self.dim, PRIME_B)], dtype=torch.int64))

    def _bins(self, x: Tensor) -> Tensor:
        """Bin indices as float64 (small exact integers)."""
        if x.shape[-1] != self.in_dim:
            raise ValueError(f"GridAbstraction expects states [..., {self.in_dim}], got {tuple(x.shape)}")
        x = x.to(self.low.device, torch.float64)
        if self.projection is not None:
            x = x @ self.projection
        z = (x - self.low).mul_(self.inv_unit)
        return z.floor_().clamp_(0, self.grid_num - 1)

    def bins(self, x: Tensor) -> Tensor:
        """``[..., dim]`` int64 bin index of every (projected) entry."""
        return self._bins(x).long()

    def state_codes(self, bins: Tensor) -> Tensor:
        """``[..., 2]`` residues mod A and mod B of each state's mixed-radix code ``sum_i b_i * grid_num**i``."""
        return (bins.to(torch.float64) @ self.place).long() % self.primes

    def pattern_keys(self, states: Tensor, index: Tensor) -> Tensor:
        """``[P]`` int64 keys of the patterns ``states[index]`` (``index [P, k]`` rows of ``states``)."""
        codes = self.state_codes(self._bins(states))  # [S, 2]
        k = index.shape[-1]
        place = torch.ones(k, 2, dtype=torch.int64, device=codes.device)
        for j in range(1, k):  # shift**j mod prime: k steps, not one per pattern
            place[j] = place[j - 1] * self.state_shift % self.primes
        residues = (codes[index] * place % self.primes).sum(-2) % self.primes  # [P, 2]
        return residues[..., 0] * (1 << _SHIFT) + residues[..., 1]


class NecsaMemory(nn.Module):
    """NECSA's table: pattern key -> running mean of the returns of the episodes it occurred in.

    ``fit(states, index, targets)`` adds one (return, count) per pattern occurrence (NECSA counts
    each occurrence); ``score_keys`` reads the min-max normalised means. The table (sorted keys,
    sums, counts) lives in the module's extra state, tensors only, so the ``state_dict`` loads with
    ``torch.load(weights_only=True)``.

    Args:
        state_dim: state width (observation, plus the action when appended).
        grid_num, low, high, proj_dim, seed: the :class:`GridAbstraction`.

    Examples:
        >>> memory = NecsaMemory(1, grid_num=2, low=[0.0], high=[2.0])
        >>> states = torch.tensor([[0.5], [1.5], [0.5]])        # bins 0, 1, 0
        >>> memory.fit(states, torch.tensor([[0], [1], [2]]), torch.tensor([1.0, 3.0, 2.0]))
        >>> memory.score_keys(memory.keys(states, torch.tensor([[0], [1]])))
        (tensor([0., 1.], dtype=torch.float64), tensor([True, True]))
        >>> memory.mean_score()
        0.5
    """

    def __init__(self, state_dim: int, *, grid_num: int = 6, low: float | Sequence[float] = -6.0,
                 high: float | Sequence[float] = 6.0, proj_dim: int | None = None, seed: int = 0):
        super().__init__()
        self.abstraction = GridAbstraction(state_dim, grid_num=grid_num, low=low, high=high, proj_dim=proj_dim,
                                           seed=seed)
        self.state_dim = state_dim
        self._keys = torch.zeros(0, dtype=torch.int64)
        self._sum = torch.zeros(0, dtype=torch.float64)
        self._count = torch.zeros(0, dtype=torch.int64)

    @property
    def size(self) -> int:
        """Stored patterns."""
        return self._keys.shape[0]

    def keys(self, states: Tensor, index: Tensor) -> Tensor:
        return self.abstraction.pattern_keys(states, index.to(self.abstraction.low.device))

    def _find(self, keys: Tensor) -> tuple[Tensor, Tensor]:
        """Table position of each key and whether it is stored."""
        if self.size == 0:
            return torch.zeros_like(keys), torch.zeros_like(keys, dtype=torch.bool)
        pos = torch.searchsorted(self._keys, keys).clamp_(max=self.size - 1)
        return pos, self._keys[pos] == keys

    @torch.no_grad()
    def fit(self, states: Tensor, index: Tensor, targets: Tensor, *, keys: Tensor | None = None) -> None:
        """Add every pattern ``states[index]`` (or its precomputed ``keys``) with its episode's return ``targets [P]``."""
        if index.shape[0] == 0:
            return
        keys = (self.keys(states, index) if keys is None else keys).to(self._keys.device)
        unique, inverse = torch.unique(keys, return_inverse=True)  # sorted
        sums = torch.zeros(unique.shape[0], dtype=torch.float64, device=keys.device)
        sums.index_add_(0, inverse, targets.to(keys.device, torch.float64))
        counts = torch.bincount(inverse, minlength=unique.shape[0])
        pos, found = self._find(unique)
        self._sum.index_add_(0, pos[found], sums[found])
        self._count.index_add_(0, pos[found], counts[found])
        new = ~found
        if new.any():  # merge the sorted new keys into the sorted table in one pass
            new_keys = unique[new]
            size = self.size + new_keys.shape[0]
            slot = torch.searchsorted(self._keys, new_keys) + torch.arange(new_keys.shape[0], device=keys.device)
            old = torch.ones(size, dtype=torch.bool, device=keys.device)
            old[slot] = False
            for name, values in (("_keys", new_keys), ("_sum", sums[new]), ("_count", counts[new])):
                merged = values.new_empty(size)
                merged[slot], merged[old] = values, getattr(self, name)
                setattr(self, name, merged)

    def _normalised(self) -> Tensor:
        mean = self._sum / self._count
        lo, hi = mean.min(), mean.max()
        return (mean - lo) / (hi - lo) if hi > lo else torch.zeros_like(mean)

    def score_keys(self, keys: Tensor) -> tuple[Tensor, Tensor]:
        """``(score [P], stored [P])``: min-max normalised mean return of each key (0 where not stored)."""
        keys = keys.to(self._keys.device)
        if self.size == 0:
            return torch.zeros_like(keys, dtype=torch.float64), torch.zeros_like(keys, dtype=torch.bool)
        pos, found = self._find(keys)
        return torch.where(found, self._normalised()[pos], torch.zeros((), dtype=torch.float64)), found

    def mean_score(self) -> float:
        """Mean normalised score over all stored patterns (NECSA's ``score_avg``; 0 when empty)."""
        return self._normalised().mean().item() if self.size else 0.0

    def get_extra_state(self) -> dict:
        return {"keys": self._keys, "sum": self._sum, "count": self._count}

    def set_extra_state(self, state: dict) -> None:
        device = self.abstraction.low.device
        self._keys, self._sum, self._count = (state[k].to(device) for k in ("keys", "sum", "count"))

    def _apply(self, fn, recurse=True):
        super()._apply(fn, recurse)
        self._keys, self._sum, self._count = (fn(t) for t in (self._keys, self._sum, self._count))
        return self


class NecsaRevision(RewardRevision):
    """NECSA's reward revision on the shared revision machinery (episode assembly, patterns, outputs).

    For every batch of finished episodes: abstract each step's state, score each k-step pattern with
    the table as it was before this batch (NECSA shapes an episode with earlier episodes' scores; a
    pattern seen for the first time gets nothing), revise ``r_t += eps * scale * (score(p_t) - mean
    score)`` at each pattern's first step, then add the batch's patterns with their episodes' returns
    to the table. Patterns are windows of k steps inside an episode (NECSA's states are per step, so
    the final next-observation is not one). Outputs as :class:`~torchrl_ere.ere.EpisodicRewardRevision`:
    ``("ere", "h_score")`` holds the normalised score, ``("ere", "delta")`` score - mean score.

    Args:
        memory: a :class:`NecsaMemory` of width ``obs_dim (+ action_dim)``.
        k: pattern length.
        eps: NECSA's epsilon.
        scale: NECSA's fixed factor on eps (10).

    Keyword Args:
        action_key: append this entry (the action) to each step's state; ``None``: observation only.
        Other keys as :class:`~torchrl_ere.ere.EpisodicRewardRevision`.
    """

    modes = ("necsa",)

    def __init__(self, memory: NecsaMemory, k: int = 3, eps: float = 0.2, scale: float = 10.0, *,
                 action_key: NestedKey | None = None, **keys):
        if not isinstance(memory, NecsaMemory):
            raise TypeError(f"NecsaRevision needs a NecsaMemory, got {type(memory).__name__}")
        check_necsa_args(scale=scale)
        super().__init__(memory, k=k, eps=eps, mode="necsa", extra_in_keys=() if action_key is None else (action_key,),
                         **keys)
        self.scale = float(scale)
        self.action_key = None if action_key is None else unravel_key(action_key)

    @property
    def coefficient(self) -> float:
        return self.eps * self.scale

    def _pattern_index(self, episodes: TensorDictBase, end: Tensor) -> PatternIndex:
        states = episodes.get(self.observation_key)
        if self.action_key is not None:
            states = torch.cat([states, episodes.get(self.action_key).to(states.dtype)], -1)
        return pattern_index(states, states, end, self.k, final_state=False)

    def _feedback(self, idx: PatternIndex, returns: Tensor, outcome: Tensor, reward: Tensor):
        memory, step, layout = self.memory, idx.step, idx.layout
        n, device = reward.shape[0], reward.device
        keys = memory.keys(idx.states, idx.index)
        score, stored = memory.score_keys(keys)
        mean_score = memory.mean_score()
        memory.fit(idx.states, idx.index, returns[layout.episode[step]], keys=keys)
        h_step = torch.zeros(n, dtype=torch.float64, device=device)
        delta_step = torch.zeros(n, dtype=torch.float64, device=device)
        mask = torch.zeros(n, dtype=torch.bool, device=device)
        has_pattern = torch.zeros(n, dtype=torch.bool, device=device)
        stored = stored.to(device)
        h_step[step] = score.to(device)
        delta_step[step] = torch.where(stored, score.to(device) - mean_score, 0.0)
        mask[step], has_pattern[step] = stored, True
        revised = (reward.to(torch.float64) + self.coefficient * delta_step).to(reward.dtype)
        stats = {"ere/memory_size": float(memory.size), "ere/mean_score": mean_score,
                 "ere/stored_frac": stored.double().mean().item() if stored.numel() else float("nan")}
        return revised, h_step, delta_step, mask, has_pattern, stats

    def __repr__(self) -> str:
        return (f"{type(self).__name__}(k={self.k}, eps={self.eps}, scale={self.scale}, "
                f"patterns={self.memory.size}, held_steps={self.held_steps})")
