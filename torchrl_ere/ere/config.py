"""Config dataclasses of the method: the revision (Eq. 3-5) and its episodic memory (Table 4).

Fields are the constructors' keyword arguments with the paper's defaults; ``__post_init__`` runs the
same validators the constructors run, so a bad value fails when the config is read, before anything
is built. The Hydra groups ``revision`` and ``memory`` are these classes.

Examples:
    >>> cfg = RevisionConfig()
    >>> cfg.k, cfg.n, cfg.eps, cfg.mode
    (3, 100, 0.1, 'two_case')
    >>> RevisionConfig(k=0)
    Traceback (most recent call last):
    ...
    ValueError: revision: pattern length k must be an integer >= 1, got 0
    >>> revision = cfg.make(obs_dim=4, memory=MemoryConfig(hidden=8, mlp=8))
    >>> type(revision).__name__, type(revision.memory).__name__
    ('EpisodicRewardRevision', 'EpisodicMemory')
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Optional

from torchrl_ere.ere.memory import EpisodicMemory, check_memory_args
from torchrl_ere.ere.revision import EpisodicRewardRevision, check_revision_args


def _prefixed(group: str, check, **kwargs) -> None:
    try:
        check(**kwargs)
    except ValueError as err:
        message = str(err).removeprefix(f"{group}: ")
        raise ValueError(f"{group}: {message}") from None


@dataclass
class MemoryConfig:
    """The episodic memory M and how it learns (``EpisodicMemory`` keyword arguments)."""

    hidden: int = 256
    """LSTM hidden size (Table 4)."""
    mlp: int = 512
    """Width of the MLP head's hidden layer (Table 4)."""
    encoder: str = "identity"
    """identity (standardised observation) or random_projection (fixed seeded matrix to proj_dim)."""
    proj_dim: int = 64
    fit_steps: Optional[int] = None
    """Adam steps per batch of finished episodes; null = one epoch over every pattern; 0 freezes it."""
    fit_batch_size: Optional[int] = 1024
    """Patterns per Adam step (null: all patterns of the batch)."""
    lr: float = 1e-3
    """Adam learning rate of the memory (paper: 1e-3)."""

    def __post_init__(self):
        _prefixed("memory", check_memory_args, hidden=self.hidden, mlp=self.mlp, encoder=self.encoder,
                  proj_dim=self.proj_dim, fit_steps=self.fit_steps, fit_batch_size=self.fit_batch_size, lr=self.lr)

    def make(self, obs_dim: int, *, seed: int = 0) -> EpisodicMemory:
        return EpisodicMemory(obs_dim, hidden=self.hidden, mlp=self.mlp, encoder=self.encoder, proj_dim=self.proj_dim,
                              fit_steps=self.fit_steps, fit_batch_size=self.fit_batch_size, lr=self.lr, seed=seed)


@dataclass
class RevisionConfig:
    """The reward revision (``EpisodicRewardRevision`` arguments); mode=none means no revision at all."""

    name: str = "ere"
    """Label used in run names and reports."""
    mode: str = "two_case"
    """two_case (ERE), all_case / historical_score (ablations), none (no revision: Gleave et al.'s PPO)."""
    k: int = 3
    """Pattern length in states; k=1 is the 'state' ablation."""
    n: int = 100
    """Group size of the running mean of episode returns (Eq. 4)."""
    eps: float = 0.1
    """Revision strength (Eq. 3)."""
    pad: Optional[str] = None
    """null (steps without a full pattern stay unrevised) or edge (repeat the final state)."""

    def __post_init__(self):
        _prefixed("revision", check_revision_args, k=self.k, group_size=self.n, eps=self.eps, mode=self.mode,
                  pad=self.pad)

    @property
    def enabled(self) -> bool:
        return self.mode != "none"

    def make(self, obs_dim: int, memory: MemoryConfig, *, seed: int = 0) -> EpisodicRewardRevision | None:
        """The revision transform with its memory; ``None`` when ``mode=none``."""
        if not self.enabled:
            return None
        return EpisodicRewardRevision(memory.make(obs_dim, seed=seed), k=self.k, group_size=self.n, eps=self.eps,
                                      mode=self.mode, pad=self.pad)
