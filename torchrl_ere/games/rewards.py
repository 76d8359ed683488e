"""Training rewards from a game's two reward parts (games.md, baselines.md).

* ``"sparse"``: ``0.01 * reward_remaining`` (+-10 at the end; the papers' default),
* ``"dense"``: ``0.1 * reward_move`` (the shaping term alone),
* ``"anneal"``: ``c * dense + (1 - c) * sparse`` with ``c = max(0, 1 - k / anneal_frames)`` where ``k``
  counts the frames the env produced before this step (from 0, across episodes): Gleave et al.'s
  linear anneal from dense to sparse. An env of ``N`` games produces ``N`` frames per step, so all its
  games share one coefficient; each worker of a ``ParallelEnv`` counts its own frames (with ``W``
  workers pass ``anneal_frames = total_anneal_frames // W``).

Examples:
    >>> schedule = RewardSchedule("anneal", anneal_frames=4)
    >>> schedule(np.array([[0.0, 1000.0]]), np.array([[2.0, 3.0]]), frames=2).tolist()
    [[0.1, 5.15]]
"""

from __future__ import annotations

import numpy as np

from torchrl_ere.games import arrays

REWARD_MODES = ("sparse", "dense", "anneal")
SPARSE_SCALE = 0.01
DENSE_SCALE = 0.1


class RewardSchedule:
    """One of :data:`REWARD_MODES`; ``anneal_frames`` (positive) only for ``"anneal"``."""

    def __init__(self, mode: str = "sparse", anneal_frames: int | None = None):
        if mode not in REWARD_MODES:
            raise ValueError(f"reward={mode!r} is not one of {REWARD_MODES}")
        if mode == "anneal" and (anneal_frames is None or int(anneal_frames) <= 0):
            raise ValueError(f"reward='anneal' needs a positive anneal_frames, got {anneal_frames!r}")
        self.mode = mode
        self.anneal_frames = None if anneal_frames is None else int(anneal_frames)

    def coef(self, frames: int) -> float:
        """Weight of the dense reward after ``frames`` frames (1 -> 0 over ``anneal_frames``)."""
        if self.mode != "anneal":
            return 1.0 if self.mode == "dense" else 0.0
        return max(0.0, 1.0 - frames / self.anneal_frames)

    def __call__(self, reward_remaining: np.ndarray, reward_move: np.ndarray, frames: int) -> np.ndarray:
        """Training rewards (same shape and array type as the parts: numpy float64, or a game's tensors)
        at frame count ``frames``."""
        sparse = SPARSE_SCALE * _floats(reward_remaining)
        if self.mode == "sparse":
            return sparse
        dense = DENSE_SCALE * _floats(reward_move)
        if self.mode == "dense":
            return dense
        c = self.coef(frames)
        return c * dense + (1.0 - c) * sparse


def _floats(x):
    return x if arrays.is_tensor(x) else np.asarray(x, dtype=np.float64)
