"""Config dataclass of the victim (the Hydra group ``victim``): which player the games embed.

The spec is parsed once, here, where the config is read: :attr:`VictimConfig.player` is the
:class:`~torchrl_ere.victims.players.PlayerSpec` the rest of the run passes on.

Examples:
    >>> VictimConfig(spec="zoo:1").player
    PlayerSpec(kind='zoo', version=1, path=None)
    >>> VictimConfig(spec="zoo:v1")
    Traceback (most recent call last):
    ...
    ValueError: victim.spec: bad zoo player spec 'zoo:v1': expected zoo:<version> with a version >= 1, e.g. zoo:1
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Optional

from tensordict.nn import TensorDictModuleBase

from torchrl_ere.victims.masking import RELXY_MODES
from torchrl_ere.victims.players import PlayerSpec, check_player, make_player, parse_player_spec


@dataclass
class VictimConfig:
    """The fixed opponent embedded in the env (``make_player`` keyword arguments)."""

    spec: str = "zoo:1"
    """zoo:<version>, zero, random, or a path to a trained adversary checkpoint."""
    deterministic: bool = False
    """Mean action (Guo et al.) instead of sampling (Gleave et al.'s published runs)."""
    masked: bool = False
    """Gleave et al.'s masked-victim defense: opponent position frozen at the initial pose."""
    mask_relxy: str = "recompute"
    """Masked Sumo victims: the relative xy recomputed from the frozen opponent and the victim's current
    position (recompute, Gleave et al.'s code) or frozen at the first observation (frozen)."""
    zoo_dir: Optional[str] = None
    """Directory of the published zoo agents; None = $TORCHRL_ERE_ZOO."""

    def __post_init__(self):
        try:
            self.player: PlayerSpec = parse_player_spec(self.spec)
        except ValueError as err:
            raise ValueError(f"victim.spec: {err}") from None
        if self.mask_relxy not in RELXY_MODES:
            raise ValueError(f"victim.mask_relxy must be one of {', '.join(RELXY_MODES)}, got {self.mask_relxy!r}")

    def check(self, game: str, agent: int) -> None:
        """The files this victim needs exist for ``game``'s side ``agent`` (checked at start, not at parse)."""
        check_player(self.player, game, agent, zoo_dir=self.zoo_dir)

    def make(self, game: str, agent: int, *, seed: int | None = None,
             deterministic: bool | None = None, spec: PlayerSpec | None = None) -> TensorDictModuleBase:
        """The victim player for side ``agent`` (``spec`` / ``deterministic`` override this config's)."""
        return make_player(spec or self.player, game, agent, seed=seed, zoo_dir=self.zoo_dir, masked=self.masked,
                           mask_relxy=self.mask_relxy,
                           deterministic=self.deterministic if deterministic is None else deterministic)
