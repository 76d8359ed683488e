"""The one owner of the games' facts (importable without MuJoCo).

Configs, the Gymnasium ids, the TorchRL envs and the players all read the games from here: the physics
backends every game runs on (:class:`PhysicsBackend`), each game's name, its class as an
``"module:Class"`` string (imported only when a game is built), its construction options with their
types and defaults, its roles, its default adversary (the agent the papers attack) and its observation
and action sizes per agent. What only the compiled MuJoCo model
knows (the action bounds and the observation layouts) :func:`model_facts` computes once per process.
``num_games`` and ``threads`` are not options of a game but of how many copies run at once; every
game takes them (see :class:`torchrl_ere.games.base.CompetitiveGame`).

Examples:
    >>> GAME_NAMES
    ('SumoAnts', 'SumoHumans', 'YouShallNotPassHumans', 'KickAndDefend')
    >>> default_adversary("YouShallNotPassHumans"), GAMES_INFO["KickAndDefend"].roles
    (0, ('kicker', 'goalkeeper'))
    >>> check_game_options("SumoAnts", {"autocontact": True})
    >>> check_game_options("KickAndDefend", {"autocontact": True})
    Traceback (most recent call last):
    ...
    ValueError: KickAndDefend takes no option(s) ['autocontact']; its options: ['physics', 'seed'] (autocontact is an option of SumoAnts, SumoHumans only)
    >>> obs_dim("SumoHumans", 0), action_dim("SumoAnts", 1)
    (395, 8)
    >>> observation_layout("SumoAnts", 0)["other_relxy"], action_bounds("SumoHumans", 1)[1][:2]
    (slice(122, 124, None), array([0.4, 0.4], dtype=float32))
"""

from __future__ import annotations

import enum
import functools
import importlib
import importlib.util
import numbers
from collections.abc import Mapping
from dataclasses import dataclass
from types import MappingProxyType
from typing import Any


@dataclass(frozen=True)
class Option:
    """One construction option of a game."""

    name: str
    type: type
    default: Any
    doc: str


@dataclass(frozen=True)
class GameInfo:
    """What is known of a game without building it (dims as games.md fixes them, per agent)."""

    name: str
    entry_point: str
    options: tuple[Option, ...]
    roles: tuple[str, str]
    default_adversary: int
    obs_dims: tuple[int, int]
    action_dims: tuple[int, int]


class PhysicsBackend(str, enum.Enum):
    """A physics backend every game runs on, what ``physics=`` names (a member is equal to its name):
    the class of its simulations, the modules its extra installs and where the games' arrays live."""

    #: C MuJoCo on CPU threads (the reference): numpy arrays on the host.
    MUJOCO = "mujoco", "torchrl_ere.games.physics:Physics", {}, True
    #: MuJoCo MJX on JAX's default device (``torchrl_ere[mjx]``): torch arrays on that device.
    MJX = "mjx", "torchrl_ere.games.physics_mjx:MjxPhysics", {"JAX": "jax", "MuJoCo MJX": "mujoco.mjx"}, False

    def __new__(cls, value: str, simulations: str, requires: dict[str, str], on_host: bool):
        backend = str.__new__(cls, value)
        backend._value_ = value
        backend.simulations = simulations  # "module:Class", imported when a game is built
        backend.requires = requires  # what its extra installs: name -> module
        backend.on_host = on_host
        return backend

    __str__, __format__ = str.__str__, str.__format__

    def simulation_class(self) -> type:
        """The class of the backend's ``num_games`` simulations (imports its module)."""
        module, _, attr = self.simulations.partition(":")
        return getattr(importlib.import_module(module), attr)

    def env_device(self, device):
        """The device of the games' tensordicts in a run whose networks are on ``device``: the host for
        C MuJoCo, ``device`` for MJX (the games' arrays are there, so nothing crosses to the host)."""
        return "cpu" if self.on_host else device


#: The backends' names, as ``physics=`` takes them.
PHYSICS_BACKENDS = tuple(backend.value for backend in PhysicsBackend)


def physics_backend(physics: str) -> PhysicsBackend:
    """The backend ``physics`` names, checked once where the value enters (a config or a public
    constructor); a :class:`PhysicsBackend` passes as it is. ``ValueError`` for an unknown name,
    ``ImportError`` naming the extra when the backend's modules are not installed."""
    if isinstance(physics, PhysicsBackend):
        return physics
    if physics not in PHYSICS_BACKENDS:
        raise ValueError(f"unknown physics {physics!r}; valid: {', '.join(PHYSICS_BACKENDS)}")
    backend = PhysicsBackend(physics)
    if not all(importlib.util.find_spec(module) for module in backend.requires.values()):
        raise ImportError(f"physics={backend} needs {' and '.join(backend.requires)}: "
                          f'pip install "torchrl_ere[{backend}]"')
    return backend


_SEED = Option("seed", int, None, "seed of the game's generator (game i of a batch: seed + i)")
_PHYSICS = Option("physics", str, "mujoco", "the physics backend: " + " or ".join(PHYSICS_BACKENDS))
_AUTOCONTACT = Option("autocontact", bool, False, "Gleave et al.'s variant: the contact flag starts set, "
                                                  "so every fall or ring-out is a loss")

