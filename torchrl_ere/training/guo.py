"""Guo et al. 2021 (ICML), "Adversarial policy learning in two-player competitive games".

The adversary maximises its own advantage minus the victim's: a second critic learns the victim's
(scaled) reward from the adversary's own observation, each critic has its own GAE and value loss,
and the policy's clipped surrogate runs on ``norm(A_adv) - victim_coeff * norm(A_victim)``, each
advantage standardised over the minibatch as the original code does (population std + 1e-8).

Keys: the victim's reward ``("next", "victim", "reward")`` comes from
``AdversaryEnv(expose_victim=True)``; :class:`GuoAdvantage` scales it with its own
:class:`~torchrl_ere.training.normalization.ReturnNormalizer` and writes ``("victim", "state_value")``,
``("victim", "advantage")`` and ``("victim", "value_target")``; :class:`AdvantageDifference` writes
``("guo", "advantage")``, the advantage ``ClipPPOLoss`` reads (it then does not standardise again).
Both critics are trained by the loop's one optimiser, their gradients clipped together.

Examples:
    >>> import torch
    >>> from tensordict import TensorDict
    >>> td = TensorDict({"advantage": torch.tensor([[1.0], [3.0]]),
    ...                  ("victim", "advantage"): torch.tensor([[2.0], [0.0]])}, batch_size=[2])
    >>> AdvantageDifference()(td)["guo", "advantage"].flatten().tolist()  # [-1, 1] - [1, -1]
    [-2.0, 2.0]
"""

from __future__ import annotations

from dataclasses import dataclass

import torch
from tensordict import TensorDictBase
from tensordict.nn import TensorDictModuleBase
from tensordict.utils import NestedKey
from torch import nn
from torchrl.modules import ValueOperator
from torchrl.objectives import ClipPPOLoss, LossModule
from torchrl.objectives.value import GAE

from torchrl_ere.training.networks import ValueNet
from torchrl_ere.training.normalization import ReturnNormalizer
from torchrl_ere.training.objective_base import Objective, check_finite

VICTIM = "victim"


@dataclass
class GuoConfig:
    """Guo et al. 2021: the policy's advantage is ``norm(A_adv) - victim_coeff * norm(A_victim)``."""

    victim_coeff: float = 1.0
    """Weight of the victim's advantage (the paper subtracts it with weight 1)."""

    def __post_init__(self):
        check_finite(self.victim_coeff, "guo.victim_coeff", low=0.0)


def standardize(x: torch.Tensor, eps: float = 1e-8) -> torch.Tensor:
    """``(x - mean) / (std + eps)`` over all entries (population std, as stable-baselines' PPO2)."""
    return (x - x.mean()) / (x.std(unbiased=False) + eps)


class AdvantageDifference(TensorDictModuleBase):
    """``out_key = norm(A_adv) - victim_coeff * norm(A_victim)`` on the minibatch it is given.

    ``normalize=False`` takes the plain difference (``objective.normalize_advantage=false``).
    """

    def __init__(self, victim_coeff: float = 1.0, *, normalize: bool = True, advantage_key: NestedKey = "advantage",
                 victim_advantage_key: NestedKey = (VICTIM, "advantage"), out_key: NestedKey = ("guo", "advantage")):
        super().__init__()
        self.victim_coeff, self.normalize = float(victim_coeff), bool(normalize)
        self.in_keys, self.out_keys = [advantage_key, victim_advantage_key], [out_key]

    def forward(self, td: TensorDictBase) -> TensorDictBase:
        adv, victim = (td.get(key) for key in self.in_keys)
        if self.normalize:
            adv, victim = standardize(adv), standardize(victim)
        td.set(self.out_keys[0], adv - self.victim_coeff * victim)
        return td


