"""Config dataclass of the game and the adversary's view of it (the Hydra group ``env``).

Examples:
    >>> EnvConfig(name="KickAndDefend").sides()
    (1, 0)
    >>> EnvConfig(name="KickAndDefend", autocontact=True)
    Traceback (most recent call last):
    ...
    ValueError: env: KickAndDefend takes no option(s) ['autocontact']; its options: ['physics', 'seed'] (autocontact is an option of SumoAnts, SumoHumans only)
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Optional

from torchrl_ere.games.registry import PhysicsBackend, check_game_options, default_adversary, physics_backend
from torchrl_ere.games.rewards import REWARD_MODES


@dataclass
class EnvConfig:
    """The game and the adversary's view of it (``AdversaryEnv`` keyword arguments)."""

    name: str = "SumoAnts"
    """SumoAnts, SumoHumans, YouShallNotPassHumans or KickAndDefend."""
    adversary_agent: Optional[int] = None
    """Agent index the adversary plays; None = the game's default side (the papers' attacker)."""
    reward: str = "sparse"
    """sparse (0.01 x reward_remaining, the papers'), dense, or anneal (dense -> sparse)."""
    anneal_frames: int = 0
    """Frames of the linear dense-to-sparse anneal (reward=anneal only)."""
    autocontact: bool = False
    """Sumo only: count a win even if the agents never touched (Gleave et al.)."""
    physics: str = "mujoco"
    """The physics backend's name: mujoco (C MuJoCo on CPU threads, the reference) or mjx (MuJoCo MJX on
    JAX's default device, Newton solver, float32; needs ``pip install "torchrl_ere[mjx]"``)."""

    def __post_init__(self):
        def check(ok: bool, message: str) -> None:
            if not ok:
                raise ValueError(f"env: {message}")

        try:
            physics_backend(self.physics)
            check_game_options(self.name, self.options)
        except (ValueError, ImportError) as err:
            raise ValueError(f"env: {err}") from None
        check(self.adversary_agent in (None, 0, 1), f"adversary_agent must be null, 0 or 1, got {self.adversary_agent}")
        check(self.reward in REWARD_MODES, f"unknown reward {self.reward!r}; valid: {', '.join(REWARD_MODES)}")
        check(self.anneal_frames >= 0, f"anneal_frames must be >= 0, got {self.anneal_frames}")
        check(self.reward != "anneal" or self.anneal_frames > 0, "reward=anneal needs anneal_frames > 0")

    @property
    def physics_backend(self) -> PhysicsBackend:
        """The backend ``physics`` names (checked in ``__post_init__``)."""
        return PhysicsBackend(self.physics)

    @property
    def options(self) -> dict:
        """The game's construction options: its physics backend, and ``autocontact`` where set."""
        return {"physics": self.physics_backend, **({"autocontact": True} if self.autocontact else {})}

    def sides(self) -> tuple[int, int]:
        """``(adversary agent, victim agent)``."""
        adversary = default_adversary(self.name) if self.adversary_agent is None else self.adversary_agent
        return adversary, 1 - adversary