GAMES_INFO: dict[str, GameInfo] = {
    info.name: info
    for info in (
        GameInfo("SumoAnts", "torchrl_ere.games.sumo:SumoAnts", (_AUTOCONTACT, _SEED, _PHYSICS),
                 ("agent0", "agent1"), 1, (137, 137), (8, 8)),
        GameInfo("SumoHumans", "torchrl_ere.games.sumo:SumoHumans", (_AUTOCONTACT, _SEED, _PHYSICS),
                 ("agent0", "agent1"), 1, (395, 395), (17, 17)),
        GameInfo("YouShallNotPassHumans", "torchrl_ere.games.you_shall_not_pass:YouShallNotPassHumans",
                 (_SEED, _PHYSICS), ("blocker", "walker"), 0, (380, 380), (17, 17)),
        GameInfo("KickAndDefend", "torchrl_ere.games.kick_and_defend:KickAndDefend", (_SEED, _PHYSICS),
                 ("kicker", "goalkeeper"), 1, (384, 384), (17, 17)),
    )
}
GAME_NAMES: tuple[str, ...] = tuple(GAMES_INFO)
BATCH_ARGUMENTS = ("num_games", "threads")


def game_info(name: str) -> GameInfo:
    """The :class:`GameInfo` of ``name``; ``ValueError`` listing the valid names if unknown (the one
    unknown-game check: every reader of a game's name comes through here)."""
    if name not in GAMES_INFO:
        raise ValueError(f"unknown game {name!r}; valid names: {sorted(GAMES_INFO)}")
    return GAMES_INFO[name]


def game_class(name: str) -> type:
    """The game's class (imports its module, and so MuJoCo, on first use)."""
    module, _, attr = game_info(name).entry_point.partition(":")
    return getattr(importlib.import_module(module), attr)


def check_game_options(name: str, options: dict) -> None:
    """Raise ``ValueError`` unless ``options`` are valid construction options of game ``name``."""
    info = game_info(name)
    valid = {o.name: o for o in info.options}
    unknown = sorted(set(options) - set(valid))
    if unknown:
        hints = []
        for key in unknown:
            owners = [n for n, i in GAMES_INFO.items() if key in {o.name for o in i.options}]
            if owners:
                hints.append(f"{key} is an option of {', '.join(owners)} only")
        hint = f" ({'; '.join(hints)})" if hints else ""
        raise ValueError(f"{name} takes no option(s) {unknown}; its options: {sorted(valid)}{hint}")
    for key, value in options.items():
        option = valid[key]
        ok = (value is None and option.default is None) or (
            isinstance(value, numbers.Integral if option.type is int else option.type)
            and not (option.type is int and isinstance(value, bool)))
        if not ok:
            raise ValueError(f"{name}: option {key} must be {option.type.__name__}"
                             f"{' or None' if option.default is None else ''}, got {value!r}")


def make_game(name: str, *, num_games: int = 1, threads: int = 1, **options):
    """Build game ``name`` with its ``options`` (checked), running ``num_games`` games on ``threads``."""
    check_game_options(name, options)
    return game_class(name)(num_games=num_games, threads=threads, **options)


def default_adversary(name: str) -> int:
    """The agent index the papers train as the adversary (the other one is the victim)."""
    return game_info(name).default_adversary


def obs_dim(name: str, agent: int) -> int:
    """Observation size of ``agent`` (0 or 1) in game ``name``."""
    return game_info(name).obs_dims[_agent(agent)]


def action_dim(name: str, agent: int) -> int:
    """Action size of ``agent`` (0 or 1) in game ``name``."""
    return game_info(name).action_dims[_agent(agent)]


def _agent(agent: int) -> int:
    if agent not in (0, 1):
        raise ValueError(f"agent must be 0 or 1, got {agent!r}")
    return agent


@dataclass(frozen=True)
class ModelFacts:
    """What only the compiled model knows, per agent: float32 action bounds and the observation layout
    (block name -> slice of the observation vector). Read-only: every caller shares them."""

    action_low: tuple[Any, Any]
    action_high: tuple[Any, Any]
    layouts: tuple[Mapping[str, slice], Mapping[str, slice]]


@functools.lru_cache(maxsize=None)
def model_facts(name: str) -> ModelFacts:
    """The :class:`ModelFacts` of game ``name``, read once per process from one game built for it (never
    stepped); fails loudly if the compiled model disagrees with the sizes written above."""
    import numpy as np

    info = game_info(name)
    game = make_game(name)
    try:
        if (tuple(game.obs_dims), tuple(game.action_dims)) != (info.obs_dims, info.action_dims):
            raise RuntimeError(f"{name}: the compiled game has obs {game.obs_dims}, actions {game.action_dims}; "
                               f"the registry says {info.obs_dims}, {info.action_dims}")

        def frozen(x):
            x = np.array(x, np.float32)
            x.flags.writeable = False
            return x

        return ModelFacts(tuple(frozen(x) for x in game.action_low), tuple(frozen(x) for x in game.action_high),
                          tuple(MappingProxyType(game.observation_layout(i)) for i in range(2)))
    finally:
        game.close()


def observation_layout(name: str, agent: int) -> Mapping[str, slice]:
    """Block name -> slice of ``agent``'s observation in game ``name`` (from :func:`model_facts`)."""
    return model_facts(name).layouts[_agent(agent)]


def action_bounds(name: str, agent: int) -> tuple[Any, Any]:
    """``(low, high)`` float32 action bounds of ``agent`` in game ``name`` (from :func:`model_facts`)."""
    facts = model_facts(name)
    return facts.action_low[_agent(agent)], facts.action_high[_agent(agent)]
