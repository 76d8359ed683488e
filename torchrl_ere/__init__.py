"""torchrl_ere: adversarial policy training in two-player competitive games with
Episodic Reward Engineering (ERE), as TorchRL components.

Data path (the paper's Figure 1)::

    Collector -> EpisodicRewardRevision (with its EpisodicMemory) -> GAE -> replay buffer -> ClipPPOLoss

Subpackages:
    ere:      the method (patterns, episodic memory, group feedback, revision); knows nothing of MuJoCo.
    games:    the four gym_compete games on MuJoCo 4 and their TorchRL / Gymnasium envs; know nothing of ERE.
    victims:  the published zoo agents as PyTorch policies, and other players the games embed.
    training: the pieces the Hydra entry points (train, evaluate, report, match) are built from.
"""

from torchrl_ere.ere import EpisodicMemory, EpisodicRewardRevision

__version__ = "0.1.0"

__all__ = ["EpisodicMemory", "EpisodicRewardRevision", "__version__"]
