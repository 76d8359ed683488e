"""Config dataclasses of the method: the revision (Eq. 3-5) and its episodic memory (Table 4).

Fields are the constructors' keyword arguments with the paper's defaults; ``__post_init__`` runs the
same validators the constructors run, so a bad value fails when the config is read, before anything
is built. The Hydra groups ``revision`` and ``memory`` are these classes; a ``memory`` option may instead
name a class of the user's own with ``_target_`` (:func:`memory_config`).

Examples:
    >>> cfg = RevisionConfig()
    >>> cfg.k, cfg.group_size, cfg.eps, cfg.mode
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

import importlib
import inspect
from dataclasses import dataclass, field
from typing import Any, Mapping, Optional, Union

from torch import nn

from torchrl_ere.ere.memory import EpisodicMemory, check_memory_args
from torchrl_ere.ere.necsa import NecsaMemory, NecsaRevision, check_necsa_args
from torchrl_ere.ere.revision import (REVISION_MODES, EpisodicRewardRevision, PatternMemory, RewardRevision,
                                     check_revision_args)
from torchrl_ere.ere.shaping import OutcomeShaping

CONFIG_MODES = ("none", *REVISION_MODES)
"""The config's revision modes: a transform's, or ``none`` (no revision at all: PPO)."""


def _prefixed(group: str, check, **kwargs) -> None:
    try:
        check(**kwargs)
    except ValueError as err:
        message = str(err).removeprefix(f"{group}: ")
        raise ValueError(f"{group}: {message}") from None


@dataclass
class MemoryConfig:
    """The episodic memory M and how it learns (``EpisodicMemory`` keyword arguments): the ``memory=lstm``
    option, the Table 4 LSTM on the standardised observation."""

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
    precision: str = "float32"
    """float32, or bfloat16: the memory's arithmetic under autocast, for hardware with native bfloat16 (weights
    and Adam stay float32): the revision 2.1-2.4x faster on an AVX512-BF16 CPU, scores within 0.3% of their
    spread on average (docs/speed.md)."""

    def __post_init__(self):
        _prefixed("memory", check_memory_args, hidden=self.hidden, mlp=self.mlp, encoder=self.encoder,
                  proj_dim=self.proj_dim, fit_steps=self.fit_steps, fit_batch_size=self.fit_batch_size, lr=self.lr,
                  precision=self.precision)

    def make(self, obs_dim: int, *, seed: int = 0) -> EpisodicMemory:
        return EpisodicMemory(obs_dim, hidden=self.hidden, mlp=self.mlp, encoder=self.encoder, proj_dim=self.proj_dim,
                              fit_steps=self.fit_steps, fit_batch_size=self.fit_batch_size, lr=self.lr,
                              precision=self.precision, seed=seed)


#: What the ``memory`` group holds: the LSTM's settings, or a user's class as ``{"_target_": ..., **arguments}``.
MemorySettings = Union[MemoryConfig, dict]


def memory_config(node: MemoryConfig | Mapping[str, Any]) -> MemorySettings:
    """The ``memory`` group as read, validated: a :class:`MemoryConfig`, or a mapping whose ``_target_`` names an
    ``nn.Module`` class implementing :class:`~torchrl_ere.ere.revision.PatternMemory` (importable, e.g. from
    ``PYTHONPATH``), built as ``Class(obs_dim, **other keys)``, with ``seed=`` when its constructor takes one.
    A mapping without ``_target_`` is the LSTM's (a saved config)."""
    if isinstance(node, MemoryConfig):
        return node
    node = dict(node)
    if "_target_" not in node:
        unknown = sorted(set(node) - set(MemoryConfig.__dataclass_fields__))
        if unknown:
            raise ValueError(f"memory: unknown key(s) {', '.join(unknown)} for the LSTM memory; its keys: "
                             f"{', '.join(MemoryConfig.__dataclass_fields__)} (another class: set memory._target_)")
        return MemoryConfig(**node)
    memory_class(node["_target_"])
    return node


