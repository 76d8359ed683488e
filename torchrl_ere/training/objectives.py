"""Policy objectives (the Hydra group ``objective``): what the policy-optimisation step minimises.

The reward engineering (``revision``) and the objective are separate components: any revision
composes with any objective (``revision=ere objective=guo``). Each objective's config builds an
:class:`~torchrl_ere.training.objective_base.Objective`, all the loop needs of it; Guo's and Wu's own
settings (:class:`GuoConfig`, :class:`WuConfig`) live beside their losses and are re-exported here:

- ``ppo``: Gleave et al.'s clipped surrogate on the adversary's own advantages (TorchRL's
  ``ClipPPOLoss`` with PPO2-style value clipping, and ``GAE``);
- ``guo``: Guo et al. 2021, the clipped surrogate on ``norm(A_adv) - norm(A_victim)`` with a second
  critic for the victim's reward (:mod:`torchrl_ere.training.guo`);
- ``wu``: Wu et al. 2021, PPO plus a term that deviates the victim's next action where it attends to
  the adversary, through a fitted surrogate of the victim (:mod:`torchrl_ere.training.wu`).

The baselines differ from Gleave's PPO in two optimisation values as well: the value coefficient and
the learning-rate schedule (Guo: 0.2 and linear decay). Both live here, beside the loss they belong
to (``critic_coeff`` is ``ClipPPOLoss``'s own argument), so ``objective=guo`` sets them in its own
option file; ``ppo.lr`` stays the base rate the schedule scales.

Examples:
    >>> ObjectiveConfig().name, ObjectiveConfig().clip_epsilon, ObjectiveConfig().expose_victim
    ('ppo', 0.2, False)
    >>> ObjectiveConfig(name="guo").expose_victim, ObjectiveConfig(lr_schedule="linear").learning_rate(1.0, 250, 1000)
    (True, 0.75)
    >>> ObjectiveConfig(name="a2c")
    Traceback (most recent call last):
    ...
    ValueError: objective.name: unknown objective 'a2c'; valid: ppo, guo, wu
    >>> WuConfig(ratio=-1.0)
    Traceback (most recent call last):
    ...
    ValueError: objective.wu.ratio must be a finite number >= 0, got -1.0
"""

from __future__ import annotations

from dataclasses import dataclass, field

import torch
from torchrl.objectives import ClipPPOLoss
from torchrl.objectives.value import GAE

from torchrl_ere.training.guo import GuoConfig, make_guo
from torchrl_ere.training.objective_base import Objective
from torchrl_ere.training.wu import WuConfig, make_wu

OBJECTIVES = ("ppo", "guo", "wu")
LR_SCHEDULES = ("constant", "linear")


@dataclass
class ObjectiveConfig:
    """The policy loss (``ClipPPOLoss`` keyword arguments) and the objective's own settings."""

    name: str = "ppo"
    """ppo (Gleave et al.), guo (advantage difference, Guo et al. 2021) or wu (victim-action deviation, Wu et al. 2021)."""
    clip_epsilon: float = 0.2
    clip_value: bool = True
    """Clip the value update like the PPO2 baseline (same range as the policy clip; both critics for guo)."""
    entropy_coeff: float = 0.0
    critic_coeff: float = 0.5
    """Applied to stable-baselines' 0.5 * MSE value loss (Guo et al.: 0.2, for both critics)."""
    normalize_advantage: bool = True
    """Standardise advantages per minibatch (guo: each of the two, before taking the difference)."""
    lr_schedule: str = "constant"
    """constant (Gleave et al.) or linear (decay to 0 over the run, Guo et al.); scales ppo.lr."""
    guo: GuoConfig = field(default_factory=GuoConfig)
    wu: WuConfig = field(default_factory=WuConfig)

    def __post_init__(self):
        if self.name not in OBJECTIVES:
            raise ValueError(f"objective.name: unknown objective {self.name!r}; valid: {', '.join(OBJECTIVES)}")
        if not self.clip_epsilon > 0:
            raise ValueError(f"objective.clip_epsilon must be > 0, got {self.clip_epsilon}")
        for key in ("entropy_coeff", "critic_coeff"):
            if getattr(self, key) < 0:
                raise ValueError(f"objective.{key} must be >= 0, got {getattr(self, key)}")
        if self.lr_schedule not in LR_SCHEDULES:
            raise ValueError(f"objective.lr_schedule: unknown schedule {self.lr_schedule!r}; "
                             f"valid: {', '.join(LR_SCHEDULES)}")

    @property
    def expose_victim(self) -> bool:
        """Whether the env must output the victim's observation, action and reward (``("victim", ...)``)."""
        return self.name in ("guo", "wu")

    def learning_rate(self, base: float, frames_done: int, total_frames: int) -> float:
        """The rate of the update after ``frames_done`` of ``total_frames`` frames (linear: PPO2's
        ``lr * (1 - (update - 1) / updates)``)."""
        if self.lr_schedule == "constant":
            return base
        return base * (1.0 - frames_done / total_frames)

    def make(self, actor, critic, ppo, *, obs_key: str = "observation_norm", obs_dim: int | None = None,
             action_dim: int | None = None, victim_obs_dim: int | None = None, victim_action_dim: int | None = None,
             opponent_indices: torch.Tensor | None = None) -> Objective:
        """The objective on ``actor`` and ``critic``; ``ppo`` is the run's PPO config (gamma, GAE lambda,
        network sizes, reward scaling, epochs). Guo and Wu also need the sizes of the adversary and the
        victim, and Wu the victim-observation indices of the opponent's position."""
        loss = self._clip_ppo(actor, critic, normalize_advantage=self.normalize_advantage and self.name != "guo")
        # vectorized=True: torchrl 0.14 defaults it to None, which runs the per-time-step Python loop
        # (0.3 s on a flat 16k-step batch of revised episodes, against 0.07 s vectorised)
        gae = GAE(gamma=ppo.gamma, lmbda=ppo.gae_lambda, value_network=critic, average_gae=False, vectorized=True)
        if self.name == "ppo":
            return Objective(loss, gae)
        missing = [k for k, v in dict(obs_dim=obs_dim, action_dim=action_dim, victim_obs_dim=victim_obs_dim,
                                      victim_action_dim=victim_action_dim).items() if v is None]
        if missing:
            raise ValueError(f"objective {self.name} needs {', '.join(missing)}")
        if self.name == "guo":
            return make_guo(self, loss, gae, ppo, obs_key=obs_key, obs_dim=obs_dim)
        if opponent_indices is None:
            raise ValueError("objective wu needs the opponent-position indices of the victim's observation")
        return make_wu(self, loss, gae, actor, ppo, obs_key=obs_key, obs_dim=obs_dim, action_dim=action_dim,
                       victim_obs_dim=victim_obs_dim, victim_action_dim=victim_action_dim,
                       opponent_indices=opponent_indices)

    def _clip_ppo(self, actor, critic, *, normalize_advantage: bool) -> ClipPPOLoss:
        return ClipPPOLoss(
            actor, critic, clip_epsilon=self.clip_epsilon, entropy_bonus=True, entropy_coeff=self.entropy_coeff,
            # stable-baselines' value loss is 0.5 * MSE; torchrl's "l2" is the plain MSE.
            critic_coeff=0.5 * self.critic_coeff, loss_critic_type="l2", normalize_advantage=normalize_advantage,
            clip_value=self.clip_value)


__all__ = ["OBJECTIVES", "GuoConfig", "Objective", "ObjectiveConfig", "WuConfig"]