class GuoAdvantage(nn.Module):
    """Per batch: scale the victim's reward (its own running return std), then both critics' GAE."""

    def __init__(self, gae: GAE, victim_gae: GAE, victim_reward_norm: ReturnNormalizer | None):
        super().__init__()
        self.gae, self.victim_gae, self.victim_reward_norm = gae, victim_gae, victim_reward_norm

    def forward(self, data: TensorDictBase) -> TensorDictBase:
        if self.victim_reward_norm is not None:
            key = ("next", VICTIM, "reward")
            data.set(key, self.victim_reward_norm(data.get(key), data.get(("next", "done"))))
        self.gae(data)
        return self.victim_gae(data)


class GuoLoss(LossModule):
    """``ClipPPOLoss`` on the combined advantage, plus the victim critic's value loss ``loss_victim_critic``.

    The victim critic's loss is the adversary critic's: ``critic_coeff * 0.5 * mean(max((V - R)^2,
    (V_old + clip(V - V_old, +-clip_value) - R)^2))`` (the clipped term only when ``clip_value``).
    """

    def __init__(self, ppo: ClipPPOLoss, victim_critic: ValueOperator, combine: AdvantageDifference, *,
                 critic_coeff: float, clip_value: float | None):
        super().__init__()
        self.ppo, self.victim_critic, self.combine = ppo, victim_critic, combine
        self.critic_coeff, self.clip_value = float(critic_coeff), clip_value
        self.ppo.set_keys(advantage=combine.out_keys[0])

    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        tensordict = self.combine(tensordict.clone(False))
        out = self.ppo(tensordict)
        out.set("loss_victim_critic", self.victim_value_loss(tensordict))
        return out

    def victim_value_loss(self, tensordict: TensorDictBase) -> torch.Tensor:
        target = tensordict.get((VICTIM, "value_target"))
        old = tensordict.get((VICTIM, "state_value"))
        value = self.victim_critic(tensordict.select(*self.victim_critic.in_keys)).get((VICTIM, "state_value"))
        loss = (value - target).pow(2)
        if self.clip_value:
            clipped = old + (value - old).clamp(-self.clip_value, self.clip_value)
            loss = torch.maximum(loss, (clipped - target).pow(2))
        return self.critic_coeff * 0.5 * loss.mean()


def make_victim_critic(obs_dim: int, hidden, *, obs_key: NestedKey = "observation_norm") -> ValueOperator:
    """The victim's critic: a tanh MLP like the adversary's, on the adversary's own observation."""
    return ValueOperator(ValueNet(obs_dim, hidden), in_keys=[obs_key], out_keys=[(VICTIM, "state_value")])


def victim_gae(victim_critic: ValueOperator, *, gamma: float, gae_lambda: float) -> GAE:
    """GAE of the victim's reward, written under ``("victim", ...)``."""
    gae = GAE(gamma=gamma, lmbda=gae_lambda, value_network=victim_critic, average_gae=False, vectorized=True)
    gae.set_keys(reward=(VICTIM, "reward"), value=(VICTIM, "state_value"), advantage=(VICTIM, "advantage"),
                 value_target=(VICTIM, "value_target"))
    return gae


def make_guo(cfg, loss: ClipPPOLoss, gae: GAE, ppo, *, obs_key: NestedKey, obs_dim: int):
    """Guo's :class:`~torchrl_ere.training.objective_base.Objective` around the adversary's ``loss`` and ``gae``."""
    device = next(loss.parameters()).device
    critic = make_victim_critic(obs_dim, ppo.hidden, obs_key=obs_key).to(device)
    reward_norm = ReturnNormalizer(ppo.gamma, clip=ppo.clip_reward) if ppo.norm_reward else None
    clip_value = cfg.clip_epsilon if cfg.clip_value else None
    guo_loss = GuoLoss(loss, critic, AdvantageDifference(cfg.guo.victim_coeff, normalize=cfg.normalize_advantage),
                       critic_coeff=cfg.critic_coeff, clip_value=clip_value)
    advantage = GuoAdvantage(gae, victim_gae(critic, gamma=ppo.gamma, gae_lambda=ppo.gae_lambda), reward_norm)
    extra = {"victim_critic": critic, **({"victim_reward_norm": reward_norm} if reward_norm is not None else {})}
    return Objective(guo_loss, advantage, extra=extra)