def imported(key: str, target: str) -> Any:
    """What ``key=target`` names (``package.module.Name``), imported."""
    module_name, _, name = str(target).rpartition(".")
    try:
        return getattr(importlib.import_module(module_name), name) if module_name else None
    except (ImportError, AttributeError) as err:
        raise ValueError(f"{key}={target}: cannot import it ({err})") from None


def memory_class(target: str) -> type:
    """The class a ``memory._target_`` names, checked to be a :class:`PatternMemory` ``nn.Module``."""
    cls = imported("memory._target_", target)
    if not (isinstance(cls, type) and issubclass(cls, nn.Module) and all(
            callable(getattr(cls, method, None)) for method in ("fit", "score_indexed"))):
        raise ValueError(f"memory._target_={target} is not an nn.Module class with fit(states, index, targets) and "
                         "score_indexed(states, index) (torchrl_ere.ere.PatternMemory)")
    return cls


def make_memory(memory: MemorySettings, obs_dim: int, *, seed: int = 0) -> PatternMemory:
    """The memory the ``memory`` group describes, for states of ``obs_dim`` entries."""
    if isinstance(memory, MemoryConfig):
        return memory.make(obs_dim, seed=seed)
    kwargs = {key: value for key, value in memory.items() if key != "_target_"}
    cls = memory_class(memory["_target_"])
    if "seed" in inspect.signature(cls).parameters:
        kwargs.setdefault("seed", seed)
    return cls(obs_dim, **kwargs)


@dataclass
class NecsaConfig:
    """NECSA's memory and revision (``mode=necsa``): the typical settings of Li et al. 2023."""

    grid_num: int = 6
    """Bins per state entry."""
    low: float = -6.0
    """Observation range binned (entries outside are clipped to the edge bins)."""
    high: float = 6.0
    proj_dim: Optional[int] = 24
    """Width of NECSA's fixed random projection (uniform [0, 0.1) matrix); null: bin the raw entries. Unprojected,
    a 137-entry SumoAnts state is almost never seen twice (no pattern recurs, nothing is revised)."""
    action: bool = False
    """Append the action to each step's state (NECSA's state_action mode)."""
    action_low: float = -1.0
    action_high: float = 1.0
    scale: float = 10.0
    """NECSA's fixed factor: r += (score - mean score) * eps * scale."""

    def __post_init__(self):
        _prefixed("necsa", check_necsa_args, grid_num=self.grid_num, low=self.low, high=self.high,
                  proj_dim=self.proj_dim, action_low=self.action_low,
                  action_high=self.action_high, scale=self.scale)

    def make(self, obs_dim: int, action_dim: int | None = None, *, seed: int = 0) -> NecsaMemory:
        """The table for states of ``obs_dim`` entries (plus ``action_dim`` when ``action``)."""
        if self.action and not action_dim:
            raise ValueError("revision.necsa.action=true needs the action width (action_dim)")
        extra = action_dim if self.action else 0
        low = [self.low] * obs_dim + [self.action_low] * extra
        high = [self.high] * obs_dim + [self.action_high] * extra
        return NecsaMemory(obs_dim + extra, grid_num=self.grid_num, low=low, high=high, proj_dim=self.proj_dim,
                           seed=seed)


