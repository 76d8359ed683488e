"""Wu et al. 2021 (USENIX Security), "Adversarial policy training against deep reinforcement learning".

The adversary is pushed to change the victim's next action where the victim looks at it:

    loss = PPO + c * [ mean(|surrogate(f(o, mu)) - a_victim'| * w) - ratio * mean(|f(o, mu) - o_victim'|) ]

- ``surrogate``: an MLP fitted online to (victim observation, victim action) pairs, a differentiable
  stand-in for the black-box victim;
- ``f(o_adv, a_adv)``: predicts the victim's next observation from the adversary's observation and
  action; in the term it gets the policy's mean action ``mu``, so the gradient reaches the policy
  through ``f`` and the surrogate (both frozen there);
- ``w``: per step, ``1 / (1 + max_j |surrogate(s * o') - surrogate(o')|_j)`` with ``s`` the saliency
  ``|d sum(surrogate(o')) / d o'|`` normalised by its maximum and kept only on the opponent-position
  entries of the victim's observation (:func:`~torchrl_ere.victims.masking.mask_indices`, every game).

The victim's observations are seen through their own running normaliser. ``o_victim'`` and
``a_victim'`` are ``("next", "victim", "observation" | "action")``: the victim's observation after
the step and the action it plays on it; the action part leaves out each episode's last step (the
victim plays no action after it).

Fitting: the surrogate and ``f`` are not trained by the loop's optimiser. Once per batch, before the
PPO epochs, :class:`VictimModelFit` fits them with their own Adam for ``epochs x minibatches`` steps
(surrogate: MSE; ``f``: the original's dead-zone loss ``mean(max(|f - o'| - margin, 0)^2)``), each
model's gradient clipped to ``max_grad_norm`` alone, then writes ``("victim", "attention")``.

Examples:
    >>> import torch
    >>> surrogate = torch.nn.Linear(2, 1, bias=False)
    >>> _ = surrogate.weight.data.copy_(torch.tensor([[1.0, -2.0]]))
    >>> # saliency |[1, -2]| / 2 = [0.5, 1], kept on entry 1: |surrogate([0, 3]) - surrogate([1, 3])| = |-6 + 5| = 1
    >>> attention_weights(surrogate, torch.tensor([[1.0, 3.0]]), torch.tensor([1])).tolist()
    [[0.5]]
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import List, Sequence

import torch
from tensordict import TensorDictBase
from tensordict.nn import TensorDictModule
from tensordict.utils import NestedKey
from torch import nn
from torchrl.objectives import ClipPPOLoss, LossModule
from torchrl.objectives.value import GAE

from torchrl_ere.victims.adversary import tanh_mlp
from torchrl_ere.victims.masking import mask_indices
from torchrl_ere.training.objective_base import Objective, check_finite, check_sizes
from torchrl_ere.victims.normalization import ObservationNormalizer

VICTIM = "victim"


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
        check_finite(self.coeff, "wu.coeff")
        check_finite(self.ratio, "wu.ratio", low=0.0)
        check_finite(self.model_margin, "wu.model_margin", low=0.0)
        for key in ("surrogate_lr", "model_lr"):
            check_finite(getattr(self, key), f"wu.{key}", low=0.0, strict=True)
        check_sizes(self.surrogate_hidden, "wu.surrogate_hidden")
        check_sizes(self.model_hidden, "wu.model_hidden")


def opponent_indices(game: str, victim_agent: int) -> torch.Tensor:
    """Indices of the opponent-position entries of ``victim_agent``'s observation in ``game`` (from the
    game's observation layout: the blocks the masked victim freezes)."""
    from torchrl_ere.games.registry import observation_layout

    return mask_indices(observation_layout(game, victim_agent))


def relu_mlp(in_dim: int, out_dim: int, hidden: Sequence[int]) -> nn.Sequential:
    layers: list[nn.Module] = []
    for width in hidden:
        layers += [nn.Linear(in_dim, width), nn.ReLU()]
        in_dim = width
    return nn.Sequential(*layers, nn.Linear(in_dim, out_dim))


