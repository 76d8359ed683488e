"""Players the games embed: zoo agents, lifeless and random baselines, trained adversaries.

:func:`make_player` turns a spec into a module following the victim protocol
(``td = player(td)`` reads ``"observation"``/``"is_init"``, writes ``"action"``) for a game named in
the registry (:mod:`torchrl_ere.games.registry`, which owns its sizes and layouts). The spec grammar
is :func:`parse_player_spec`'s; the configs parse a spec once, where they read it, and hand the
:class:`PlayerSpec` on:

* ``zoo:<version>``: a published zoo agent (``zoo:1``, ``zoo:2``, ...; which exist depends on the
  game and side);
* ``zero`` / ``random``: the lifeless and the uniformly random player;
* anything else: the path of a trained adversary checkpoint (or its run directory).
"""

from __future__ import annotations

import os
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch
from tensordict import TensorDictBase
from tensordict.nn import TensorDictModuleBase

from torchrl_ere.games.registry import action_bounds, action_dim, obs_dim, observation_layout
from torchrl_ere.victims.adversary import load_adversary_policy
from torchrl_ere.victims.batching import RNG_KEY, counter_uniform
from torchrl_ere.victims.masking import RELXY_MODES, MaskedVictim, mask_indices, relxy_indices
from torchrl_ere.victims.policies import build_zoo_policy
from torchrl_ere.victims.zoo import default_zoo_dir, load_zoo_params, zoo_agent, zoo_versions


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
        self.register_buffer("low", torch.tensor(np.asarray(low), dtype=torch.float32))
        self.register_buffer("high", torch.tensor(np.asarray(high), dtype=torch.float32))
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
class PlayerSpec:
    """A parsed player spec (:func:`parse_player_spec`): ``kind`` is a key of :data:`PLAYER_KINDS` or
    ``"checkpoint"``; ``str(spec)`` is the spec it was parsed from (a zoo version in canonical form)."""

    kind: str
    version: int | None = None
    path: str | None = None

    def __str__(self) -> str:
        return {"zoo": f"zoo:{self.version}", "checkpoint": self.path}.get(self.kind, self.kind)

    @property
    def label(self) -> str:
        """Its name in run names: ``zoo:1`` -> ``zoo1``, a checkpoint -> the file's stem."""
        if self.kind == "checkpoint":
            return os.path.splitext(os.path.basename(self.path))[0]
        return str(self).replace(":", "")


def parse_player_spec(spec: str | PlayerSpec) -> PlayerSpec:
    """Parse a player spec (grammar in the module docstring); raises ``ValueError`` on a bad one. A
    :class:`PlayerSpec` is returned as it is: parse a spec where it is read, pass the value on.

    Examples:
        >>> parse_player_spec("zoo:2")
        PlayerSpec(kind='zoo', version=2, path=None)
        >>> parse_player_spec("zoo:v1")
        Traceback (most recent call last):
        ...
        ValueError: bad zoo player spec 'zoo:v1': expected zoo:<version> with a version >= 1, e.g. zoo:1
    """
    if isinstance(spec, PlayerSpec):
        return spec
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


def check_player(spec: str | PlayerSpec, game: str, agent: int, *, zoo_dir: str | os.PathLike | None = None) -> None:
    """Everything a player spec needs exists, without loading it: the zoo version for this game and
    side and the zoo directory, or the checkpoint file. Raises ``ValueError`` / ``FileNotFoundError``."""
    obs_dim(game, agent)  # an unknown game or side: the registry's error
    spec = parse_player_spec(spec)
    if spec.kind == "zoo":
        versions = zoo_versions(game, agent)
        if spec.version not in versions:
            raise ValueError(f"there is no zoo agent {spec} for {game} agent{agent}; versions: "
                             + ", ".join(f"zoo:{v}" for v in versions))
        path = Path(zoo_dir) if zoo_dir else default_zoo_dir()
        if not path.is_dir():
            raise FileNotFoundError(f"zoo directory {str(path)!r} does not exist (victim.zoo_dir / TORCHRL_ERE_ZOO); "
                                    "get the files with `python -m torchrl_ere.download_zoo --dest <dir>`")
        relpath = zoo_agent(game, agent, spec.version).relpath
        if not (path / relpath).is_file():
            raise FileNotFoundError(f"zoo directory {str(path)!r} has no {relpath} (empty or incomplete zoo folder); "
                                    "get the files with `python -m torchrl_ere.download_zoo --dest <dir>`")
    elif spec.kind == "checkpoint" and not Path(spec.path).exists():
        raise FileNotFoundError(f"player spec {spec.path!r} is neither zoo:<version>, "
                                + ", ".join(k for k in PLAYER_KINDS if k != "zoo") + " nor an existing checkpoint")


