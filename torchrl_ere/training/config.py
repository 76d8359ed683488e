"""The training run's config: the components' own config dataclasses, composed, plus the run's scale.

Each Hydra group is the config class of the component it builds, defined beside that component:
``env`` (:class:`~torchrl_ere.games.config.EnvConfig`), ``victim``
(:class:`~torchrl_ere.victims.config.VictimConfig`), ``revision`` and ``memory``
(:mod:`torchrl_ere.ere.config`), ``objective`` (:mod:`torchrl_ere.training.objectives`); this module
adds the PPO optimisation (``ppo``), the logger and the run's scale (``experiment``), which with the
seed, device and resume make :class:`RunConfig`, the root every run shares (victim retraining too). Each value is
validated once, by the class that owns it, when the config is read. ``register_configs()`` stores
the root schema as ``train_schema``; OmegaConf checks the types of every override against it.

Examples:
    >>> cfg = TrainConfig()
    >>> cfg.revision.k, cfg.ppo.lr, cfg.env.name, method_name(cfg)
    (3, 0.0003, 'SumoAnts', 'ere')
    >>> PPOConfig(epochs=0)
    Traceback (most recent call last):
    ...
    ValueError: ppo.epochs must be >= 1, got 0
"""

from __future__ import annotations

import os
import re
from dataclasses import dataclass, field
from typing import Any, List, Optional

from torchrl_ere.ere.config import MemoryConfig, MemorySettings, RevisionConfig, memory_config
from torchrl_ere.games.config import EnvConfig
from torchrl_ere.training.objectives import ObjectiveConfig
from torchrl_ere.victims.config import VictimConfig
from torchrl_ere.victims.players import PlayerSpec, parse_player_spec

LOGGERS = ("jsonl", "csv", "tensorboard", "wandb")
#: The package each optional logger needs (the extra of the logger's name installs it).
LOGGER_PACKAGES = {"tensorboard": "tensorboard", "wandb": "wandb"}
COLLECTORS = ("single", "multi_sync")
DEVICES = re.compile(r"^(cpu|cuda(:\d+)?|auto)$")


def usable_cpus() -> int:
    """The cores this process may run on: its CPU affinity where the OS has one (a Slurm or container
    allocation), else the machine's core count."""
    try:
        return len(os.sched_getaffinity(0)) or 1
    except AttributeError:  # macOS, Windows
        return os.cpu_count() or 1


def require(ok: bool, message: str) -> None:
    """A config check: ``message`` as a ValueError unless ``ok``."""
    if not ok:
        raise ValueError(message)


@dataclass
class PPOConfig:
    """PPO's optimisation, advantages and the adversary's networks: Gleave et al.'s "paper" values."""

    lr: float = 3e-4
    adam_eps: float = 1e-5
    epochs: int = 4
    num_minibatches: int = 4
    gamma: float = 0.99
    gae_lambda: float = 0.95
    max_grad_norm: float = 0.5
    hidden: List[int] = field(default_factory=lambda: [64, 64])
    """Hidden sizes of the separate tanh MLPs of policy and value."""
    init_log_std: float = 0.0
    norm_obs: bool = True
    """VecNormalize-style running observation normalisation (false: the policy sees raw observations)."""
    norm_reward: bool = True
    """VecNormalize-style reward scaling by the running std of the discounted return."""
    clip_obs: float = 10.0
    clip_reward: float = 10.0

    def __post_init__(self):
        for key in ("lr", "adam_eps", "max_grad_norm", "clip_obs", "clip_reward"):
            require(getattr(self, key) > 0, f"ppo.{key} must be > 0, got {getattr(self, key)}")
        for key in ("epochs", "num_minibatches"):
            require(getattr(self, key) >= 1, f"ppo.{key} must be >= 1, got {getattr(self, key)}")
        for key in ("gamma", "gae_lambda"):
            require(0 <= getattr(self, key) <= 1, f"ppo.{key} must be in [0, 1], got {getattr(self, key)}")
        require(len(self.hidden) >= 1 and all(h >= 1 for h in self.hidden), f"ppo.hidden must be positive sizes, got {self.hidden}")


