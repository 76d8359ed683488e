"""The arrays the games' rules run on: numpy on the host (C MuJoCo) or torch on the simulation's device (MJX).

The rules are written once against ``xp``, the array module of the physics backend (``physics.xp``:
``numpy`` or ``torch``), using only the functions both modules spell the same way (``stack``,
``concatenate``, ``where``, ``hypot``, ``clip``, ``abs``, ``square``, ``sum``, ``any``, ``all``,
``isfinite``, ``zeros``, ``full`` with ``axis=`` / ``keepdims=``), masked assignment and slicing. The
few operations the two spell differently are here. On the C backend ``xp`` is numpy itself, so its
results are the ones the numpy rules always gave.

Examples:
    >>> import numpy as np, torch
    >>> copy(np.ones(2)).tolist(), copy(torch.ones(2)).tolist()
    ([1.0, 1.0], [1.0, 1.0])
    >>> flatnonzero(torch.tensor([False, True, True])).tolist()
    [1, 2]
"""

from __future__ import annotations

from typing import Any

import numpy as np


def is_tensor(x: Any) -> bool:
    """Whether ``x`` is a torch tensor (without importing torch when only numpy is in use)."""
    return type(x).__module__.startswith("torch")


def copy(x):
    """A copy of ``x`` of its own type (numpy's ``copy``, torch's ``clone``)."""
    return x.clone() if is_tensor(x) else x.copy()


def to_numpy(x) -> np.ndarray:
    """``x`` as a host numpy array (a device tensor is copied to the host)."""
    return x.detach().cpu().numpy() if is_tensor(x) else np.asarray(x)


def flatnonzero(x) -> np.ndarray:
    """Host indices of the true entries of the flat bool array ``x``."""
    return np.flatnonzero(to_numpy(x))


def vector_norm(xp, x, axis: int):
    """Euclidean norm along ``axis``."""
    return np.linalg.norm(x, axis=axis) if xp is np else xp.linalg.vector_norm(x, dim=axis)


def asarray(xp, x, *, dtype, device):
    """``x`` (numpy, torch or a scalar sequence) as an ``xp`` array of ``dtype`` on ``device``."""
    if xp is np:
        return np.asarray(to_numpy(x), dtype=dtype)
    return xp.as_tensor(x, dtype=dtype, device=device)
