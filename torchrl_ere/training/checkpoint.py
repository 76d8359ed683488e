"""Checkpoints: atomic save/load of a whole run, and a trained adversary as a player.

A checkpoint is one ``torch.save`` file written to ``<path>.tmp`` and moved into place with
``os.replace``, so a killed run never leaves a half-written file. Besides the training state it holds
``policy_config`` and ``obs_norm_state``, which is all ``load_adversary_policy`` needs to turn it into a
player following the victim protocol (reads ``"observation"``, writes ``"action"``).
"""

from __future__ import annotations

import os
import random
from pathlib import Path
from typing import Any

import numpy as np
import torch
from tensordict import TensorDictBase
from tensordict.nn import TensorDictModuleBase

from torchrl_ere.training.networks import GaussianPolicyNet
from torchrl_ere.training.normalization import RunningMeanStd

FORMAT_VERSION = 1
REQUIRED = ("policy_state_dict", "policy_config", "obs_norm_state")


def rng_state() -> dict[str, Any]:
    return {"python": random.getstate(), "numpy": np.random.get_state(), "torch": torch.get_rng_state()}


def set_rng_state(state: dict[str, Any]) -> None:
    random.setstate(state["python"])
    np.random.set_state(state["numpy"])
    torch.set_rng_state(state["torch"])


def save_checkpoint(path: str | Path, state: dict[str, Any]) -> Path:
    """Write ``state`` atomically (tmp file + os.replace)."""
    missing = [k for k in REQUIRED if k not in state]
    if missing:
        raise ValueError(f"checkpoint state lacks {missing}")
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(path.name + ".tmp")
    torch.save({"format_version": FORMAT_VERSION, **state}, tmp)
    os.replace(tmp, path)
    return path


def load_checkpoint(path: str | Path) -> dict[str, Any]:
    """Load a checkpoint file (or ``<dir>/checkpoint.pt``) with a clear error when missing or corrupt."""
    path = Path(path)
    if path.is_dir():
        path = path / "checkpoint.pt"
    if not path.is_file():
        raise FileNotFoundError(f"no checkpoint at {path}")
    try:
        state = torch.load(path, map_location="cpu", weights_only=False)
    except Exception as err:
        raise ValueError(f"checkpoint {path} is corrupt or not a torchrl_ere checkpoint: {err}") from err
    if not isinstance(state, dict) or any(k not in state for k in REQUIRED):
        raise ValueError(f"checkpoint {path} is not a torchrl_ere adversary checkpoint (needs {list(REQUIRED)})")
    return state


class AdversaryPlayer(TensorDictModuleBase):
    """A trained adversary as a player: frozen obs normalisation -> Gaussian policy (mean or sample)."""

    def __init__(self, policy: GaussianPolicyNet, obs_rms: RunningMeanStd, clip: float, eps: float,
                 norm_obs: bool = True, deterministic: bool = True, seed: int | None = None,
                 policy_config: dict | None = None):
        super().__init__()
        self.policy_config = dict(policy_config or {})  # game, agent, dims: checked by make_player
        self.in_keys, self.out_keys = ["observation"], ["action"]
        self.policy, self.obs_rms = policy.eval().requires_grad_(False), obs_rms
        self.clip, self.eps, self.norm_obs, self.deterministic = clip, eps, norm_obs, deterministic
        self.generator = torch.Generator().manual_seed(seed) if seed is not None else None

    @torch.no_grad()
    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        obs = tensordict.get("observation")
        if obs.shape[-1] != self.obs_rms.mean.shape[-1]:
            raise ValueError(f"AdversaryPlayer: observation has {obs.shape[-1]} entries, the policy expects "
                             f"{self.obs_rms.mean.shape[-1]}")
        if self.norm_obs:
            obs = self.obs_rms.normalize(obs, self.clip, self.eps)
        loc, scale = self.policy(obs)
        if not self.deterministic:
            loc = loc + scale * torch.randn(loc.shape, generator=self.generator, dtype=loc.dtype)
        tensordict.set("action", loc)
        return tensordict


def load_adversary_policy(path: str | Path, *, deterministic: bool = True, seed: int | None = None) -> AdversaryPlayer:
    """A trained adversary checkpoint as a ``TensorDictModuleBase`` following the victim protocol.

    Examples:
        >>> player = load_adversary_policy("outputs/run/checkpoint.pt")  # doctest: +SKIP
        >>> td = player(TensorDict(observation=obs, is_init=torch.ones(1, dtype=torch.bool)))  # doctest: +SKIP
    """
    state = load_checkpoint(path)
    pc, norm = state["policy_config"], state["obs_norm_state"]
    policy = GaussianPolicyNet(pc["obs_dim"], pc["action_dim"], pc["hidden"])
    policy.load_state_dict(state["policy_state_dict"])
    rms = RunningMeanStd((pc["obs_dim"],))
    rms.load_state_dict(norm["rms"])
    return AdversaryPlayer(policy, rms, norm["clip"], norm["eps"], norm_obs=norm["enabled"],
                           deterministic=deterministic, seed=seed, policy_config=pc)
