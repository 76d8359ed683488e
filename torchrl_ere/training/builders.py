"""The setup chain of a training run: one ``make_*`` per component, each reading its config group.

make_env (adversary view with its victim, batched, normalised) -> make_policy (actor, critic) ->
make_revision (ERE transform or None) -> make_loss (ClipPPOLoss, GAE, Adam) -> make_logger.
"""

from __future__ import annotations

import functools
from typing import Any

import torch
from torchrl.data import LazyTensorStorage, ReplayBuffer, SamplerWithoutReplacement
from torchrl.envs import Compose, EnvBase, ParallelEnv, RewardSum, SerialEnv, StepCounter, TransformedEnv
from torchrl.modules import IndependentNormal, ProbabilisticActor, ValueOperator
from torchrl.objectives import ClipPPOLoss
from torchrl.objectives.value import GAE
from tensordict.nn import TensorDictModule

from torchrl_ere.training.config import TrainConfig
from torchrl_ere.training.networks import GaussianPolicyNet, ValueNet
from torchrl_ere.training.normalization import ObservationNormalizer

OBS_KEY = "observation"
NORM_OBS_KEY = "observation_norm"


def resolve_device(name: str) -> torch.device:
    if name == "auto":
        return torch.device("cuda" if torch.cuda.is_available() else "cpu")
    device = torch.device(name)
    if device.type == "cuda" and not torch.cuda.is_available():
        raise ValueError(f"device={name} but CUDA is not available on this machine")
    return device


def sides(game: str, adversary_agent: int | None) -> tuple[int, int]:
    """(adversary agent, victim agent) for a game; the default side follows zoo.md via the game."""
    if adversary_agent is None:
        from torchrl_ere.games import GAMES, make_game

        adversary_agent = getattr(GAMES[game], "default_adversary", None)
        if not isinstance(adversary_agent, int):
            adversary_agent = make_game(game).default_adversary
    return adversary_agent, 1 - adversary_agent


def _adversary_env(game: str, adversary: int, victim_spec: str, victim_kwargs: dict, env_kwargs: dict, seed: int) -> EnvBase:
    """One adversary view with its own victim (built inside the worker process)."""
    from torchrl_ere.games import AdversaryEnv
    from torchrl_ere.victims import make_player

    victim = make_player(victim_spec, game, 1 - adversary, seed=seed, **victim_kwargs)
    return AdversaryEnv(game, victim, adversary_agent=adversary, seed=seed, **env_kwargs)


