"""Checkpoints of a training run: written atomically, in the format :mod:`torchrl_ere.victims.adversary` reads.

A checkpoint is one ``torch.save`` file, serialised in memory, written to ``<path>.tmp``, flushed to disk
and moved into place with ``os.replace`` (:func:`torchrl_ere.cli.write_atomically`), so a killed run never
leaves a half-written file, and a failed write (a full disk) removes its temporary file and raises an
:class:`~torchrl_ere.cli.OutputError` naming the path and the cause. Everything in it is
tensors and plain data (the random generators' states included), so it loads with
``weights_only=True``. Besides the training state it holds ``policy_config`` and ``obs_norm_state``,
all a player needs.
"""

from __future__ import annotations

import io
import random
from pathlib import Path
from typing import Any

import numpy as np
import torch

from torchrl_ere.cli import write_atomically
from torchrl_ere.victims.adversary import CHECKPOINT_NAME, FORMAT_VERSION, PLAYER_KEYS, CheckpointError
from torchrl_ere.victims.adversary import read_checkpoint as load_checkpoint

__all__ = ["CHECKPOINT_NAME", "CheckpointError", "load_checkpoint", "rng_state", "save_checkpoint", "set_rng_state"]


def rng_state() -> dict[str, Any]:
    """Python, NumPy and torch generator states as tensors and plain data."""
    kind, keys, pos, has_gauss, cached = np.random.get_state()
    return {"python": random.getstate(),
            "numpy": {"kind": kind, "keys": torch.from_numpy(keys.astype(np.int64)), "pos": int(pos),
                      "has_gauss": int(has_gauss), "cached_gaussian": float(cached)},
            "torch": torch.get_rng_state()}


def set_rng_state(state: dict[str, Any]) -> None:
    version, internal, gauss = state["python"]
    random.setstate((version, tuple(internal), gauss))
    n = state["numpy"]
    np.random.set_state((n["kind"], n["keys"].numpy().astype(np.uint32), n["pos"], n["has_gauss"], n["cached_gaussian"]))
    torch.set_rng_state(state["torch"])


def save_checkpoint(path: str | Path, state: dict[str, Any]) -> Path:
    """Write ``state`` atomically (tmp file, fsync, os.replace); OutputError when it cannot be written."""
    missing = [k for k in PLAYER_KEYS if k not in state]
    if missing:
        raise ValueError(f"checkpoint state lacks {missing}")
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    data = io.BytesIO()  # torch.save writing to the file itself turns a full disk into a RuntimeError
    torch.save({"format_version": FORMAT_VERSION, **state}, data)
    write_atomically(path, data.getbuffer())
    return path
