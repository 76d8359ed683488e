"""The four gym_compete games on MuJoCo 4 (rules on numpy or torch arrays), and their TorchRL / Gymnasium envs.

Importing the package is cheap: it loads the name registry (:mod:`torchrl_ere.games.registry`) and
registers the Gymnasium ids; the games (MuJoCo) and the TorchRL envs (torch) load on first use of
one of their names here.

Examples:
    >>> game = make_game("SumoAnts")
    >>> obs = game.reset(seed=0)
    >>> [o.shape for o in obs], game.roles
    ([(137,), (137,)], ('agent0', 'agent1'))
    >>> batch = make_game("SumoAnts", num_games=4, threads=2, seed=0)
    >>> [o.shape for o in batch.reset_games()]
    [(4, 137), (4, 137)]
"""

import importlib

from torchrl_ere.games import gym_env as _gym_env  # noqa: F401  (registers the Gymnasium ids)
from torchrl_ere.games.registry import (GAME_NAMES, PhysicsBackend, check_game_options, default_adversary, game_class,
                                       make_game)

_LAZY = {  # public name -> module that defines it (loaded on first access)
    "CompetitiveGame": "torchrl_ere.games.base",
    "StepResult": "torchrl_ere.games.base",
    "BatchStep": "torchrl_ere.games.base",
    "SumoAnts": "torchrl_ere.games.sumo",
    "SumoHumans": "torchrl_ere.games.sumo",
    "YouShallNotPassHumans": "torchrl_ere.games.you_shall_not_pass",
    "KickAndDefend": "torchrl_ere.games.kick_and_defend",
    "AdversaryEnv": "torchrl_ere.games.torchrl_env",
    "TwoPlayerEnv": "torchrl_ere.games.torchrl_env",
}


def __getattr__(name: str):
    if name == "GAMES":  # name -> class, as before; builds (imports) every game
        value = {n: game_class(n) for n in GAME_NAMES}
    elif name in _LAZY:
        value = getattr(importlib.import_module(_LAZY[name]), name)
    else:
        raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
    globals()[name] = value
    return value


__all__ = ["GAMES", "GAME_NAMES", "AdversaryEnv", "BatchStep", "CompetitiveGame", "KickAndDefend", "PhysicsBackend",
           "StepResult", "SumoAnts", "SumoHumans", "TwoPlayerEnv", "YouShallNotPassHumans", "check_game_options",
           "default_adversary", "game_class", "make_game"]
