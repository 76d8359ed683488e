"""Config schemas: one dataclass per Hydra config group, fields = the builders' keyword arguments.

Every dataclass carries the paper's defaults (Gleave et al. 2020's PPO, the ERE paper's k, n, eps), so
the Python API works without YAML. ``register_configs()`` stores them in Hydra's ConfigStore as
``<group>/schema`` (the group YAMLs pull them in with ``defaults: [schema, _self_]``) and the root as
``train_schema``. OmegaConf checks types on every override; ``to_train_config`` turns the composed
config into dataclasses, whose ``__post_init__`` checks values and fails with a message naming the key.

Examples:
    >>> cfg = TrainConfig()
    >>> cfg.method.k, cfg.ppo.lr, cfg.env.name
    (3, 0.0003, 'SumoAnts')
    >>> MethodConfig(k=0)
    Traceback (most recent call last):
    ...
    ValueError: method.k must be >= 1 (the pattern length), got 0
"""

from __future__ import annotations

import os
import re
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, List, Optional

GAME_NAMES = ("SumoAnts", "SumoHumans", "YouShallNotPassHumans", "KickAndDefend")
REWARDS = ("sparse", "dense", "anneal")
MODES = ("two_case", "all_case", "historical_score", "none")
ENCODERS = ("identity", "random_projection")
LOGGERS = ("csv", "tensorboard", "wandb")
DEVICES = re.compile(r"^(cpu|cuda(:\d+)?|auto)$")


def _check(ok: bool, message: str) -> None:
    if not ok:
        raise ValueError(message)


@dataclass
class EnvConfig:
    """The game and the adversary's view of it (``AdversaryEnv`` kwargs)."""

    name: str = "SumoAnts"
    """One of GAME_NAMES."""
    adversary_agent: Optional[int] = None
    """Agent index the adversary plays; None = the game's default side (zoo.md)."""
    reward: str = "sparse"
    """sparse (0.01 x reward_remaining, the papers'), dense, or anneal (dense -> sparse)."""
    anneal_frames: int = 0
    """Frames of the linear dense-to-sparse anneal (reward=anneal only)."""
    autocontact: bool = False
    """Sumo: count a win even if the agents never touched."""

    def __post_init__(self):
        _check(self.name in GAME_NAMES, f"env.name: unknown game {self.name!r}; valid: {', '.join(GAME_NAMES)}")
        _check(self.adversary_agent in (None, 0, 1), f"env.adversary_agent must be null, 0 or 1, got {self.adversary_agent}")
        _check(self.reward in REWARDS, f"env.reward: unknown reward {self.reward!r}; valid: {', '.join(REWARDS)}")
        _check(self.anneal_frames >= 0, f"env.anneal_frames must be >= 0, got {self.anneal_frames}")
        _check(self.reward != "anneal" or self.anneal_frames > 0, "env.reward=anneal needs env.anneal_frames > 0")


@dataclass
class VictimConfig:
    """The fixed opponent embedded in the env (``torchrl_ere.victims.make_player`` kwargs)."""

    spec: str = "zoo:1"
    """zoo:<version>, zero, random, or a path to a trained adversary checkpoint."""
    deterministic: bool = False
    """Mean action (Guo et al.) instead of sampling (Gleave et al.'s published runs)."""
    masked: bool = False
    """Gleave et al.'s masked-victim defense: opponent position frozen at the initial pose."""
    zoo_dir: Optional[str] = None
    """Directory of the published zoo agents; None = $TORCHRL_ERE_ZOO."""

    def __post_init__(self):
        spec = self.spec
        if spec.startswith("zoo:"):
            _check(spec[4:].isdigit() and int(spec[4:]) >= 1, f"victim.spec: bad zoo version in {spec!r} (use zoo:1, zoo:2, ...)")

    def check_files(self) -> None:
        """The files the victim needs exist (run at start, not when the schema is built)."""
        spec = self.spec
        if spec.startswith("zoo:"):
            zoo = self.zoo_dir or os.environ.get("TORCHRL_ERE_ZOO")
            if not zoo:
                raise FileNotFoundError(
                    "victim.spec is a zoo agent but no zoo directory is given: set victim.zoo_dir=<dir> or the "
                    "environment variable TORCHRL_ERE_ZOO (the published agents of openai/multiagent-competition, "
                    "folder agent-zoo/)"
                )
            if not Path(zoo).is_dir():
                raise FileNotFoundError(f"victim zoo directory {zoo!r} does not exist (victim.zoo_dir / TORCHRL_ERE_ZOO)")
        elif spec not in ("zero", "random") and not Path(spec).is_file():
            raise FileNotFoundError(f"victim.spec: {spec!r} is neither zoo:<version>, zero, random nor an existing "
                                    "checkpoint file")


