"""The setup chain of a training run: one ``make_*`` per component, each from its config group.

make_policy (actor, critic; the acting policy normalises its observation) -> make_collector (the adversary
views with their victims, batched, in the training process or in collector processes) -> revision
(``cfg.revision.make``) -> make_objective (loss, advantage step, Adam) -> make_logger.
"""

from __future__ import annotations

import functools
from typing import Any, NamedTuple

import torch
from tensordict.nn import TensorDictModule, TensorDictSequential
from torchrl.collectors import BaseCollector, Collector, MultiSyncCollector
from torchrl.data import LazyTensorStorage, ReplayBuffer, RoundRobinWriter, SamplerWithoutReplacement
from torchrl.envs import Compose, EnvBase, ParallelEnv, RewardSum, StepCounter, TransformedEnv
from torchrl.modules import IndependentNormal, ProbabilisticActor, ValueOperator

from torchrl_ere.games.config import EnvConfig
from torchrl_ere.training.config import TrainConfig
from torchrl_ere.training.objectives import Objective
from torchrl_ere.training.wu import opponent_indices
from torchrl_ere.training.networks import GaussianPolicyNet, ValueNet
from torchrl_ere.training.normalization import ObservationNormalizerTransform
from torchrl_ere.victims.config import VictimConfig
from torchrl_ere.victims.normalization import ObservationNormalizer
from torchrl_ere.victims.players import PlayerSpec

OBS_KEY = "observation"
NORM_OBS_KEY = "observation_norm"
VICTIM_KEY = "victim"


def resolve_device(name: str) -> torch.device:
    """The torch device ``device=<name>`` names (``auto``: cuda when present); a ValueError where this machine lacks it."""
    if name == "auto":
        return torch.device("cuda" if torch.cuda.is_available() else "cpu")
    device = torch.device(name)
    if device.type == "cuda" and not torch.cuda.is_available():
        raise ValueError(f"device={name} but CUDA is not available on this machine (device=cpu, or device=auto: "
                         "cuda when present)")
    if device.type == "cuda" and (device.index or 0) >= torch.cuda.device_count():
        raise ValueError(f"device={name} but this machine has {torch.cuda.device_count()} CUDA device(s)")
    return device


def adversary_env(env_cfg: EnvConfig, victim_cfg: VictimConfig, seed: int, *, num_games: int | None = None,
                  threads: int = 1, victim_spec: PlayerSpec | None = None, deterministic_victim: bool | None = None,
                  anneal_frames: int | None = None, expose_victim: bool = False) -> EnvBase:
    """``num_games`` adversary views (None: one, ``batch_size=[]``) with their victim, game ``i`` seeded
    ``seed + i``; built inside the worker process. ``expose_victim``: also the victim's observation,
    action and reward (``("victim", ...)``, for the objectives that need them)."""
    from torchrl_ere.games import AdversaryEnv

    adversary, victim_agent = env_cfg.sides()
    victim = victim_cfg.make(env_cfg.name, victim_agent, seed=seed, spec=victim_spec, deterministic=deterministic_victim)
    kwargs = dict(reward=env_cfg.reward, **env_cfg.options)
    if env_cfg.reward == "anneal":
        kwargs["anneal_frames"] = anneal_frames or env_cfg.anneal_frames
    return AdversaryEnv(env_cfg.name, victim, adversary_agent=adversary, num_games=num_games, threads=threads,
                        seed=seed, expose_victim=expose_victim, **kwargs)