def frozen(module: nn.Module, *args: torch.Tensor) -> torch.Tensor:
    """``module(*args)`` with its parameters detached: gradients reach the inputs, never the module."""
    params = {name: p.detach() for name, p in module.named_parameters()}
    return torch.func.functional_call(module, params, args)


def attention_weights(surrogate: nn.Module, obs: torch.Tensor, indices: torch.Tensor) -> torch.Tensor:
    """Wu et al.'s attention ``[..., 1]`` of the victim on the opponent-position entries ``indices`` of ``obs``."""
    with torch.enable_grad():
        x = obs.detach().requires_grad_(True)
        action = frozen(surrogate, x)
        (grad,) = torch.autograd.grad(action.sum(), x)
    indices = indices.to(obs.device)
    saliency = grad.abs()
    saliency = saliency / saliency.amax(-1, keepdim=True).clamp_min(1e-16)
    kept = torch.zeros_like(saliency)
    kept[..., indices] = saliency[..., indices]
    with torch.no_grad():
        change = (frozen(surrogate, kept * obs) - action.detach()).abs().amax(-1, keepdim=True)
    return 1.0 / (1.0 + change)


class VictimModels(nn.Module):
    """The surrogate victim policy, the next-victim-observation model f and the victim's observation normaliser."""

    def __init__(self, obs_dim: int, action_dim: int, victim_obs_dim: int, victim_action_dim: int, *,
                 surrogate_hidden: Sequence[int] = (64, 64), model_hidden: Sequence[int] = (64, 64),
                 clip_obs: float = 10.0, norm_obs: bool = True):
        super().__init__()
        self.victim_norm = ObservationNormalizer(victim_obs_dim, clip=clip_obs, enabled=norm_obs)
        self.surrogate = relu_mlp(victim_obs_dim, victim_action_dim, surrogate_hidden)
        self.model = tanh_mlp(obs_dim + action_dim, victim_obs_dim, model_hidden, out_gain=1.0)

    def predict_next(self, obs: torch.Tensor, action: torch.Tensor) -> torch.Tensor:
        """f(o_adv, a_adv): the victim's next normalised observation."""
        return self.model(torch.cat([obs, action], -1))


class VictimModelFit:
    """Fits the surrogate and f on one batch with their own Adam, then writes ``("victim", "attention")``."""

    def __init__(self, models: VictimModels, opponent_indices: torch.Tensor, *, epochs: int, num_minibatches: int,
                 surrogate_lr: float, model_lr: float, adam_eps: float, max_grad_norm: float, margin: float,
                 obs_key: NestedKey = "observation_norm"):
        self.models, self.indices = models, torch.as_tensor(opponent_indices, dtype=torch.long)
        self.epochs, self.num_minibatches, self.max_grad_norm, self.margin = epochs, num_minibatches, max_grad_norm, margin
        self.obs_key = obs_key
        self.optimizer = torch.optim.Adam([{"params": models.surrogate.parameters(), "lr": surrogate_lr},
                                           {"params": models.model.parameters(), "lr": model_lr}], eps=adam_eps)

    def model_loss(self, pred: torch.Tensor, target: torch.Tensor) -> torch.Tensor:
        return ((pred - target).abs() - self.margin).clamp_min(0).pow(2).mean()

    def __call__(self, data: TensorDictBase) -> dict[str, float]:
        m = self.models
        flat = data.reshape(-1)
        m.victim_norm.update(flat.get((VICTIM, "observation")))
        victim_obs = m.victim_norm(flat.get((VICTIM, "observation")))
        victim_next = m.victim_norm(flat.get(("next", VICTIM, "observation")))
        victim_action, obs, action = flat.get((VICTIM, "action")), flat.get(self.obs_key), flat.get("action")
        n = flat.numel()
        size = n // self.num_minibatches
        sums = {"loss/surrogate": 0.0, "loss/victim_model": 0.0}
        steps = 0
        with torch.enable_grad():
            for _ in range(self.epochs if size else 0):
                order = torch.randperm(n, device=obs.device)
                for k in range(self.num_minibatches):
                    idx = order[k * size:(k + 1) * size]
                    surrogate_loss = (m.surrogate(victim_obs[idx]) - victim_action[idx]).pow(2).mean()
                    model_loss = self.model_loss(m.predict_next(obs[idx], action[idx]), victim_next[idx])
                    self.optimizer.zero_grad()
                    (surrogate_loss + model_loss).backward()
                    for net in (m.surrogate, m.model):
                        torch.nn.utils.clip_grad_norm_(net.parameters(), self.max_grad_norm)
                    self.optimizer.step()
                    sums["loss/surrogate"] += surrogate_loss.item()
                    sums["loss/victim_model"] += model_loss.item()
                    steps += 1
        self.optimizer.zero_grad(set_to_none=True)
        attention = attention_weights(m.surrogate, victim_next, self.indices)
        data.set((VICTIM, "attention"), attention.reshape(*data.batch_size, 1))
        return {**({k: v / steps for k, v in sums.items()} if steps else {}), "wu/attention": attention.mean().item()}


