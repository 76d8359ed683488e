"""Players the games embed: zoo agents, lifeless and random baselines, trained adversaries.

:func:`make_player` turns a spec string into a module following the victim protocol
(``td = player(td)`` reads ``"observation"``/``"is_init"``, writes ``"action"``). The spec grammar
is :func:`parse_player_spec`'s, used by the configs and the commands alike:

* ``zoo:<version>``: a published zoo agent (``zoo:1``, ``zoo:2``, ...; which exist depends on the
  game and side);
* ``zero`` / ``random``: the lifeless and the uniformly random player;
* anything else: the path of a trained adversary checkpoint (or its run directory).
"""

from __future__ import annotations

import functools
import os
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import torch
from tensordict import TensorDictBase
from tensordict.nn import TensorDictModuleBase

from torchrl_ere.victims.adversary import load_adversary_policy
from torchrl_ere.victims.batching import RNG_KEY, counter_uniform
from torchrl_ere.victims.masking import RELXY_MODES, MaskedVictim, mask_indices, relxy_indices
from torchrl_ere.victims.policies import build_zoo_policy
from torchrl_ere.victims.zoo import Architecture, default_zoo_dir, load_zoo_params, zoo_agent, zoo_versions


class ZeroPlayer(TensorDictModuleBase):
    """The lifeless opponent: always the zero action."""

    deterministic = True

    def __init__(self, action_dim: int):
        super().__init__()
        self.action_dim = int(action_dim)
        self.in_keys, self.out_keys = ["observation", "is_init"], ["action"]

    def forward(self, td: TensorDictBase) -> TensorDictBase:
        obs = td.get("observation")
        td.set("action", obs.new_zeros(*obs.shape[:-1], self.action_dim))
        return td


class RandomPlayer(TensorDictModuleBase):
    """Uniform random actions in ``[low, high]``, from a private generator when seeded."""

    deterministic = False

    def __init__(self, low: np.ndarray, high: np.ndarray, seed: int | None = None):
        super().__init__()
        self.register_buffer("low", torch.as_tensor(np.asarray(low, np.float32)))
        self.register_buffer("high", torch.as_tensor(np.asarray(high, np.float32)))
        self.generator = None if seed is None else torch.Generator().manual_seed(int(seed))
        self.in_keys, self.out_keys = ["observation", "is_init"], ["action"]

    def set_seed(self, seed: int) -> None:
        self.generator = torch.Generator().manual_seed(int(seed))

    def forward(self, td: TensorDictBase) -> TensorDictBase:
        batch = td.get("observation").shape[:-1]
        rng = td.get(RNG_KEY, None)
        if rng is None:
            u = torch.rand((*batch, self.low.numel()), generator=self.generator)
        else:  # the game's own stream (victim protocol): independent of the batch it is drawn in
            u, rng = counter_uniform(rng.reshape(-1, 2), self.low.numel())
            u = u.to(torch.float32).reshape(*batch, -1)
            td.set(RNG_KEY, rng.reshape(*batch, 2))
        td.set("action", self.low + (self.high - self.low) * u)
        return td


@dataclass(frozen=True)
class GameInfo:
    """What a player needs to know of a game: dims, action range, observation layout."""

    name: str
    obs_dims: tuple[int, int]
    action_dims: tuple[int, int]
    action_low: tuple[np.ndarray, np.ndarray]
    action_high: tuple[np.ndarray, np.ndarray]
    layouts: tuple[dict[str, slice], dict[str, slice]]

    @classmethod
    def of(cls, game: Any) -> GameInfo:
        return cls(game.name, tuple(game.obs_dims), tuple(game.action_dims),
                   tuple(np.asarray(x, np.float32) for x in game.action_low),
                   tuple(np.asarray(x, np.float32) for x in game.action_high),
                   tuple(dict(game.observation_layout(i)) for i in range(2)))


@functools.lru_cache(maxsize=None)
def _game_info_by_name(name: str) -> GameInfo:
    from torchrl_ere.games import GAMES, make_game

    if name not in GAMES:
        raise ValueError(f"unknown game {name!r}; valid games: {sorted(GAMES)}")
    return GameInfo.of(make_game(name))