def worker_env_maker(cfg: TrainConfig, *, workers: int, games: int, victim_spec: PlayerSpec | None = None,
                     deterministic_victim: bool | None = None, expose_victim: bool = False) -> functools.partial:
    """``maker(seed)`` builds one worker's ``games`` games (of ``workers``); picklable, for worker processes."""
    # The env's reward schedule counts its own frames (all its games): split the anneal over the workers.
    anneal = max(1, cfg.env.anneal_frames // workers) if cfg.env.reward == "anneal" else None
    return functools.partial(adversary_env, cfg.env, cfg.victim, num_games=games,
                             threads=cfg.experiment.threads_per_worker, victim_spec=victim_spec,
                             deterministic_victim=deterministic_victim, anneal_frames=anneal, expose_victim=expose_victim)


def make_env(cfg: TrainConfig, *, seed: int, workers: int | None = None, games_per_worker: int | None = None,
             victim_spec: PlayerSpec | None = None, deterministic_victim: bool | None = None,
             expose_victim: bool = False) -> EnvBase:
    """The adversary's games, ``batch_size=[games]`` in one process or ``[workers, games_per_worker]`` in a
    ``ParallelEnv``; game ``g`` (in worker-major order) is seeded ``seed + g``, its victim too."""
    e = cfg.experiment
    workers = e.num_workers if workers is None else workers
    games = e.worker_games if games_per_worker is None else games_per_worker
    maker = worker_env_maker(cfg, workers=workers, games=games, victim_spec=victim_spec,
                             deterministic_victim=deterministic_victim, expose_victim=expose_victim)
    if workers == 1:
        return maker(seed)
    return ParallelEnv(workers, [functools.partial(maker, seed + w * games) for w in range(workers)])


def make_training_env(env: EnvBase, normalizer: ObservationNormalizer | None = None) -> TransformedEnv:
    """Episode return and length; with ``normalizer``, also the policy's input at ``"observation_norm"``
    computed in the env (raw observation kept; training normalises in the acting policy instead)."""
    # The adversary's Gaussian sample is stored unclipped (its log-prob stays exact); AdversaryEnv clips
    # the action it plays to the action range.
    # TorchRL puts every transform it is given in eval mode; in training mode the normaliser learns.
    transforms = [RewardSum(in_keys=["reward"], out_keys=["episode_reward"]), StepCounter()]
    if normalizer is not None:
        transforms.insert(0, ObservationNormalizerTransform(normalizer, in_key=OBS_KEY, out_key=NORM_OBS_KEY))
    return TransformedEnv(env, Compose(*transforms)).train()


def acting_policy(normalizer: ObservationNormalizer, actor: ProbabilisticActor) -> TensorDictSequential:
    """What the collector runs: ``"observation_norm" = normalizer("observation")``, then the actor. The
    normaliser is frozen here (:func:`~torchrl_ere.training.normalization.normalize_collected` updates
    it once per batch); its statistics are buffers, so collector processes receive them with the weights."""
    return TensorDictSequential(TensorDictModule(normalizer, in_keys=[OBS_KEY], out_keys=[NORM_OBS_KEY]), actor)


def _collector_env(maker: functools.partial, seed: int, torch_seed: int) -> TransformedEnv:
    """One collector process's env (built in that process); ``torch_seed`` seeds the process's torch
    generator, which its copy of the policy samples actions from."""
    torch.manual_seed(torch_seed)
    return make_training_env(maker(seed))


def make_collector(cfg: TrainConfig, policy: TensorDictSequential, *, seed: int, total_frames: int,
                   device: torch.device, expose_victim: bool = False) -> BaseCollector:
    """The adversary's batches, ``[games, T]`` (``[workers, games, T]`` from a ``ParallelEnv``) of
    ``cfg.experiment.batch_size`` frames, game ``g`` (worker-major) seeded ``seed + g``.

    ``collector=single``: a ``Collector`` in this process over :func:`make_env`'s env.
    ``collector=multi_sync``: a ``MultiSyncCollector``, one process per worker, each with its own
    games, victim and copy of ``policy`` (sampling from a torch generator seeded from ``seed`` and the
    worker's index); call ``update_policy_weights_()`` after every update. Batches are cat along the
    games dim in worker order, so the data is ``[workers x games, T]`` in the same game order.
    """
    e = cfg.experiment
    common = dict(frames_per_batch=e.batch_size, total_frames=total_frames,
                  env_device=cfg.env.physics_backend.env_device(device), policy_device=device,
                  storing_device=device, split_trajs=False, auto_register_policy_transforms=False)
    if e.collector == "single":
        env = make_training_env(make_env(cfg, seed=seed, expose_victim=expose_victim))
        return Collector(env, policy, **common)
    workers, games = e.num_workers, e.worker_games
    maker = worker_env_maker(cfg, workers=workers, games=games, expose_victim=expose_victim)
    makers = [functools.partial(_collector_env, maker, seed + w * games, seed * 1009 + w) for w in range(workers)]
    with torch.random.fork_rng(devices=[]):  # in case TorchRL builds an env here for its specs
        return MultiSyncCollector(makers, policy, cat_results=0, num_threads=e.threads, num_sub_threads=1, **common)


def physics_clock(collector: BaseCollector):
    """``clock()``: the seconds of physics wall time the collector's games have used so far
    (:attr:`Physics.cpu_seconds <torchrl_ere.games.physics.Physics.cpu_seconds>` over its threads), where
    they step in this process on C MuJoCo (``collector=single``, one worker); None elsewhere."""
    env = getattr(collector, "env", None)
    physics = getattr(getattr(getattr(env, "base_env", None), "game", None), "physics", None)
    if not hasattr(physics, "cpu_seconds"):
        return None
    return lambda: physics.cpu_seconds / physics.threads


def make_normalizer(cfg: TrainConfig, obs_dim: int) -> ObservationNormalizer:
    return ObservationNormalizer(obs_dim, clip=cfg.ppo.clip_obs, enabled=cfg.ppo.norm_obs)


class Policy(NamedTuple):
    actor: ProbabilisticActor
    critic: ValueOperator
    policy_net: GaussianPolicyNet
    value_net: ValueNet


def make_policy(cfg: TrainConfig, obs_dim: int, action_dim: int, device: torch.device) -> Policy:
    """ProbabilisticActor (diagonal Gaussian) and ValueOperator on the normalised observation."""
    policy_net = GaussianPolicyNet(obs_dim, action_dim, cfg.ppo.hidden, cfg.ppo.init_log_std).to(device)
    value_net = ValueNet(obs_dim, cfg.ppo.hidden).to(device)
    actor = ProbabilisticActor(
        TensorDictModule(policy_net, in_keys=[NORM_OBS_KEY], out_keys=["loc", "scale"]),
        in_keys=["loc", "scale"], distribution_class=IndependentNormal, return_log_prob=True)
    critic = ValueOperator(value_net, in_keys=[NORM_OBS_KEY])
    return Policy(actor, critic, policy_net, value_net)


def make_objective(cfg: TrainConfig, actor, critic, env: EnvBase) -> tuple[Objective, torch.optim.Optimizer]:
    """The objective (loss module, per-batch advantage step) and one Adam over what its loss trains.

    ``env`` gives the sizes; the victim's come from its ``("victim", ...)`` outputs when the objective
    asked for them (``cfg.objective.expose_victim``), the opponent-position entries of the victim's
    observation from the game's observation layout (the blocks the masked victim freezes).
    """
    sizes: dict[str, Any] = {}
    if cfg.objective.expose_victim:
        spec = env.full_observation_spec
        if (VICTIM_KEY, OBS_KEY) not in spec.keys(True):
            raise ValueError(f"objective {cfg.objective.name} needs the env's ('victim', ...) outputs "
                             "(make_env(..., expose_victim=True))")
        _, victim_agent = cfg.env.sides()
        sizes = dict(obs_dim=spec[OBS_KEY].shape[-1], action_dim=env.action_spec.shape[-1],
                     victim_obs_dim=spec[VICTIM_KEY, OBS_KEY].shape[-1],
                     victim_action_dim=spec[VICTIM_KEY, "action"].shape[-1],
                     opponent_indices=opponent_indices(cfg.env.name, victim_agent))
    objective = cfg.objective.make(actor, critic, cfg.ppo, obs_key=NORM_OBS_KEY, **sizes)
    optimizer = torch.optim.Adam(objective.parameters(), lr=cfg.ppo.lr, eps=cfg.ppo.adam_eps)
    return objective, optimizer


def make_buffer(size: int, minibatch: int, device: torch.device) -> ReplayBuffer:
    """A buffer holding exactly one (revised) batch; every epoch samples it without replacement.

    Compilable storage and writer: their counters are plain values, not ``multiprocessing.Value`` (the buffer
    never leaves this process), so a buffer per batch makes no named semaphores, which a killed run would leak.
    """
    return ReplayBuffer(storage=LazyTensorStorage(size, device=device, compilable=True),
                        writer=RoundRobinWriter(compilable=True), sampler=SamplerWithoutReplacement(drop_last=True),
                        batch_size=minibatch)


def make_logger(cfg: TrainConfig, run_dir, run_name: str):
    """torchrl logger for the chosen backend, writing under ``<run_dir>/logs``; None for ``jsonl`` (the default:
    the run's :class:`~torchrl_ere.training.metrics.MetricSink` writes ``metrics.jsonl`` with or without one)."""
    if cfg.logger.backend == "jsonl":
        return None
    from torchrl.record.loggers import get_logger

    kwargs: dict[str, Any] = {}
    if cfg.logger.backend == "wandb":
        kwargs = dict(project=cfg.logger.project, mode=cfg.logger.wandb_mode, save_dir=str(run_dir))
    cfg.logger.check_installed()
    return get_logger(cfg.logger.backend, logger_name=str(run_dir / "logs"), experiment_name=run_name, **kwargs)
