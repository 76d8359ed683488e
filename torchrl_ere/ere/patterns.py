"""Patterns: k-step windows of an episode's state sequence (the paper, Section 3.3).

An episode of length T has states s_0 .. s_T (its T observations plus the final next-observation).
Pattern p_t = (s_t, ..., s_{t+k-1}) exists for every step t <= T-1 whose window fits, t+k-1 <= T:
stride 1, ``min(T, T-k+2)`` patterns, none when T < k-1. Windows never cross an episode boundary.
Without the final state (``final_state=False``, NECSA's per-step states) a window fits when t+k-1 <= T-1.
Everything here is index arithmetic on whole batches: no loop over steps, patterns or episodes.
"""

from __future__ import annotations

from typing import NamedTuple

import torch
from torch import Tensor

PADS = (None, "edge")


def check_pattern_args(k: int, pad: str | None = None) -> None:
    """Validate a pattern length and padding mode."""
    if not isinstance(k, int) or isinstance(k, bool) or k < 1:
        raise ValueError(f"pattern length k must be an integer >= 1, got {k!r}")
    if pad not in PADS:
        raise ValueError(f"pad must be one of {PADS}, got {pad!r}")


class EpisodeLayout(NamedTuple):
    """Where the episodes of a flat batch of concatenated episodes are.

    Attributes:
        episode: ``[N]`` episode index (0..E-1) of every step.
        t: ``[N]`` time step of every step inside its episode.
        start: ``[E]`` flat index of each episode's first step.
        length: ``[E]`` number of steps of each episode.
    """

    episode: Tensor
    t: Tensor
    start: Tensor
    length: Tensor

    @property
    def end(self) -> Tensor:
        """``[E]`` flat index of each episode's last step."""
        return self.start + self.length - 1


def episode_layout(episode_end: Tensor) -> EpisodeLayout:
    """Layout of a flat ``[N]`` batch whose ``episode_end`` is True at each episode's last step.

    The last step of the batch always closes an episode (a trailing fragment counts as one).
    """
    if episode_end.ndim != 1:
        raise ValueError(f"episode_end must be a flat [N] mask, got shape {tuple(episode_end.shape)}")
    n = episode_end.shape[0]
    if n == 0:
        empty = torch.zeros(0, dtype=torch.long, device=episode_end.device)
        return EpisodeLayout(empty, empty, empty, empty)
    end = episode_end.to(torch.bool).clone()
    end[-1] = True
    end_long = end.long()
    episode = torch.cumsum(end_long, 0) - end_long
    length = torch.bincount(episode)
    start = torch.cumsum(length, 0) - length
    t = torch.arange(n, device=end.device) - start[episode]
    return EpisodeLayout(episode, t, start, length)


class PatternIndex(NamedTuple):
    """Patterns as indices into a state table, so that each state is stored once.

    Attributes:
        states: ``[N + E, D]`` every episode's state sequence s_0..s_T, episodes one after another.
        index: ``[P, k]`` rows of ``states`` forming each pattern; ``states[index]`` is ``[P, k, D]``.
        step: ``[P]`` flat index of each pattern's initial step (the step whose reward it revises).
        layout: the batch's :class:`EpisodeLayout`.
    """

    states: Tensor
    index: Tensor
    step: Tensor
    layout: EpisodeLayout

    def patterns(self) -> Tensor:
        """The ``[P, k, D]`` patterns."""
        return self.states[self.index]


def _flatten(observation: Tensor, next_observation: Tensor, episode_end: Tensor):
    if observation.shape != next_observation.shape:
        raise ValueError(
            f"observation {tuple(observation.shape)} and next observation "
            f"{tuple(next_observation.shape)} must have the same shape"
        )
    if observation.ndim < 2:
        raise ValueError(f"observations must be [N, D] or [B, T, D], got shape {tuple(observation.shape)}")
    if episode_end.shape != observation.shape[:-1]:
        raise ValueError(
            f"episode_end shape {tuple(episode_end.shape)} does not match the observations' batch "
            f"shape {tuple(observation.shape[:-1])}"
        )
    end = episode_end.to(torch.bool)
    if end.ndim > 1:
        end = end.clone()
        end[..., -1] = True  # rows of a [B, T] batch never run into each other
    d = observation.shape[-1]
    return observation.reshape(-1, d), next_observation.reshape(-1, d), end.reshape(-1)


def pattern_index(
    observation: Tensor,
    next_observation: Tensor,
    episode_end: Tensor,
    k: int,
    *,
    pad: str | None = None,
    final_state: bool = True,
) -> PatternIndex:
    """Index every k-step pattern of a batch of episodes (see :func:`extract_patterns`); ``k`` and ``pad``
    as validated by :func:`check_pattern_args` (the revision checks them once, when it is built).
    ``final_state=False``: windows end at s_{T-1} (the table still holds s_T, no pattern reads it)."""
    obs, next_obs, end = _flatten(observation, next_observation, episode_end)
    layout = episode_layout(end)
    n, e = obs.shape[0], layout.length.shape[0]
    step_row = torch.arange(n, device=obs.device) + layout.episode  # s_t of every step
    final_row = layout.end + torch.arange(e, device=obs.device) + 1  # s_T of every episode
    states = obs.new_empty((n + e, obs.shape[1]))
    states[step_row] = obs
    states[final_row] = next_obs[layout.end]

    if pad == "edge":
        step = torch.arange(n, device=obs.device)
    else:
        last = layout.length[layout.episode] - (0 if final_state else 1)  # index of the last usable state
        fits = layout.t + (k - 1) <= last
        step = fits.nonzero().squeeze(-1)
    offsets = torch.arange(k, device=obs.device)
    index = step_row[step].unsqueeze(-1) + offsets
    index = torch.minimum(index, final_row[layout.episode[step]].unsqueeze(-1))  # edge padding
    return PatternIndex(states, index, step, layout)


def extract_patterns(
    observation: Tensor,
    next_observation: Tensor,
    episode_end: Tensor,
    k: int = 3,
    *,
    pad: str | None = None,
) -> tuple[Tensor, Tensor]:
    """Every k-step pattern of a flat batch of concatenated episodes, or of a ``[B, T]`` batch.

    Args:
        observation: ``[N, D]`` (or ``[B, T, D]``) observation s_t of every step.
        next_observation: same shape, s_{t+1}; only each episode's last one is used (as s_T).
        episode_end: ``[N]`` (or ``[B, T]``) bool, True at the last step of each episode. The last
            step of the batch (of each row) always closes an episode.
        k: pattern length.
        pad: ``None`` (the default: steps whose window does not fit get no pattern) or
            ``"edge"`` (repeat s_T so every step has one).

    Returns:
        ``(patterns [P, k, D], step [P])``, ``step`` being the flat index (row-major over ``[B, T]``)
        of each pattern's initial step, in increasing order.

    Examples:
        >>> obs = torch.arange(5.0).unsqueeze(-1)        # two episodes: steps 0-2 and 3-4
        >>> end = torch.tensor([False, False, True, False, True])
        >>> patterns, step = extract_patterns(obs, obs + 1, end, k=3)
        >>> step.tolist()
        [0, 1, 3]
        >>> patterns.squeeze(-1).tolist()
        [[0.0, 1.0, 2.0], [1.0, 2.0, 3.0], [3.0, 4.0, 5.0]]
    """
    check_pattern_args(k, pad)
    idx = pattern_index(observation, next_observation, episode_end, k, pad=pad)
    return idx.patterns(), idx.step
