"""torchrl_ere: adversarial policy training in two-player competitive games with
Episodic Reward Engineering (ERE), as TorchRL components.

Data path (the paper's Figure 1)::

    Collector -> EpisodicRewardRevision (with its EpisodicMemory) -> GAE -> replay buffer -> ClipPPOLoss

Subpackages:
    ere:      the method (patterns, episodic memory, group feedback, revision); knows nothing of MuJoCo.
    games:    the four gym_compete games on MuJoCo 4 and their TorchRL / Gymnasium envs; know nothing of ERE.
    victims:  the published zoo agents as PyTorch policies, and other players the games embed.
    training: the pieces the Hydra entry points (train, evaluate, report, match) are built from.

Above the subpackages: ``gym_adversary`` (the adversary against an embedded victim as a Gymnasium
env), then the commands (train, retrain, evaluate, match, report, download_zoo) on top.

Importing the package registers the Gymnasium ids and nothing heavier (no torch, no MuJoCo): the
adversary ids name their class by string, so :mod:`torchrl_ere.gym_adversary` loads at the first
``gymnasium.make`` of one; the method's classes (``EpisodicRewardRevision``, ...) load on first access.
"""

from pathlib import Path

import gymnasium

import torchrl_ere.games  # noqa: F401  (registers the two-agent Gymnasium ids; MuJoCo loads on first use)
from torchrl_ere.games.registry import GAME_NAMES

__version__ = "0.2.0.dev0"


def _config_dir() -> Path:
    """The Hydra configs: ``torchrl_ere/conf``, where a wheel installs the top-level ``conf/`` as package data
    (setup.py), else the checkout's ``conf/`` beside this package (a source checkout, an editable install)."""
    package = Path(__file__).resolve().parent
    for folder in (package / "conf", package.parent / "conf"):
        if (folder / "config.yaml").is_file():
            return folder
    raise FileNotFoundError(f"torchrl_ere's Hydra configs are missing: no config.yaml in {package / 'conf'} "
                            f"(a wheel) nor in {package.parent / 'conf'} (a checkout); reinstall torchrl_ere")


CONFIG_DIR = _config_dir()
"""The Hydra configs (``torchrl_ere.train``'s ``config_path``); add yours with ``--config-dir``."""

ADVERSARY_ENV_IDS = {name: f"torchrl_ere/{name}-adversary-v0" for name in GAME_NAMES}
"""The single-agent Gymnasium id of each game (:class:`torchrl_ere.gym_adversary.AdversaryGymEnv`)."""


def _register_adversary_ids() -> None:
    """Registers the adversary ids by string entry point (idempotent): nothing is imported until a make."""
    for name, env_id in ADVERSARY_ENV_IDS.items():
        if env_id not in gymnasium.registry:  # the game ends episodes itself (500 steps): no TimeLimit wrapper
            gymnasium.register(id=env_id, entry_point="torchrl_ere.gym_adversary:AdversaryGymEnv",
                               kwargs={"game": name})


_register_adversary_ids()


_ERE_NAMES = ("EpisodicMemory", "EpisodicRewardRevision", "OutcomeInfoReader", "RevisedCollector", "has_steps")


def __getattr__(name: str):
    # The method's classes load on first use: ``import torchrl_ere`` imports neither torch nor MuJoCo.
    if name in _ERE_NAMES:
        from torchrl_ere import ere

        value = getattr(ere, name)
        globals()[name] = value
        return value
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


__all__ = ["ADVERSARY_ENV_IDS", "CONFIG_DIR", *_ERE_NAMES, "__version__"]
