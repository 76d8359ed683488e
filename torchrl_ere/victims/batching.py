"""Batch-invariant player inference: game i of a batch gets exactly the action it gets alone.

Two things make a policy's output for one row depend on the rest of the batch, and both are fixed here:

* **Matrix products.** BLAS picks its kernels by the number of rows (a single row goes through a
  matrix-vector path, batches through blocked GEMM), so ``policy(obs[:1])`` and ``policy(obs)[:1]``
  differ in the last bits, and physics amplifies that. :func:`blocked` runs a function on fixed
  blocks of :data:`ROW_BLOCK` rows (the last one zero-padded): every row always goes through the
  same kernel at the same shape, whatever the batch size.
* **Sampling.** One generator shared by N games hands each game a different stream than it gets
  alone. :func:`counter_normal` draws from a per-game stream instead: a counter-based generator
  keyed by the game's own ``"rng"`` state ``(key, counter)`` (int64 ``[..., 2]``), which the env
  seeds per game and carries like any recurrent state (victim protocol). Integer hashing only, so
  it is exact on every platform.

Examples:
    >>> import torch
    >>> rng = torch.tensor([[7, 0], [8, 0]])
    >>> z, nxt = counter_normal(rng, 3)
    >>> z.shape, nxt[:, 1].tolist()
    (torch.Size([2, 3]), [1, 1])
    >>> torch.equal(counter_normal(rng[1:], 3)[0], z[1:])  # a game's draw does not depend on the others
    True
"""

from __future__ import annotations

import math
from typing import Callable

import torch
from torch import Tensor

#: Rows per matrix-product block; every player forward runs on blocks of exactly this many rows.
ROW_BLOCK = 32
RNG_KEY = "rng"


def blocked(fn: Callable[..., tuple[Tensor, ...]], *rows: Tensor, block: int = ROW_BLOCK) -> tuple[Tensor, ...]:
    """``fn(*rows)`` computed on fixed blocks of ``block`` rows (leading dim), the last one zero-padded.

    ``fn`` must treat rows independently and return a tuple of tensors with the same leading dim.
    """
    n = rows[0].shape[0]
    pad = (-n) % block
    if pad:
        rows = tuple(torch.cat([r, r.new_zeros(pad, *r.shape[1:])]) for r in rows)
    parts = [fn(*(r[i:i + block] for r in rows)) for i in range(0, n + pad, block)]
    return tuple(torch.cat(out)[:n] for out in zip(*parts))


_LOW32 = 0xFFFFFFFF


def _times_mod32(x: Tensor, c: int) -> Tensor:
    """``x * c mod 2**32`` for uint32 values held in int64, without int64 overflow (``c`` split in halves)."""
    low = x * (c & 0xFFFF)
    high = ((x * (c >> 16)) & 0xFFFF) << 16
    return (low + high) & _LOW32


def _mix32(x: Tensor) -> Tensor:
    """A 32-bit integer finaliser (Wellons' lowbias32) on uint32 values held in int64."""
    x = x ^ (x >> 16)
    x = _times_mod32(x, 0x7FEB352D)
    x = x ^ (x >> 15)
    x = _times_mod32(x, 0x846CA68B)
    return x ^ (x >> 16)


def _counter_bits(rng: Tensor, dim: int) -> tuple[Tensor, Tensor]:
    """24 random bits (int64) for each of ``dim`` draws per row, and the advanced state (exact integer
    ops on ``rng``'s device: no host round trip)."""
    if rng.dtype != torch.int64 or rng.shape[-1] != 2:
        raise ValueError(f"'{RNG_KEY}' must be int64 [..., 2] (key, counter), got {rng.dtype} {tuple(rng.shape)}")
    # the 32-bit words key lo, key hi, counter lo, counter hi (masking makes the arithmetic shift exact)
    words = [rng[..., j:j + 1] >> shift & _LOW32 for j in (0, 1) for shift in (0, 32)]
    h = _mix32(torch.arange(dim, dtype=torch.int64, device=rng.device) + 0x9E3779B9)
    for word in words:
        h = _mix32(h ^ word)
    nxt = rng.clone()
    nxt[..., 1] += 1
    return h >> 8, nxt


def counter_uniform(rng: Tensor, dim: int) -> tuple[Tensor, Tensor]:
    """``dim`` uniforms in (0, 1) (float64) per row from ``rng [..., 2] = (key, counter)``; counter + 1."""
    bits, nxt = _counter_bits(rng, dim)
    return (bits.to(torch.float64) + 0.5) / float(1 << 24), nxt


def _box_muller(u: Tensor) -> tuple[Tensor]:
    dim = u.shape[-1] // 2
    z = torch.sqrt(-2.0 * torch.log(u[..., :dim])) * torch.cos(2.0 * math.pi * u[..., dim:])
    return (z.to(torch.float32),)


def counter_normal(rng: Tensor, dim: int) -> tuple[Tensor, Tensor]:
    """``dim`` standard normals (float32) per row (Box-Muller on :func:`counter_uniform`); next state.

    The integer part is exact at any shape; the transcendental part runs on fixed row blocks (vector
    and scalar ``log``/``cos`` may differ in the last bit).
    """
    u, nxt = counter_uniform(rng.reshape(-1, 2), 2 * dim)
    (z,) = blocked(_box_muller, u)
    return z.reshape(*rng.shape[:-1], dim), nxt.reshape(rng.shape)
