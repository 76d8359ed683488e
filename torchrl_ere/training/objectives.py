"""Policy objectives (the Hydra group ``objective``): what the policy-optimisation step minimises.

The reward engineering (``revision``) and the objective are separate components: any revision
composes with any objective. ``ppo`` is Gleave et al.'s clipped surrogate on the adversary's own
advantages (TorchRL's ``ClipPPOLoss`` with PPO2-style value clipping, and ``GAE``).

Examples:
    >>> ObjectiveConfig().name, ObjectiveConfig().clip_epsilon
    ('ppo', 0.2)
    >>> ObjectiveConfig(name="a2c")
    Traceback (most recent call last):
    ...
    ValueError: objective.name: unknown objective 'a2c'; valid: ppo
"""

from __future__ import annotations

from dataclasses import dataclass

from torchrl.objectives import ClipPPOLoss
from torchrl.objectives.value import GAE

OBJECTIVES = ("ppo",)


@dataclass
class ObjectiveConfig:
    """The policy loss (``ClipPPOLoss`` keyword arguments for ``ppo``)."""

    name: str = "ppo"
    """ppo (the clipped surrogate on the adversary's advantages)."""
    clip_epsilon: float = 0.2
    clip_value: bool = True
    """Clip the value update like the PPO2 baseline (same range as the policy clip)."""
    entropy_coeff: float = 0.0
    critic_coeff: float = 0.5
    """Applied to stable-baselines' 0.5 * MSE value loss."""
    normalize_advantage: bool = True
    """Standardise advantages per minibatch."""

    def __post_init__(self):
        if self.name not in OBJECTIVES:
            raise ValueError(f"objective.name: unknown objective {self.name!r}; valid: {', '.join(OBJECTIVES)}")
        if not self.clip_epsilon > 0:
            raise ValueError(f"objective.clip_epsilon must be > 0, got {self.clip_epsilon}")
        for key in ("entropy_coeff", "critic_coeff"):
            if getattr(self, key) < 0:
                raise ValueError(f"objective.{key} must be >= 0, got {getattr(self, key)}")

    def make(self, actor, critic, *, gamma: float, gae_lambda: float) -> tuple[ClipPPOLoss, GAE]:
        """The loss module and the advantage estimator on ``critic``."""
        loss = ClipPPOLoss(
            actor, critic, clip_epsilon=self.clip_epsilon, entropy_bonus=True, entropy_coeff=self.entropy_coeff,
            # stable-baselines' value loss is 0.5 * MSE; torchrl's "l2" is the plain MSE.
            critic_coeff=0.5 * self.critic_coeff, loss_critic_type="l2", normalize_advantage=self.normalize_advantage,
            clip_value=self.clip_value)
        gae = GAE(gamma=gamma, lmbda=gae_lambda, value_network=critic, average_gae=False)
        return loss, gae