def game_info(game: str | Any) -> GameInfo:
    """Dims and layout of a game given by name (built once, never stepped) or as an instance."""
    if isinstance(game, GameInfo):
        return game
    return _game_info_by_name(game) if isinstance(game, str) else GameInfo.of(game)


@dataclass(frozen=True)
class PlayerSpec:
    """A parsed player spec: ``kind`` is a key of :data:`PLAYER_KINDS` or ``"checkpoint"``."""

    kind: str
    version: int | None = None
    path: str | None = None


def parse_player_spec(spec: str) -> PlayerSpec:
    """Parse a player spec (grammar in the module docstring); raises ``ValueError`` on a bad one.

    Examples:
        >>> parse_player_spec("zoo:2")
        PlayerSpec(kind='zoo', version=2, path=None)
        >>> parse_player_spec("zoo:v1")
        Traceback (most recent call last):
        ...
        ValueError: bad zoo player spec 'zoo:v1': expected zoo:<version> with a version >= 1, e.g. zoo:1
    """
    if not isinstance(spec, str) or not spec:
        raise ValueError(f"player spec must be a non-empty string, got {spec!r}")
    kind, sep, arg = spec.partition(":")
    if kind == "zoo":
        if not sep or not arg.isdigit() or int(arg) < 1:
            raise ValueError(f"bad zoo player spec {spec!r}: expected zoo:<version> with a version >= 1, e.g. zoo:1")
        return PlayerSpec("zoo", version=int(arg))
    if spec in PLAYER_KINDS:
        return PlayerSpec(spec)
    return PlayerSpec("checkpoint", path=spec)


def check_player(spec: str, game: str, agent: int, *, zoo_dir: str | os.PathLike | None = None) -> None:
    """Everything a player spec needs exists, without loading it: the zoo version for this game and
    side and the zoo directory, or the checkpoint file. Raises ``ValueError`` / ``FileNotFoundError``."""
    parsed = parse_player_spec(spec)
    if parsed.kind == "zoo":
        versions = zoo_versions(game, agent)
        if parsed.version not in versions:
            raise ValueError(f"there is no zoo agent {spec} for {game} agent{agent}; versions: "
                             + ", ".join(f"zoo:{v}" for v in versions))
        path = Path(zoo_dir) if zoo_dir else default_zoo_dir()
        if not path.is_dir():
            raise FileNotFoundError(f"zoo directory {str(path)!r} does not exist (victim.zoo_dir / TORCHRL_ERE_ZOO); "
                                    "get the files with `python -m torchrl_ere.victims.download --dest <dir>`")
        relpath = zoo_agent(game, agent, parsed.version).relpath
        if not (path / relpath).is_file():
            raise FileNotFoundError(f"zoo directory {str(path)!r} has no {relpath} (empty or incomplete zoo folder); "
                                    "get the files with `python -m torchrl_ere.victims.download --dest <dir>`")
    elif parsed.kind == "checkpoint" and not Path(spec).exists():
        raise FileNotFoundError(f"player spec {spec!r} is neither zoo:<version>, "
                                + ", ".join(k for k in PLAYER_KINDS if k != "zoo") + " nor an existing checkpoint")


# Player kinds, filled by @register_player where each kind is defined.
PLAYER_KINDS: dict[str, Callable[..., TensorDictModuleBase]] = {}


def register_player(name: str):
    def deco(fn):
        PLAYER_KINDS[name] = fn
        return fn
    return deco


@register_player("zero")
def _zero(info: GameInfo, agent: int, **_) -> TensorDictModuleBase:
    return ZeroPlayer(info.action_dims[agent])


@register_player("random")
def _random(info: GameInfo, agent: int, *, seed: int | None = None, **_) -> TensorDictModuleBase:
    return RandomPlayer(info.action_low[agent], info.action_high[agent], seed=seed)