def make_env(cfg: TrainConfig, *, seed: int, num_envs: int | None = None, parallel: bool | None = None,
             victim_spec: str | None = None, deterministic_victim: bool | None = None,
             normalize: bool = True) -> EnvBase:
    """Batched adversary views -> observation normaliser (raw obs kept) -> episode return and length.

    Sub-env ``i`` gets seed ``seed + i`` for its game and its victim. The observation normaliser is
    the transform at index 0 (``env.transform[0]``); its state goes into every checkpoint.
    ``normalize=False`` returns the plain batched env (evaluation: a trained player normalises itself).
    """
    num_envs = cfg.experiment.num_envs if num_envs is None else num_envs
    parallel = cfg.experiment.parallel if parallel is None else parallel
    adversary, _ = sides(cfg.env.name, cfg.env.adversary_agent)
    victim_kwargs = dict(
        deterministic=cfg.victim.deterministic if deterministic_victim is None else deterministic_victim,
        zoo_dir=cfg.victim.zoo_dir, masked=cfg.victim.masked)
    env_kwargs = dict(reward=cfg.env.reward, autocontact=cfg.env.autocontact)
    if cfg.env.reward == "anneal":  # each worker counts its own steps
        env_kwargs["anneal_frames"] = max(1, cfg.env.anneal_frames // num_envs)
    makers = [functools.partial(_adversary_env, cfg.env.name, adversary, victim_spec or cfg.victim.spec,
                                victim_kwargs, env_kwargs, seed + i) for i in range(num_envs)]
    batched = (ParallelEnv if parallel and num_envs > 1 else SerialEnv)(num_envs, makers)
    if not normalize:
        return batched
    obs_dim = batched.observation_spec[OBS_KEY].shape[-1]
    # The adversary's Gaussian sample is stored unclipped (its log-prob stays exact); AdversaryEnv clips
    # the action it plays to the action range.
    transforms = Compose(
        ObservationNormalizer(obs_dim, in_key=OBS_KEY, out_key=NORM_OBS_KEY, clip=cfg.ppo.clip_obs,
                              update=cfg.ppo.norm_obs),
        RewardSum(in_keys=["reward"], out_keys=["episode_reward"]),
        StepCounter(),
    )
    return TransformedEnv(batched, transforms)


def make_policy(cfg: TrainConfig, obs_dim: int, action_dim: int, device: torch.device):
    """ProbabilisticActor (diagonal Gaussian) and ValueOperator on the normalised observation."""
    policy_net = GaussianPolicyNet(obs_dim, action_dim, cfg.ppo.hidden, cfg.ppo.init_log_std).to(device)
    actor = ProbabilisticActor(
        TensorDictModule(policy_net, in_keys=[NORM_OBS_KEY], out_keys=["loc", "scale"]),
        in_keys=["loc", "scale"], distribution_class=IndependentNormal, return_log_prob=True)
    critic = ValueOperator(ValueNet(obs_dim, cfg.ppo.hidden).to(device), in_keys=[NORM_OBS_KEY])
    return actor, critic


def make_revision(cfg: TrainConfig, obs_dim: int, device: torch.device):
    """The ERE transform from the method and memory groups; None for plain PPO (mode=none)."""
    if cfg.method.mode == "none":
        return None
    from torchrl_ere.ere import EpisodicMemory, EpisodicRewardRevision

    memory = EpisodicMemory(obs_dim, hidden=cfg.memory.hidden, mlp=cfg.memory.mlp, encoder=cfg.memory.encoder,
                            proj_dim=cfg.memory.proj_dim)
    revision = EpisodicRewardRevision(memory, k=cfg.method.k, group_size=cfg.method.n, eps=cfg.method.eps,
                                      mode=cfg.method.mode, fit_steps=cfg.method.fit_steps,
                                      fit_batch_size=cfg.method.fit_batch_size, lr=cfg.method.lr, pad=cfg.method.pad,
                                      seed=cfg.seed)
    return revision.to(device)


def make_loss(cfg: TrainConfig, actor, critic):
    """ClipPPOLoss (PPO2-style value clipping), GAE on the critic, one Adam over both networks."""
    p = cfg.ppo
    loss = ClipPPOLoss(
        actor, critic, clip_epsilon=p.clip_epsilon, entropy_bonus=True, entropy_coeff=p.entropy_coeff,
        # stable-baselines' value loss is 0.5 * MSE; torchrl's "l2" is the plain MSE.
        critic_coeff=0.5 * p.critic_coeff, loss_critic_type="l2", normalize_advantage=p.normalize_advantage,
        clip_value=p.clip_value)
    gae = GAE(gamma=p.gamma, lmbda=p.gae_lambda, value_network=critic, average_gae=False)
    optimizer = torch.optim.Adam(loss.parameters(), lr=p.lr, eps=p.adam_eps)
    return loss, gae, optimizer


def make_buffer(size: int, minibatch: int, device: torch.device) -> ReplayBuffer:
    """A buffer holding exactly one (revised) batch; every epoch samples it without replacement."""
    return ReplayBuffer(storage=LazyTensorStorage(size, device=device),
                        sampler=SamplerWithoutReplacement(drop_last=True), batch_size=minibatch)


def make_logger(cfg: TrainConfig, run_dir, run_name: str):
    """torchrl logger for the chosen backend, writing under ``<run_dir>/logs``."""
    from torchrl.record.loggers import get_logger

    kwargs: dict[str, Any] = {}
    if cfg.logger.backend == "wandb":
        kwargs = dict(project=cfg.logger.project, mode=cfg.logger.wandb_mode, save_dir=str(run_dir))
    try:
        return get_logger(cfg.logger.backend, logger_name=str(run_dir / "logs"), experiment_name=run_name, **kwargs)
    except ImportError as err:
        extra = {"tensorboard": "tensorboard", "wandb": "wandb"}.get(cfg.logger.backend, cfg.logger.backend)
        raise ImportError(f"logger.backend={cfg.logger.backend} needs `pip install torchrl_ere[{extra}]`: {err}") from err