@dataclass
class MethodConfig:
    """The reward revision (``EpisodicRewardRevision`` kwargs); mode=none is plain PPO (no transform)."""

    name: str = "ere"
    """Label used in run names and reports."""
    mode: str = "two_case"
    """two_case (ERE), all_case / historical_score (ablations), none (Gleave et al.'s PPO)."""
    k: int = 3
    """Pattern length in states; k=1 is the 'state' ablation."""
    n: int = 100
    """Group size of the running mean of episode returns (Eq. 4)."""
    eps: float = 0.1
    """Revision strength (Eq. 3)."""
    fit_steps: int = 8
    """Memory Adam steps per batch of finished episodes (batched Algorithm 3); 0 freezes the memory."""
    fit_batch_size: Optional[int] = 256
    """Patterns per memory Adam step (null: all patterns of the batch)."""
    lr: float = 1e-3
    """Adam learning rate of the episodic memory."""
    pad: Optional[str] = None
    """null (steps without a full pattern stay unrevised) or edge (repeat the final state)."""

    def __post_init__(self):
        _check(self.mode in MODES, f"method.mode: unknown mode {self.mode!r}; valid: {', '.join(MODES)}")
        _check(self.k >= 1, f"method.k must be >= 1 (the pattern length), got {self.k}")
        _check(self.n >= 1, f"method.n must be >= 1 (the group size), got {self.n}")
        _check(self.eps >= 0, f"method.eps must be >= 0, got {self.eps}")
        _check(self.fit_steps >= 0, f"method.fit_steps must be >= 0, got {self.fit_steps}")
        _check(self.fit_batch_size is None or self.fit_batch_size >= 1,
               f"method.fit_batch_size must be null or >= 1, got {self.fit_batch_size}")
        _check(self.pad in (None, "edge"), f"method.pad must be null or edge, got {self.pad!r}")
        _check(self.lr > 0, f"method.lr must be > 0, got {self.lr}")


@dataclass
class MemoryConfig:
    """The episodic memory (``EpisodicMemory`` kwargs, Table 4)."""

    hidden: int = 256
    mlp: int = 512
    encoder: str = "identity"
    """identity (standardised observation) or random_projection (fixed seeded matrix to proj_dim)."""
    proj_dim: int = 64

    def __post_init__(self):
        _check(self.encoder in ENCODERS, f"memory.encoder: unknown encoder {self.encoder!r}; valid: {', '.join(ENCODERS)}")
        for key in ("hidden", "mlp", "proj_dim"):
            _check(getattr(self, key) >= 1, f"memory.{key} must be >= 1, got {getattr(self, key)}")


@dataclass
class PPOConfig:
    """PPO and the adversary's networks, Gleave et al.'s "paper" values (baselines.md)."""

    lr: float = 3e-4
    adam_eps: float = 1e-5
    epochs: int = 4
    num_minibatches: int = 4
    gamma: float = 0.99
    gae_lambda: float = 0.95
    clip_epsilon: float = 0.2
    clip_value: bool = True
    """Clip the value update like the PPO2 baseline (same range as the policy clip)."""
    entropy_coeff: float = 0.0
    critic_coeff: float = 0.5
    max_grad_norm: float = 0.5
    normalize_advantage: bool = True
    hidden: List[int] = field(default_factory=lambda: [64, 64])
    """Hidden sizes of the separate tanh MLPs of policy and value."""
    init_log_std: float = 0.0
    norm_obs: bool = True
    """VecNormalize-style running observation normalisation."""
    norm_reward: bool = True
    """VecNormalize-style reward scaling by the running std of the discounted return."""
    clip_obs: float = 10.0
    clip_reward: float = 10.0

    def __post_init__(self):
        for key in ("lr", "adam_eps", "clip_epsilon", "max_grad_norm", "clip_obs", "clip_reward"):
            _check(getattr(self, key) > 0, f"ppo.{key} must be > 0, got {getattr(self, key)}")
        for key in ("epochs", "num_minibatches"):
            _check(getattr(self, key) >= 1, f"ppo.{key} must be >= 1, got {getattr(self, key)}")
        for key in ("gamma", "gae_lambda"):
            _check(0 <= getattr(self, key) <= 1, f"ppo.{key} must be in [0, 1], got {getattr(self, key)}")
        for key in ("entropy_coeff", "critic_coeff"):
            _check(getattr(self, key) >= 0, f"ppo.{key} must be >= 0, got {getattr(self, key)}")
        _check(len(self.hidden) >= 1 and all(h >= 1 for h in self.hidden), f"ppo.hidden must be positive sizes, got {self.hidden}")