@dataclass
class RevisionConfig:
    """The reward revision (``EpisodicRewardRevision`` arguments); mode=none means no revision at all."""

    name: str = "ere"
    """Label used in run names and reports."""
    mode: str = "two_case"
    """two_case (ERE), all_case / historical_score (ablations), memory_only (a control: the memory learns, no
    reward changes), none (no revision: Gleave et al.'s PPO), necsa (NECSA's table and unconditional revision,
    settings in ``necsa``; the ``memory`` group is not used), outcome_shaping (a control: r += eps * outcome on
    every step of a finished episode, no memory)."""
    k: int = 3
    """Pattern length in states; k=1 is the 'state' ablation."""
    group_size: int = 100
    """n, the episodes per group of the running mean of episode returns (Eq. 4)."""
    eps: float = 0.1
    """Revision strength (Eq. 3); with outcome_shaping, the constant added per step."""
    pad: Optional[str] = None
    """null (steps without a full pattern stay unrevised) or edge (repeat the final state)."""
    unfinished: str = "hold"
    """Steps of episodes still running at a batch's end: hold (train them once their episode finished, revised;
    the method) or train (train them now with the env reward, as fresh as PPO's; revise the rest when it ends)."""
    scoring: str = "after_fit"
    """When the memory scores a batch: after_fit (with the memory just fitted on it: Algorithm 1, the method) or
    before_fit (with the memory earlier batches left: held-out scores, a control)."""
    necsa: NecsaConfig = field(default_factory=NecsaConfig)
    """NECSA's settings, read when mode=necsa."""
    _target_: Optional[str] = None
    """The revision class, a subclass of the mode's (EpisodicRewardRevision; NecsaRevision for necsa) built with
    the same arguments (``package.module.Class``, importable); null: the mode's own."""

    def __post_init__(self):
        if self.mode not in CONFIG_MODES:
            raise ValueError(f"revision: unknown revision mode {self.mode!r}; valid: {', '.join(CONFIG_MODES)}")
        _prefixed("revision", check_revision_args, k=self.k, group_size=self.group_size, eps=self.eps,
                  mode=None if self.mode == "none" else self.mode, pad=self.pad, unfinished=self.unfinished,
                  scoring=self.scoring)
        if self.mode == "necsa" and self.pad is not None:
            raise ValueError("revision: mode=necsa takes whole k-step windows only, pad must be null")
        if self._target_ is not None:
            self.revision_class()

    def revision_class(self) -> type[RewardRevision]:
        """The class :meth:`make` builds: ``_target_``'s, checked to specialise the mode's, or the mode's."""
        base = {"necsa": NecsaRevision, "outcome_shaping": OutcomeShaping}.get(self.mode, EpisodicRewardRevision)
        if self._target_ is None:
            return base
        cls = imported("revision._target_", self._target_)
        if not (isinstance(cls, type) and issubclass(cls, base)):
            raise ValueError(f"revision._target_={self._target_} is not a subclass of {base.__name__} (mode "
                             f"{self.mode}): a revision of your own specialises the mode's class")
        return cls

    @property
    def enabled(self) -> bool:
        return self.mode != "none"

    @property
    def learns_memory(self) -> bool:
        """Whether the revision scores with the ``memory`` group's learnt memory (not: no revision, NECSA's table,
        outcome shaping)."""
        return self.mode not in ("none", "necsa", "outcome_shaping")

    def ignored(self) -> tuple[str, ...]:
        """The groups and keys this revision does not read: setting one is a mistake (the composition refuses it)."""
        if self.mode == "none":
            return ("memory", *(f"revision.{key}" for key in ("k", "group_size", "eps", "pad", "unfinished", "scoring",
                                                                 "necsa", "_target_")))
        if self.mode == "necsa":
            return ("memory", "revision.group_size", "revision.pad", "revision.scoring")
        if self.mode == "outcome_shaping":
            return ("memory", *(f"revision.{key}" for key in ("k", "group_size", "pad", "scoring", "necsa")))
        return ("revision.necsa",)

    def make(self, obs_dim: int, memory: MemorySettings, *, seed: int = 0,
             action_dim: int | None = None) -> RewardRevision | None:
        """The revision transform with its memory; ``None`` when ``mode=none``."""
        if not self.enabled:
            return None
        cls = self.revision_class()
        if self.mode == "necsa":
            return cls(self.necsa.make(obs_dim, action_dim, seed=seed), k=self.k, eps=self.eps, scale=self.necsa.scale,
                       action_key="action" if self.necsa.action else None, unfinished=self.unfinished)
        if self.mode == "outcome_shaping":
            return cls(eps=self.eps, unfinished=self.unfinished)
        return cls(make_memory(memory, obs_dim, seed=seed), k=self.k, group_size=self.group_size, eps=self.eps,
                   mode=self.mode, pad=self.pad, unfinished=self.unfinished, scoring=self.scoring)
