"""A zoo agent as a PPO learner: actor and critic initialised exactly from its published weights.

The actor is the zoo policy tower (MLP, or fc + ReLU -> ``LSTMModule`` -> out for the LSTM agents)
with its state-independent ``logstd``, as a ``ProbabilisticActor`` over an ``IndependentNormal``; the
critic is the zoo value tower, read before the zoo's return filter rescales it (``v * std + mean``):
the tower predicts standardised returns, the scale of PPO's scaled rewards, where the rescaled value
is in the units of the zoo's dense training reward. So before the first update the learner's mean
action is the frozen zoo policy's and its critic the zoo value tower. The zoo's
frozen observation filter (``clip((obs - mean) / std, -5, 5)``) stays in front of both towers and is
never trained. LSTM towers keep their states under ``policy_h``/``policy_c`` and
``value_h``/``value_c`` (shape ``[..., 1, 128]``), reset at ``is_init``.
"""

from __future__ import annotations

import copy
import os
from pathlib import Path
from typing import NamedTuple

import torch
from tensordict.nn import TensorDictModule, TensorDictSequential
from torch import nn
from torchrl.envs import TensorDictPrimer
from torchrl.modules import IndependentNormal, LSTMModule, ProbabilisticActor

from torchrl_ere.defense.recurrent import lstm_module, recurrent_state_keys
from torchrl_ere.victims.policies import RunningStatsFilter, ZooPolicy, build_zoo_policy
from torchrl_ere.victims.zoo import default_zoo_dir, load_zoo_params, zoo_agent

ZOO_OBS_KEY = "zoo_observation"
POLICY_STATE = ("policy_h", "policy_c")
VALUE_STATE = ("value_h", "value_c")


class _Normalize(nn.Module):
    def __init__(self, obs_filter: RunningStatsFilter):
        super().__init__()
        self.filter = obs_filter

    def forward(self, obs: torch.Tensor) -> torch.Tensor:
        return self.filter.normalize(obs)


class _GaussianHead(nn.Module):
    """features -> (loc, scale) with the zoo's state-independent ``logstd``."""

    def __init__(self, out: nn.Module, logstd: torch.Tensor):
        super().__init__()
        self.out = out
        self.log_std = nn.Parameter(logstd.detach().clone())

    def forward(self, x: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        loc = self.out(x)
        return loc, self.log_std.exp().expand_as(loc)


class Learner(NamedTuple):
    actor: ProbabilisticActor
    critic: TensorDictSequential
    recurrent: bool
    kind: str

    @property
    def state_keys(self) -> list[str]:
        """Hidden-state keys of both towers (empty for an MLP agent)."""
        return recurrent_state_keys(self.actor) + recurrent_state_keys(self.critic)

    def primers(self) -> list[TensorDictPrimer]:
        """The env transforms that put zero hidden states in the tensordict (and reset them at reset)."""
        return [m.make_tensordict_primer() for m in [*self.actor.modules(), *self.critic.modules()]
                if isinstance(m, LSTMModule)]

    def policy(self) -> TensorDictSequential:
        """What the collector runs: the actor, then the critic (its states must be tracked too)."""
        return TensorDictSequential(self.actor, self.critic)

    def networks(self) -> nn.ModuleDict:
        """Everything a checkpoint holds (frozen filters included, as buffers)."""
        return nn.ModuleDict({"actor": self.actor, "critic": self.critic})


def _tower(prefix: str, fc: nn.Module, cell: nn.LSTMCell, head: nn.Module, head_keys: list[str],
           state_keys: tuple[str, str]) -> list[TensorDictModule]:
    return [TensorDictModule(nn.Sequential(fc, nn.ReLU()), in_keys=[ZOO_OBS_KEY], out_keys=[f"{prefix}_embedding"]),
            lstm_module(cell, in_key=f"{prefix}_embedding", out_key=f"{prefix}_features", state_keys=state_keys),
            TensorDictModule(head, in_keys=[f"{prefix}_features"], out_keys=head_keys)]


def learner_from_zoo(zoo: ZooPolicy) -> Learner:
    """Actor and critic whose parameters are copies of ``zoo``'s (trainable; the filters frozen)."""
    zoo = copy.deepcopy(zoo)
    normalize = TensorDictModule(_Normalize(zoo.obs_filter), in_keys=["observation"], out_keys=[ZOO_OBS_KEY])
    policy_head = _GaussianHead(zoo.policy_tower.out if zoo.arch.kind == "lstm" else zoo.policy_net, zoo.logstd)
    value_head = zoo.value_tower.out if zoo.arch.kind == "lstm" else zoo.value_net
    if zoo.arch.kind == "mlp":
        actor_net = [normalize, TensorDictModule(policy_head, in_keys=[ZOO_OBS_KEY], out_keys=["loc", "scale"])]
        critic_net = [normalize, TensorDictModule(value_head, in_keys=[ZOO_OBS_KEY], out_keys=["state_value"])]
    else:
        p, v = zoo.policy_tower, zoo.value_tower
        actor_net = [normalize, *_tower("policy", p.fc, p.cell, policy_head, ["loc", "scale"], POLICY_STATE)]
        critic_net = [normalize, *_tower("value", v.fc, v.cell, value_head, ["state_value"], VALUE_STATE)]
    actor = ProbabilisticActor(TensorDictSequential(*actor_net), in_keys=["loc", "scale"],
                               distribution_class=IndependentNormal, return_log_prob=True)
    critic = TensorDictSequential(*critic_net)
    for module in (actor, critic):
        module.requires_grad_(True)
        module.train()
    zoo.obs_filter.requires_grad_(False)
    return Learner(actor, critic, zoo.arch.kind == "lstm", zoo.arch.kind)


def load_zoo(game: str, agent: int, version: int, zoo_dir: str | os.PathLike | None = None, **kwargs) -> ZooPolicy:
    """The frozen zoo network of ``game`` side ``agent``, version ``version`` (deterministic unless
    ``kwargs`` say otherwise; they go to :func:`~torchrl_ere.victims.policies.build_zoo_policy`)."""
    entry = zoo_agent(game, agent, version)
    path = Path(zoo_dir) if zoo_dir is not None else default_zoo_dir()
    kwargs.setdefault("deterministic", True)
    return build_zoo_policy(load_zoo_params(path / entry.relpath, entry.sha256), entry.architecture, **kwargs)


def zoo_learner(game: str, agent: int, version: int, zoo_dir: str | os.PathLike | None = None) -> Learner:
    """:func:`learner_from_zoo` of the published agent."""
    return learner_from_zoo(load_zoo(game, agent, version, zoo_dir))
