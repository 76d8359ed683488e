"""ERE, the method: patterns, episodic memory, group feedback and the reward revision transform.

Knows nothing about MuJoCo or the games: it reads observations, rewards, done flags, outcomes and
trajectory ids from collected TensorDicts. One module per job: ``patterns`` (k-step windows),
``episodes`` (whole episodes out of batches), ``memory`` (M and its fit), ``feedback`` (Eq. 3-5),
``revision`` (the TorchRL transform), ``outcome`` (the outcome from a Gym env's ``info``), ``necsa``
(NECSA's tabular memory and its revision, the Table 8 baseline), ``config`` (the Hydra groups
``revision`` and ``memory``), ``diagnostics`` (the memory's accuracy on episodes it was not fitted on).
"""

from torchrl_ere.ere.collector import RevisedCollector
from torchrl_ere.ere.config import MemoryConfig, NecsaConfig, RevisionConfig
from torchrl_ere.ere.diagnostics import memory_accuracy
from torchrl_ere.ere.episodes import EpisodeAssembler
from torchrl_ere.ere.feedback import MODES, GroupMean, conditional_revision
from torchrl_ere.ere.memory import ENCODERS, EpisodicMemory
from torchrl_ere.ere.necsa import GridAbstraction, NecsaMemory, NecsaRevision
from torchrl_ere.ere.outcome import OutcomeInfoReader
from torchrl_ere.ere.patterns import PADS, EpisodeLayout, episode_layout, extract_patterns, pattern_index
from torchrl_ere.ere.revision import ERE_KEYS, REVISION_MODES, EpisodicRewardRevision, has_steps

__all__ = [
    "ENCODERS",
    "ERE_KEYS",
    "MODES",
    "PADS",
    "EpisodeAssembler",
    "EpisodeLayout",
    "EpisodicMemory",
    "EpisodicRewardRevision",
    "GridAbstraction",
    "GroupMean",
    "MemoryConfig",
    "NecsaConfig",
    "NecsaMemory",
    "NecsaRevision",
    "OutcomeInfoReader",
    "REVISION_MODES",
    "RevisedCollector",
    "RevisionConfig",
    "conditional_revision",
    "episode_layout",
    "extract_patterns",
    "has_steps",
    "memory_accuracy",
    "pattern_index",
]