@register_player("zoo")
def _zoo(info: GameInfo, agent: int, *, version: int, deterministic: bool = True,
         zoo_dir: str | os.PathLike | None = None, seed: int | None = None, **_) -> TensorDictModuleBase:
    entry = zoo_agent(info.name, agent, version)
    arch = Architecture(entry.kind, info.obs_dims[agent], info.action_dims[agent])
    path = Path(zoo_dir) if zoo_dir is not None else default_zoo_dir()
    flat = load_zoo_params(path / entry.relpath, entry.sha256)
    if flat.size != arch.n_params:
        raise ValueError(
            f"{entry.relpath} holds {flat.size} floats, but {info.name} agent{agent} (obs {arch.obs_dim}, "
            f"action {arch.action_dim}) needs {arch.n_params} for the zoo {arch.kind.upper()}: the game's "
            "observation/action dims do not match the zoo agent's"
        )
    policy = build_zoo_policy(flat, arch, deterministic=deterministic, seed=seed)
    return policy.requires_grad_(False).eval()


def _checkpoint(path: str, info: GameInfo, agent: int, deterministic: bool, seed: int | None) -> TensorDictModuleBase:
    policy = load_adversary_policy(path, deterministic=deterministic, seed=seed)
    config = getattr(policy, "policy_config", None) or {}
    for key, want in (("game", info.name), ("agent", agent), ("obs_dim", info.obs_dims[agent]),
                      ("action_dim", info.action_dims[agent])):
        if key in config and config[key] != want:
            raise ValueError(f"checkpoint {path} was trained with {key}={config[key]!r}, cannot play "
                             f"{info.name} agent{agent} ({key}={want!r})")
    return policy


def make_player(spec: str, game: str | Any, agent: int, *, deterministic: bool = True,
                zoo_dir: str | os.PathLike | None = None, masked: bool = False,
                seed: int | None = None, mask_relxy: str = "recompute") -> TensorDictModuleBase:
    """Build a player following the victim protocol.

    Args:
        spec: ``"zoo:<version>"``, ``"zero"``, ``"random"`` or the path of a trained adversary checkpoint.
        game: a name in ``torchrl_ere.games.GAMES`` (or a game instance); used only for dims and layout.
        agent: 0 or 1, the side it plays (agent0 or agent1 of the game, as gym_compete numbers them).
        deterministic: zoo agents act with their mean action (True) or sample.
        zoo_dir: the zoo directory; default ``TORCHRL_ERE_ZOO``.
        masked: blind it to the opponent's position (Gleave et al.'s masked victim).
        mask_relxy: ``"recompute"`` (Gleave's code) or ``"frozen"``: how a masked victim sees the
            relative xy of Sumo (:mod:`torchrl_ere.victims.masking`).
        seed: seeds the player's private sampling stream (random, stochastic zoo).

    Examples:
        >>> from tensordict import TensorDict
        >>> player = make_player("random", "SumoAnts", 1, seed=0)
        >>> td = player(TensorDict(observation=torch.zeros(137), is_init=torch.tensor([True])))
        >>> td["action"].shape
        torch.Size([8])
    """
    if agent not in (0, 1):
        raise ValueError(f"agent must be 0 or 1, got {agent!r}")
    if mask_relxy not in RELXY_MODES:
        raise ValueError(f"mask_relxy must be one of {', '.join(RELXY_MODES)}, got {mask_relxy!r}")
    info = game_info(game)
    parsed = parse_player_spec(spec)
    if parsed.kind == "checkpoint":
        if not Path(spec).exists():
            raise ValueError(
                f"unknown player spec {spec!r}: expected one of "
                + ", ".join(f"zoo:{v}" for v in zoo_versions(info.name, agent))
                + ", " + ", ".join(k for k in PLAYER_KINDS if k != "zoo") + ", or the path of an existing checkpoint"
            )
        player = _checkpoint(spec, info, agent, deterministic, seed)
    else:
        player = PLAYER_KINDS[parsed.kind](info, agent, version=parsed.version, deterministic=deterministic,
                                           zoo_dir=zoo_dir, seed=seed)
    if masked:
        relxy = relxy_indices(info.layouts[agent]) if mask_relxy == "recompute" else None
        player = MaskedVictim(player, mask_indices(info.layouts[agent]), relxy=relxy)
    return player
