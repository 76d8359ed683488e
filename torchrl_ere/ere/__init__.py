"""ERE, the method: patterns, episodic memory, group feedback and the reward revision transform.

Knows nothing about MuJoCo or the games: it reads observations, rewards, done flags, outcomes and
trajectory ids from collected TensorDicts.
"""

from torchrl_ere.ere.feedback import MODES, GroupMean, conditional_revision
from torchrl_ere.ere.memory import EpisodicMemory
from torchrl_ere.ere.patterns import EpisodeLayout, episode_layout, extract_patterns, pattern_index
from torchrl_ere.ere.revision import EpisodicRewardRevision

__all__ = [
    "MODES",
    "EpisodeLayout",
    "EpisodicMemory",
    "EpisodicRewardRevision",
    "GroupMean",
    "conditional_revision",
    "episode_layout",
    "extract_patterns",
    "pattern_index",
]
