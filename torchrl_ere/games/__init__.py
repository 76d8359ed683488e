"""The four gym_compete games on MuJoCo 4 (numpy core), and their TorchRL / Gymnasium envs.

Examples:
    >>> game = make_game("SumoAnts")
    >>> obs = game.reset(seed=0)
    >>> [o.shape for o in obs], game.roles
    ([(137,), (137,)], ('agent0', 'agent1'))
"""

import inspect

from torchrl_ere.games.base import CompetitiveGame, StepResult
from torchrl_ere.games.kick_and_defend import KickAndDefend
from torchrl_ere.games.sumo import SumoAnts, SumoHumans
from torchrl_ere.games.you_shall_not_pass import YouShallNotPassHumans

GAMES: dict[str, type[CompetitiveGame]] = {
    cls.name: cls for cls in (SumoAnts, SumoHumans, YouShallNotPassHumans, KickAndDefend)
}


def make_game(name: str, **kwargs) -> CompetitiveGame:
    """Build the game called ``name`` (a key of :data:`GAMES`) with constructor ``kwargs``."""
    if name not in GAMES:
        raise ValueError(f"unknown game {name!r}; valid names: {sorted(GAMES)}")
    valid = [p for p in inspect.signature(GAMES[name]).parameters if p != "self"]
    unknown = sorted(set(kwargs) - set(valid))
    if unknown:
        raise ValueError(f"{name} takes no option(s) {unknown}; its options: {valid}")
    return GAMES[name](**kwargs)


__all__ = ["GAMES", "CompetitiveGame", "KickAndDefend", "StepResult", "SumoAnts", "SumoHumans",
           "YouShallNotPassHumans", "make_game"]

from torchrl_ere.games.torchrl_env import AdversaryEnv, TwoPlayerEnv  # noqa: E402
from torchrl_ere.games import gym_env as _gym_env  # noqa: E402,F401  (registers the Gymnasium ids)

__all__ += ["AdversaryEnv", "TwoPlayerEnv"]
