"""ERE, the method: patterns, episodic memory, group feedback and the reward revision transform.

Knows nothing about MuJoCo or the games: it reads observations, rewards, done flags, outcomes and
trajectory ids from collected TensorDicts. One module per job: ``patterns`` (k-step windows),
``episodes`` (whole episodes out of batches), ``memory`` (M and its fit), ``feedback`` (Eq. 3-5),
``revision`` (the transforms and the memory's contract), ``outcome`` (the outcome from a Gym env's
``info``), ``necsa`` (NECSA's tabular memory and its revision, the Table 8 baseline), ``shaping`` (plain outcome
shaping, a control without a memory), ``config`` (the Hydra
groups ``revision`` and ``memory``), ``diagnostics`` (the memory's accuracy on episodes it was not fitted on),
``collector`` (a collector that yields revised batches).

What this package exports is what a user composes: the revisions, the memories and their contract
(:class:`PatternMemory`: bring a memory of your own), the configs, and the helpers of a training loop.
The supported ways to put the revision into a pipeline:

* ``Collector(postproc=revision)`` with ``unfinished="train"``: every batch keeps its size (the 5-line
  drop-in for TorchRL's PPO script);
* ``revision.revise(batch)`` (or ``revision(batch)``) in the loop, before GAE: the method's
  ``unfinished="hold"``, whose batches hold only finished episodes and so vary in size, skipped by
  :func:`has_steps` when empty. The library's own loop does this rather than a ``postproc`` because it
  times the revision apart from collection, checkpoints the revision with the policy, and skips the update of an
  empty batch;
* :class:`RevisedCollector`, which re-batches held episodes into fixed-size batches;
* a replay buffer's transform (``extend``).

A collector that copies its ``postproc`` (``MultiAsyncCollector``) is refused: the revision learns in place.
"""

from torchrl_ere.ere.collector import RevisedCollector
from torchrl_ere.ere.config import MemoryConfig, NecsaConfig, RevisionConfig
from torchrl_ere.ere.diagnostics import memory_accuracy
from torchrl_ere.ere.memory import EpisodicMemory
from torchrl_ere.ere.necsa import NecsaMemory, NecsaRevision
from torchrl_ere.ere.outcome import OutcomeInfoReader
from torchrl_ere.ere.patterns import extract_patterns
from torchrl_ere.ere.revision import (ERE_KEYS, EpisodicRewardRevision, FixedScore, PatternMemory, RewardRevision,
                                     has_steps)
from torchrl_ere.ere.shaping import OutcomeShaping

__all__ = [
    "ERE_KEYS",
    "EpisodicMemory",
    "EpisodicRewardRevision",
    "FixedScore",
    "MemoryConfig",
    "NecsaConfig",
    "NecsaMemory",
    "NecsaRevision",
    "OutcomeInfoReader",
    "OutcomeShaping",
    "PatternMemory",
    "RevisedCollector",
    "RevisionConfig",
    "RewardRevision",
    "extract_patterns",
    "has_steps",
    "memory_accuracy",
]