@dataclass
class LoggerConfig:
    """torchrl logger backend; metrics.jsonl in the run directory is always written as well."""

    backend: str = "csv"
    project: str = "torchrl_ere"
    """W&B project / TensorBoard and CSV experiment folder."""
    wandb_mode: str = "offline"

    def __post_init__(self):
        _check(self.backend in LOGGERS, f"logger.backend: unknown logger {self.backend!r}; valid: {', '.join(LOGGERS)}")
        _check(self.wandb_mode in ("online", "offline", "disabled"), f"logger.wandb_mode: {self.wandb_mode!r} is not online/offline/disabled")


@dataclass
class ExperimentConfig:
    """Scale of a run: how much data, how many envs, how often to checkpoint."""

    total_frames: int = 163_840
    num_envs: int = 2
    frames_per_env: int = 2048
    """Frames per sub-env per collected batch (batch = num_envs x frames_per_env)."""
    parallel: bool = False
    """ParallelEnv (one process per sub-env) instead of SerialEnv; worth it with cores to spare."""
    checkpoint_every: int = 10
    """Iterations between checkpoints (one is always written at the end)."""
    stop_after: Optional[int] = None
    """Stop after this many iterations of this process (a planned interruption; resume continues)."""
    window: int = 100
    """Finished episodes in the rolling win/tie/loss rates and the final print."""
    progress_bar: bool = True
    threads: int = 1
    """torch intra-op threads of the training process (small networks: more threads only contend)."""

    def __post_init__(self):
        for key in ("total_frames", "num_envs", "frames_per_env", "checkpoint_every", "window", "threads"):
            _check(getattr(self, key) >= 1, f"experiment.{key} must be >= 1, got {getattr(self, key)}")
        _check(self.stop_after is None or self.stop_after >= 1, f"experiment.stop_after must be null or >= 1, got {self.stop_after}")
        batch = self.num_envs * self.frames_per_env
        _check(self.total_frames >= batch, f"experiment.total_frames ({self.total_frames}) is smaller than one batch "
               f"(num_envs x frames_per_env = {batch})")


@dataclass
class TrainConfig:
    """The whole training run (root of the Hydra config)."""

    env: EnvConfig = field(default_factory=EnvConfig)
    victim: VictimConfig = field(default_factory=VictimConfig)
    method: MethodConfig = field(default_factory=MethodConfig)
    memory: MemoryConfig = field(default_factory=MemoryConfig)
    ppo: PPOConfig = field(default_factory=PPOConfig)
    logger: LoggerConfig = field(default_factory=LoggerConfig)
    experiment: ExperimentConfig = field(default_factory=ExperimentConfig)
    seed: int = 0
    device: str = "cpu"
    """cpu, cuda, cuda:<i>, or auto (cuda when present)."""
    resume: bool = False
    """Continue from the checkpoint in resume_from (default: this run directory) to the same total frames."""
    resume_from: Optional[str] = None

    def __post_init__(self):
        _check(bool(DEVICES.match(self.device)), f"device must be cpu, cuda, cuda:<i> or auto, got {self.device!r}")
        _check(self.resume or self.resume_from is None, "resume_from is set but resume=false")
        batch = self.experiment.num_envs * self.experiment.frames_per_env
        _check(batch >= self.ppo.num_minibatches, f"ppo.num_minibatches ({self.ppo.num_minibatches}) exceeds the batch size ({batch})")


GROUPS = {
    "env": EnvConfig,
    "victim": VictimConfig,
    "method": MethodConfig,
    "memory": MemoryConfig,
    "ppo": PPOConfig,
    "logger": LoggerConfig,
    "experiment": ExperimentConfig,
}


def register_configs() -> None:
    """Store the schemas in Hydra's ConfigStore (idempotent)."""
    from hydra.core.config_store import ConfigStore

    cs = ConfigStore.instance()
    cs.store(name="train_schema", node=TrainConfig)
    for group, schema in GROUPS.items():
        cs.store(group=group, name="schema", node=schema)


def to_train_config(cfg: Any) -> TrainConfig:
    """Composed DictConfig (or a TrainConfig) -> validated TrainConfig dataclasses."""
    if not isinstance(cfg, TrainConfig):
        from omegaconf import OmegaConf

        try:
            cfg = OmegaConf.to_object(OmegaConf.merge(OmegaConf.structured(TrainConfig), cfg))
        except Exception as err:  # OmegaConf wraps __post_init__ errors: surface the original message
            cause = err
            while cause.__cause__ is not None:
                cause = cause.__cause__
            if isinstance(cause, ValueError):
                raise ValueError(str(cause)) from None
            raise
    cfg.victim.check_files()
    return cfg
