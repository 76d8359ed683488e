"""A trained adversary as a player: its policy network, its frozen normaliser, its checkpoint reader.

The training loop (``torchrl_ere.training``) writes checkpoints in the format read here and builds
its actor from :class:`GaussianPolicyNet`; ``evaluate``, ``match`` and victim retraining play the
result through :func:`load_adversary_policy`. Nothing here imports the training stack.

Checkpoints are read with ``torch.load(weights_only=True)``: tensors, numbers, strings, lists and
dicts only, so a file whose pickle names any other callable is refused before anything runs.

Examples:
    >>> import torch
    >>> net = GaussianPolicyNet(obs_dim=5, action_dim=2, hidden=[64, 64])
    >>> loc, scale = net(torch.zeros(3, 5))
    >>> loc.shape, bool((scale == 1).all())
    (torch.Size([3, 2]), True)
"""

from __future__ import annotations

import math
import pickle
import zipfile
from pathlib import Path
from typing import Any, Sequence

import torch
from tensordict import TensorDictBase
from tensordict.nn import TensorDictModuleBase
from torch import nn

from torchrl_ere.victims.batching import RNG_KEY, blocked, counter_normal
from torchrl_ere.victims.normalization import ObservationNormalizer

#: Version of the checkpoint layout; files of another version are refused with a clear message.
FORMAT_VERSION = 2
#: What a checkpoint must hold to be played.
PLAYER_KEYS = ("policy_state_dict", "policy_config", "obs_norm_state")
CHECKPOINT_NAME = "checkpoint.pt"
#: ``policy_config["kind"]`` of a retraining run's checkpoint (``retrained_zoo_lstm``, ...): a victim, not an adversary.
RETRAINED_VICTIM_KIND = "retrained_zoo"


class CheckpointError(ValueError):
    """A checkpoint file is missing, corrupt, unsafe or of another format version."""


def tanh_mlp(in_dim: int, out_dim: int, hidden: Sequence[int], out_gain: float) -> nn.Sequential:
    """Tanh MLP initialised as the PPO2 baselines do (orthogonal, gain sqrt(2), ``out_gain`` last)."""
    layers: list[nn.Module] = []
    for width in hidden:
        layers += [nn.Linear(in_dim, width), nn.Tanh()]
        in_dim = width
    layers.append(nn.Linear(in_dim, out_dim))
    for layer in layers:
        if isinstance(layer, nn.Linear):
            nn.init.orthogonal_(layer.weight, gain=out_gain if layer is layers[-1] else math.sqrt(2))
            nn.init.zeros_(layer.bias)
    return nn.Sequential(*layers)


