"""Policy objectives (the Hydra group ``objective``): what the policy-optimisation step minimises.

The reward engineering (``revision``) and the objective are separate components: any revision
composes with any objective (``revision=ere objective=guo``). Each objective's config builds an
:class:`Objective`, all the loop needs of it:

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

import math
from dataclasses import dataclass, field
from typing import Any, Callable, List, Sequence

import torch
from tensordict import TensorDictBase
from torch import nn
from torchrl.objectives import ClipPPOLoss, LossModule
from torchrl.objectives.value import GAE

OBJECTIVES = ("ppo", "guo", "wu")
LR_SCHEDULES = ("constant", "linear")


def _finite(value: float, key: str, *, low: float | None = None, strict: bool = False) -> None:
    ok = isinstance(value, (int, float)) and math.isfinite(value)
    if ok and low is not None:
        ok = value > low if strict else value >= low
    if not ok:
        bound = "" if low is None else f" {'>' if strict else '>='} {low:g}"
        raise ValueError(f"objective.{key} must be a finite number{bound}, got {value!r}")


def _sizes(value: Sequence[int], key: str) -> None:
    if len(value) < 1 or any(int(h) != h or h < 1 for h in value):
        raise ValueError(f"objective.{key} must be a non-empty list of positive sizes, got {list(value)}")


@dataclass
class GuoConfig:
    """Guo et al. 2021: the policy's advantage is ``norm(A_adv) - victim_coeff * norm(A_victim)``."""

    victim_coeff: float = 1.0
    """Weight of the victim's advantage (the paper subtracts it with weight 1)."""

    def __post_init__(self):
        _finite(self.victim_coeff, "guo.victim_coeff", low=0.0)


@dataclass
class WuConfig:
    """Wu et al. 2021: ``loss = PPO + coeff * [mean(|surrogate(f(o, mu)) - a_victim'| * w) - ratio * mean(|f(o, mu) - o_victim'|)]``."""

    coeff: float = -0.06
    """c of the extra term (the paper's final value; -0.2 in an earlier version). Negative: maximise the deviation."""
    ratio: float = 1.0
    """Weight of the observation-prediction part of the term (the paper's final value; 0 earlier)."""
    surrogate_hidden: List[int] = field(default_factory=lambda: [64, 64])
    """Hidden sizes of the surrogate victim policy (a ReLU MLP, as in the original code)."""
    model_hidden: List[int] = field(default_factory=lambda: [64, 64])
    """Hidden sizes of f(o_adv, a_adv) -> the victim's next (normalised) observation (a tanh MLP)."""
    surrogate_lr: float = 1e-3
    """Adam learning rate of the surrogate (the original pre-trains it with Adam at 1e-3)."""
    model_lr: float = 3e-4
    """Adam learning rate of f (the original trains it with the policy's rate)."""
    model_margin: float = 1.0
    """f's loss is mean(max(|f - o_victim'| - margin, 0)^2), the original's dead-zone loss."""

    def __post_init__(self):
        _finite(self.coeff, "wu.coeff")
        _finite(self.ratio, "wu.ratio", low=0.0)
        _finite(self.model_margin, "wu.model_margin", low=0.0)
        for key in ("surrogate_lr", "model_lr"):
            _finite(getattr(self, key), f"wu.{key}", low=0.0, strict=True)
        _sizes(self.surrogate_hidden, "wu.surrogate_hidden")
        _sizes(self.model_hidden, "wu.model_hidden")


class Objective:
    """What the loop needs of an objective, built by :meth:`ObjectiveConfig.make`.

    Args:
        loss: a ``LossModule`` whose ``"loss_*"`` terms the loop sums and trains with its optimiser.
        advantage: run once per batch, in place and without gradients, on the revised, scaled batch
            (``GAE``; Guo: both critics' GAE).
        extra: networks and statistics beyond the actor and the critic (checkpointed).
        fit: run after ``advantage`` on each batch: fits models with their own optimiser (its
            ``optimizer`` attribute, checkpointed) and returns metrics (Wu's surrogate and f).
    """

    def __init__(self, loss: LossModule, advantage: Callable[[TensorDictBase], Any], *,
                 extra: dict[str, nn.Module] | None = None, fit: Callable[[TensorDictBase], dict] | None = None):
        self.loss, self.advantage, self.fit = loss, advantage, fit
        self.extra = nn.ModuleDict(extra or {})

    def prepare(self, data: TensorDictBase) -> dict[str, float]:
        """The per-batch step before the PPO epochs; returns its metrics."""
        with torch.no_grad():
            self.advantage(data)
        return self.fit(data) if self.fit is not None else {}

    def parameters(self) -> list[nn.Parameter]:
        """The parameters the loop's optimiser trains: the loss's, less those ``fit`` trains."""
        groups = self.fit.optimizer.param_groups if self.fit is not None else []
        fitted = {id(param) for group in groups for param in group["params"]}
        return [param for param in self.loss.parameters() if id(param) not in fitted]

    def state_dict(self) -> dict[str, Any] | None:
        """The state beyond actor, critic and the loop's optimiser (None for ``ppo``)."""
        if not len(self.extra):
            return None
        return {"modules": self.extra.state_dict(),
                "fit_optimizer": None if self.fit is None else self.fit.optimizer.state_dict()}

    def load_state_dict(self, state: dict[str, Any] | None) -> None:
        if (state is None) != (not len(self.extra)):
            raise ValueError(f"objective state mismatch: the checkpoint has {'none' if state is None else 'some'}, "
                             f"this objective needs {sorted(self.extra) or 'none'}")
        if state is None:
            return
        self.extra.load_state_dict(state["modules"])
        if self.fit is not None:
            self.fit.optimizer.load_state_dict(state["fit_optimizer"])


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
            from torchrl_ere.training.guo import make_guo

            return make_guo(self, loss, gae, ppo, obs_key=obs_key, obs_dim=obs_dim)
        from torchrl_ere.training.wu import make_wu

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