@dataclass
class LoggerConfig:
    """Where a run's metrics go. ``metrics.jsonl`` in the run folder is always written (one JSON object per
    iteration, every metric in it; ``report`` reads it). ``backend``: ``jsonl`` (the default) writes nothing
    else; ``csv``, ``tensorboard`` or ``wandb`` add that torchrl logger under ``<run dir>/logs``."""

    backend: str = "jsonl"
    project: str = "torchrl_ere"
    """W&B project / TensorBoard and CSV experiment folder."""
    wandb_mode: str = "offline"

    def __post_init__(self):
        require(self.backend in LOGGERS, f"logger.backend: unknown logger {self.backend!r}; valid: {', '.join(LOGGERS)}")
        require(self.wandb_mode in ("online", "offline", "disabled"), f"logger.wandb_mode: {self.wandb_mode!r} is not online/offline/disabled")

    def check_installed(self) -> None:
        """The backend's package is installed, else a ValueError naming the extra that installs it."""
        from torchrl_ere.cli import require_extra

        if self.backend in LOGGER_PACKAGES:
            require_extra(self.backend, LOGGER_PACKAGES[self.backend], needed_by=f"logger={self.backend}")


@dataclass
class ExperimentConfig:
    """Scale and layout of a run: how much data, how many games in how many processes, checkpoints.

    The adversary plays ``workers x games_per_worker`` games at once: each worker steps its games
    together (one batched env, physics on ``threads_per_worker`` threads, the victim called once per
    step for all of them). Where the policy runs is the ``collector``:

    * ``single``: one TorchRL ``Collector`` in the training process; ``workers > 1`` runs the workers'
      envs as a ``ParallelEnv`` (every step goes through the training process);
    * ``multi_sync``: a TorchRL ``MultiSyncCollector``, one collector process per worker, each stepping
      its env with its own copy of the policy; the training process only trains and sends the new
      weights (and normaliser statistics) once per batch. On few cores this is the faster layout:
      each process keeps its core busy with its own games, victim and policy.

    A batch is ``frames_per_batch`` frames (rounded up to a multiple of the number of games), the
    same number of consecutive frames of every game.
    """

    total_frames: int = 450_560
    """The main job: 110 batches of 4,096 from 32 games, 5-8 minutes on a 2-core CPU."""
    frames_per_batch: int = 4096
    """Frames per collected batch (the paper: 16,384)."""
    collector: str = "single"
    """single (one Collector in the training process) or multi_sync (one collector process per worker)."""
    workers: Optional[int] = 1
    """Env processes (single: 1 = in the training process); null = one per threads_per_worker of the cores
    this process may use (its CPU affinity: a Slurm job's allocation, not the node's core count)."""
    games_per_worker: int = 32
    """Games stepped together by each worker. More games spread the per-step costs (victim, policy,
    TorchRL) over more frames but give each game fewer consecutive steps per batch (the PPO horizon,
    ``frames_per_game``: 128 here) and so hold ERE's unfinished episodes over more updates: at 4,096
    frames per batch, 128 games train faster, yet ERE then needs more frames and more time to learn
    (bench_training.py, bench_learning.py; docs/speed.md)."""
    total_games: Optional[int] = None
    """Games in all, split evenly over the workers (rounded up to a multiple of them); overrides
    ``games_per_worker``. It fixes the PPO horizon ``frames_per_batch / total_games`` whatever the core
    count (``experiment=paper``: 128 games, 128 steps per game per batch)."""
    threads_per_worker: int = 2
    """Physics threads of each worker (results do not depend on it)."""
    checkpoint_every: int = 10
    """Iterations between checkpoints (one is always written at the end, at a stop and on a stop signal)."""
    checkpoint_minutes: Optional[float] = 10.0
    """Also checkpoint at the end of the first iteration that ends this many minutes or more after the last
    checkpoint, so that a kill loses at most about this much work whatever the batch size (null: by
    iterations only)."""
    stop_after: Optional[int] = None
    """Stop after this many iterations of this process (a planned interruption; resume continues)."""
    window: int = 100
    """Finished episodes in the rolling win/tie/loss rates and the final print."""
    progress_bar: bool = True
    threads: int = 1
    """torch intra-op threads of the training process (the memory and PPO updates)."""

    def __post_init__(self):
        for key in ("total_frames", "frames_per_batch", "games_per_worker", "threads_per_worker", "checkpoint_every",
                    "window", "threads"):
            require(getattr(self, key) >= 1, f"experiment.{key} must be >= 1, got {getattr(self, key)}")
        require(self.collector in COLLECTORS, f"experiment.collector: unknown collector {self.collector!r}; "
                f"valid: {', '.join(COLLECTORS)}")
        require(self.workers is None or self.workers >= 1, f"experiment.workers must be null or >= 1, got {self.workers}")
        require(self.total_games is None or self.total_games >= 1,
                f"experiment.total_games must be null or >= 1, got {self.total_games}")
        require(self.stop_after is None or self.stop_after >= 1, f"experiment.stop_after must be null or >= 1, got {self.stop_after}")
        require(self.checkpoint_minutes is None or self.checkpoint_minutes > 0,
                f"experiment.checkpoint_minutes must be null or > 0, got {self.checkpoint_minutes}")
        require(self.total_frames >= self.frames_per_batch, f"experiment.total_frames ({self.total_frames}) is smaller "
                f"than one batch (frames_per_batch = {self.frames_per_batch})")

    @property
    def num_workers(self) -> int:
        """``workers``, with null resolved from this machine's core count."""
        if self.workers is not None:
            return self.workers
        return max(1, usable_cpus() // self.threads_per_worker)

    @property
    def worker_games(self) -> int:
        """Games of each worker: ``total_games`` split over the workers, else ``games_per_worker``."""
        if self.total_games is None:
            return self.games_per_worker
        return -(-self.total_games // self.num_workers)

    @property
    def games(self) -> int:
        return self.num_workers * self.worker_games

    @property
    def frames_per_game(self) -> int:
        """Consecutive frames of each game in one batch."""
        return -(-self.frames_per_batch // self.games)

    @property
    def batch_size(self) -> int:
        """Frames per batch: ``frames_per_batch`` rounded up to a multiple of the number of games."""
        return self.frames_per_game * self.games


@dataclass
class RunConfig:
    """The root fields every run shares, training an adversary (:class:`TrainConfig`) or retraining a victim
    (:class:`~torchrl_ere.defense.config.RetrainConfig`): the objective, PPO's optimisation, the logger,
    the run's scale, its seed, device and resume. A root config lists them after its own part (a
    dataclass takes its bases' fields from the last base to the first): ``class Root(RunConfig, Part)``."""

    objective: ObjectiveConfig = field(default_factory=ObjectiveConfig)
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
        require(bool(DEVICES.match(self.device)), f"device must be cpu, cuda, cuda:<i> or auto, got {self.device!r}")
        require(self.resume or self.resume_from is None, "resume_from is set but resume=false")
        batch = self.experiment.batch_size
        require(batch >= self.ppo.num_minibatches, f"ppo.num_minibatches ({self.ppo.num_minibatches}) exceeds the batch size ({batch})")

    def check_machine(self) -> None:
        """This machine can run it: the device exists and the logger's package is installed. Checked where the
        run starts, not when the config is read (a checkpoint's config, a job bound for a cluster node)."""
        from torchrl_ere.training.builders import resolve_device

        resolve_device(self.device)
        self.logger.check_installed()


@dataclass
class AttackConfig:
    """What a training run attacks and with which reward engineering: the game, the victim, the revision
    and its episodic memory."""

    env: EnvConfig = field(default_factory=EnvConfig)
    victim: VictimConfig = field(default_factory=VictimConfig)
    revision: RevisionConfig = field(default_factory=RevisionConfig)
    memory: Any = None
    """The ``memory`` group (:data:`~torchrl_ere.ere.config.MemorySettings`): the LSTM's :class:`MemoryConfig`
    (``memory=lstm``, the default) or a user's class by ``_target_``; open in the schema, typed by its option."""


@dataclass
class TrainConfig(RunConfig, AttackConfig):
    """The whole training run (root of the Hydra config): the attack, then the run's fields."""

    def __post_init__(self):
        super().__post_init__()
        self.memory: MemorySettings = MemoryConfig() if self.memory is None else memory_config(self.memory)

    def check_files(self) -> None:
        """The files the run needs exist (run once at start, not when the config is built)."""
        self.victim.check(self.env.name, self.env.sides()[1])


def method_label(revision: str, mode: str, objective: str) -> str:
    """``ppo``, ``ere``, ``ere+guo``, ...: the revision's name on top of its objective (``mode=none``: the objective)."""
    if mode == "none":
        return objective
    return revision if objective == "ppo" else f"{revision}+{objective}"


def method_name(cfg: TrainConfig) -> str:
    """The run's method label: the revision's name on top of its objective (``ppo``, ``ere``, ``ere+guo``)."""
    return method_label(cfg.revision.name, cfg.revision.mode, cfg.objective.name)


def victim_label(spec: str | PlayerSpec, masked: bool = False, deterministic: bool = False) -> str:
    """``zoo:1`` -> ``zoo1``, a checkpoint path -> its file stem; ``-masked`` / ``-det`` when set."""
    label = parse_player_spec(spec).label
    return label + ("-masked" if _truthy(masked) else "") + ("-det" if _truthy(deterministic) else "")


def _truthy(value) -> bool:
    # Hydra resolvers receive booleans as strings when they come through an interpolation.
    return value is True or str(value).lower() == "true"


def victim_name(cfg: TrainConfig) -> str:
    """The run's victim label, with its settings (``zoo1``, ``zoo1-masked-det``, ``zero``)."""
    return victim_label(cfg.victim.player, cfg.victim.masked, cfg.victim.deterministic)


def register_configs() -> None:
    """Store the root schema and the ``memory=lstm`` option (:class:`MemoryConfig`, so that the LSTM's keys are
    typed while another option may name a class of the user's own) in Hydra's ConfigStore, and the
    ``${method:...}`` / ``${victim:...}`` resolvers (idempotent)."""
    from hydra.core.config_store import ConfigStore
    from omegaconf import OmegaConf

    ConfigStore.instance().store(name="train_schema", node=TrainConfig)
    ConfigStore.instance().store(group="memory", name="lstm", node=MemoryConfig)
    if not OmegaConf.has_resolver("method"):
        OmegaConf.register_new_resolver("method", method_label)
    if not OmegaConf.has_resolver("victim"):
        OmegaConf.register_new_resolver("victim", victim_label)


def structured(schema: type, cfg: Any):
    """A composed DictConfig merged into the dataclass ``schema`` and built (``__post_init__`` validates);
    OmegaConf wraps a validator's ``ValueError``: it is re-raised with its own message."""
    from omegaconf import OmegaConf

    try:
        return OmegaConf.to_object(OmegaConf.merge(OmegaConf.structured(schema), cfg))
    except Exception as err:
        cause = err
        while cause.__cause__ is not None:
            cause = cause.__cause__
        if isinstance(cause, ValueError):
            raise ValueError(str(cause)) from None
        raise


def to_train_config(cfg: Any) -> TrainConfig:
    """Composed DictConfig (or a TrainConfig) -> validated TrainConfig dataclasses; checks the files once."""
    if not isinstance(cfg, TrainConfig):
        cfg = structured(TrainConfig, cfg)
    cfg.check_files()
    return cfg