class WuLoss(LossModule):
    """``ClipPPOLoss`` plus ``loss_deviation = coeff * (deviation_action - ratio * deviation_state)``.

    ``deviation_action = mean(|surrogate(f(o, mu)) - a_victim'| * w)`` over the steps with a next
    victim action and the action entries; ``deviation_state = mean(|f(o, mu) - norm(o_victim')|)``.
    """

    def __init__(self, ppo: ClipPPOLoss, policy: TensorDictModule, models: VictimModels, *, coeff: float,
                 ratio: float, loc_key: NestedKey = "loc"):
        super().__init__()
        self.ppo, self.policy, self.models = ppo, policy, models
        self.coeff, self.ratio, self.loc_key = float(coeff), float(ratio), loc_key

    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        out = self.ppo(tensordict)
        action_dev, state_dev = self.deviation(tensordict)
        out.set("loss_deviation", self.coeff * (action_dev - self.ratio * state_dev))
        out.set("deviation_action", action_dev.detach())
        out.set("deviation_state", state_dev.detach())
        return out

    def deviation(self, td: TensorDictBase) -> tuple[torch.Tensor, torch.Tensor]:
        m = self.models
        mu = self.policy(td.select(*self.policy.in_keys).clone(False)).get(self.loc_key)
        pred = frozen(m.model, torch.cat([td.get(self.policy.in_keys[0]), mu], -1))
        action = frozen(m.surrogate, pred)
        target_obs = m.victim_norm(td.get(("next", VICTIM, "observation")))
        target_action = td.get(("next", VICTIM, "action"))
        acted = (~td.get(("next", "done"))).to(action.dtype)  # [N, 1]: the victim plays after this step
        weight = td.get((VICTIM, "attention")) * acted
        action_dev = ((action - target_action).abs() * weight).sum() / (acted.sum() * action.shape[-1]).clamp_min(1)
        state_dev = (pred - target_obs).abs().mean()
        return action_dev, state_dev


def make_wu(cfg, loss: ClipPPOLoss, gae: GAE, actor, ppo, *, obs_key: NestedKey, obs_dim: int, action_dim: int,
            victim_obs_dim: int, victim_action_dim: int, opponent_indices: torch.Tensor):
    """Wu's :class:`~torchrl_ere.training.objective_base.Objective` around the adversary's ``loss`` and ``gae``."""
    w = cfg.wu
    models = VictimModels(obs_dim, action_dim, victim_obs_dim, victim_action_dim, surrogate_hidden=w.surrogate_hidden,
                          model_hidden=w.model_hidden, clip_obs=ppo.clip_obs, norm_obs=ppo.norm_obs)
    models = models.to(next(actor.parameters()).device)
    fit = VictimModelFit(models, opponent_indices, epochs=ppo.epochs, num_minibatches=ppo.num_minibatches,
                         surrogate_lr=w.surrogate_lr, model_lr=w.model_lr, adam_eps=ppo.adam_eps,
                         max_grad_norm=ppo.max_grad_norm, margin=w.model_margin, obs_key=obs_key)
    policy = actor.module[0]  # the TensorDictModule writing the Gaussian's "loc" and "scale"
    return Objective(WuLoss(loss, policy, models, coeff=w.coeff, ratio=w.ratio), gae, extra={"victim_models": models},
                     fit=fit)