class GaussianPolicyNet(nn.Module):
    """obs -> (loc, scale) of a diagonal Gaussian, scale = exp(log_std) shared across states (Gleave et al.)."""

    def __init__(self, obs_dim: int, action_dim: int, hidden: Sequence[int] = (64, 64), init_log_std: float = 0.0):
        super().__init__()
        self.mean = tanh_mlp(obs_dim, action_dim, hidden, out_gain=0.01)
        self.log_std = nn.Parameter(torch.full((action_dim,), float(init_log_std)))

    def forward(self, obs: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        loc = self.mean(obs)
        return loc, self.log_std.exp().expand_as(loc)


def checkpoint_file(path: str | Path) -> Path:
    """``path`` itself, or ``<path>/checkpoint.pt`` for a run directory."""
    path = Path(path)
    return path / CHECKPOINT_NAME if path.is_dir() else path


def read_checkpoint(path: str | Path) -> dict[str, Any]:
    """Load a checkpoint safely (``weights_only=True``) and check its format version and player keys."""
    path = checkpoint_file(path)
    if not path.is_file():
        raise CheckpointError(f"no checkpoint at {path}")
    if not zipfile.is_zipfile(path):
        raise CheckpointError(f"checkpoint {path} is corrupt or not a torchrl_ere checkpoint (not a torch.save file)")
    try:
        state = torch.load(path, map_location="cpu", weights_only=True)
    except pickle.UnpicklingError as err:
        reason = next((line.strip() for line in str(err).splitlines() if line.strip().startswith(("Unsupported",
                       "Trying to", "Unsupported global"))), "it names a callable")
        raise CheckpointError(f"checkpoint {path} was refused without running it: it holds objects other than "
                              f"tensors and plain data ({reason}); torchrl_ere checkpoints never do") from None
    except Exception as err:  # truncated, not a zip, not a torch file
        raise CheckpointError(f"checkpoint {path} is corrupt or not a torchrl_ere checkpoint: {err}") from None
    if not isinstance(state, dict):
        raise CheckpointError(f"checkpoint {path} is not a torchrl_ere checkpoint (no dict inside)")
    version = state.get("format_version")
    if version != FORMAT_VERSION:
        raise CheckpointError(f"checkpoint {path} has format version {version}; this torchrl_ere reads version "
                              f"{FORMAT_VERSION} (retrain, or use the torchrl_ere release that wrote it)")
    missing = [k for k in PLAYER_KEYS if k not in state]
    if missing:
        raise CheckpointError(f"checkpoint {path} is not a torchrl_ere adversary checkpoint (lacks {missing})")
    return state


def read_adversary(path: str | Path) -> dict[str, Any]:
    """:func:`read_checkpoint` of a trained adversary (``torchrl_ere.train``'s); a victim retrained by
    ``torchrl_ere.retrain`` is refused, saying what it is and which commands take it."""
    state = read_checkpoint(path)
    pc = state["policy_config"]
    if str(pc.get("kind", "")).startswith(RETRAINED_VICTIM_KIND):
        raise CheckpointError(
            f"checkpoint {checkpoint_file(path)} holds a victim retrained by torchrl_ere.retrain (zoo:"
            f"{pc.get('zoo_version')} of {pc.get('game')} agent{pc.get('agent')}), not a trained adversary: evaluate, "
            "match and retrain adversary= take torchrl_ere.train's checkpoints; continue this run with `python -m "
            "torchrl_ere.retrain resume=true hydra.run.dir=<its folder>`, report it with `python -m torchrl_ere.report "
            "<its folder>`")
    return state


class AdversaryPlayer(TensorDictModuleBase):
    """A trained adversary under the victim protocol: frozen normaliser -> Gaussian policy (mean or sample)."""

    def __init__(self, policy: GaussianPolicyNet, normalizer: ObservationNormalizer, *, deterministic: bool = True,
                 seed: int | None = None, policy_config: dict | None = None):
        super().__init__()
        self.policy_config = dict(policy_config or {})  # game, agent, dims: checked by make_player
        self.in_keys, self.out_keys = ["observation"], ["action"]
        self.policy = policy.eval().requires_grad_(False)
        self.normalizer = normalizer.eval()
        self.deterministic = deterministic
        self.generator = torch.Generator().manual_seed(seed) if seed is not None else None

    def set_seed(self, seed: int) -> None:
        self.generator = torch.Generator().manual_seed(int(seed))

    @torch.no_grad()
    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        obs = self.normalizer(tensordict.get("observation"))
        batch = obs.shape[:-1]
        (loc,) = blocked(lambda o: (self.policy(o)[0],), obs.reshape(-1, obs.shape[-1]))
        loc = loc.reshape(*batch, -1)
        if not self.deterministic:
            scale = self.policy.log_std.exp()
            rng = tensordict.get(RNG_KEY, None)
            if rng is None:
                noise = torch.randn(loc.shape, generator=self.generator, dtype=loc.dtype)
            else:  # the game's own stream (victim protocol)
                noise, rng = counter_normal(rng.reshape(-1, 2), loc.shape[-1])
                noise = noise.reshape(loc.shape)
                tensordict.set(RNG_KEY, rng.reshape(*batch, 2))
            loc = loc + scale * noise
        tensordict.set("action", loc)
        return tensordict


def load_adversary_policy(path: str | Path, *, deterministic: bool = True, seed: int | None = None) -> AdversaryPlayer:
    """A trained adversary checkpoint (or its run directory) as a player following the victim protocol.

    Examples:
        >>> player = load_adversary_policy("outputs/run/checkpoint.pt")  # doctest: +SKIP
        >>> td = player(TensorDict(observation=obs, is_init=torch.ones(1, dtype=torch.bool)))  # doctest: +SKIP
    """
    state = read_adversary(path)
    pc = state["policy_config"]
    try:
        policy = GaussianPolicyNet(pc["obs_dim"], pc["action_dim"], pc["hidden"])
        policy.load_state_dict(state["policy_state_dict"])
        normalizer = ObservationNormalizer(pc["obs_dim"])
        normalizer.load_state_dict(state["obs_norm_state"])
    except (KeyError, RuntimeError, TypeError) as err:
        raise CheckpointError(f"checkpoint {checkpoint_file(path)}: the policy does not load: {err}") from None
    return AdversaryPlayer(policy, normalizer, deterministic=deterministic, seed=seed, policy_config=pc)