# Player kinds, filled by @register_player where each kind is defined.
PLAYER_KINDS: dict[str, Callable[..., TensorDictModuleBase]] = {}


def register_player(name: str):
    def deco(fn):
        PLAYER_KINDS[name] = fn
        return fn
    return deco


@register_player("zero")
def _zero(game: str, agent: int, **_) -> TensorDictModuleBase:
    return ZeroPlayer(action_dim(game, agent))


@register_player("random")
def _random(game: str, agent: int, *, seed: int | None = None, **_) -> TensorDictModuleBase:
    return RandomPlayer(*action_bounds(game, agent), seed=seed)


@register_player("zoo")
def _zoo(game: str, agent: int, *, version: int, deterministic: bool = True,
         zoo_dir: str | os.PathLike | None = None, seed: int | None = None, **_) -> TensorDictModuleBase:
    entry = zoo_agent(game, agent, version)
    arch = entry.architecture
    path = Path(zoo_dir) if zoo_dir is not None else default_zoo_dir()
    flat = load_zoo_params(path / entry.relpath, entry.sha256)
    if flat.size != arch.n_params:
        raise ValueError(
            f"{entry.relpath} holds {flat.size} floats, but {game} agent{agent} (obs {arch.obs_dim}, "
            f"action {arch.action_dim}) needs {arch.n_params} for the zoo {arch.kind.upper()}: the game's "
            "observation/action dims do not match the zoo agent's"
        )
    policy = build_zoo_policy(flat, arch, deterministic=deterministic, seed=seed)
    return policy.requires_grad_(False).eval()


def _checkpoint(path: str, game: str, agent: int, deterministic: bool, seed: int | None) -> TensorDictModuleBase:
    policy = load_adversary_policy(path, deterministic=deterministic, seed=seed)
    config = getattr(policy, "policy_config", None) or {}
    for key, want in (("game", game), ("agent", agent), ("obs_dim", obs_dim(game, agent)),
                      ("action_dim", action_dim(game, agent))):
        if key in config and config[key] != want:
            raise ValueError(f"checkpoint {path} was trained with {key}={config[key]!r}, cannot play "
                             f"{game} agent{agent} ({key}={want!r})")
    return policy


def make_player(spec: str | PlayerSpec, game: str, agent: int, *, deterministic: bool = True,
                zoo_dir: str | os.PathLike | None = None, masked: bool = False,
                seed: int | None = None, mask_relxy: str = "recompute") -> TensorDictModuleBase:
    """Build a player following the victim protocol.

    Args:
        spec: ``"zoo:<version>"``, ``"zero"``, ``"random"`` or the path of a trained adversary checkpoint,
            or that spec parsed (:class:`PlayerSpec`).
        game: a name in :data:`torchrl_ere.games.GAME_NAMES`; its sizes and layout come from the registry.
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
    obs_dim(game, agent)  # an unknown game or side fails here, before anything is loaded
    if mask_relxy not in RELXY_MODES:
        raise ValueError(f"mask_relxy must be one of {', '.join(RELXY_MODES)}, got {mask_relxy!r}")
    spec = parse_player_spec(spec)
    if spec.kind == "checkpoint":
        if not Path(spec.path).exists():
            raise ValueError(
                f"unknown player spec {spec.path!r}: expected one of "
                + ", ".join(f"zoo:{v}" for v in zoo_versions(game, agent))
                + ", " + ", ".join(k for k in PLAYER_KINDS if k != "zoo") + ", or the path of an existing checkpoint"
            )
        player = _checkpoint(spec.path, game, agent, deterministic, seed)
    else:
        player = PLAYER_KINDS[spec.kind](game, agent, version=spec.version, deterministic=deterministic,
                                         zoo_dir=zoo_dir, seed=seed)
    if masked:
        layout = observation_layout(game, agent)
        relxy = relxy_indices(layout) if mask_relxy == "recompute" else None
        player = MaskedVictim(player, mask_indices(layout), relxy=relxy)
    return player
