"""The training loop: Collector -> ERE revision -> reward scaling -> advantages -> buffer -> the objective's loss.

Read top to bottom: seeding, setup chain, (resume), then one iteration per collected batch:
1. collect ``frames_per_batch`` frames of all games with the current policy (in this process or in
   collector processes), then complete the batch's normalised observations and merge the batch into
   the observation statistics; tag its steps with the number of policy updates so far;
2. revise: the ERE transform returns the batch's finished episodes with revised rewards (unfinished
   fragments wait for a later batch), or with ``revision.unfinished=train`` the batch as collected with
   the finished episodes' steps revised; plain PPO uses the batch as collected;
3. scale rewards VecNormalize-style, then the objective's per-batch step on the revised, scaled
   rewards (GAE; Guo: both critics' GAE; Wu: also fits the victim models and the attention weights);
4. extend a fresh buffer once with the batch; the objective's loss (ClipPPOLoss and its extra terms)
   for epochs x minibatches, at the objective's learning rate;
5. send the new weights to the collector; log (with how old the trained steps are), checkpoint.

The run's frame (counters, resume, checkpoint cadence, stop, metric rows, summary lines) is
:class:`~torchrl_ere.training.harness.RunLoop`, shared with victim retraining.
"""

from __future__ import annotations

import dataclasses
import math
from pathlib import Path
from typing import Any

import torch
from tensordict import TensorDictBase

from torchrl_ere.ere.collector import POLICY_VERSION_KEY, stamp_policy_version
from torchrl_ere.ere.revision import has_steps
from torchrl_ere.training.builders import (NORM_OBS_KEY, OBS_KEY, acting_policy, make_collector, make_env, make_logger,
                                           make_normalizer, make_objective, make_policy, physics_clock,
                                           resolve_device)
from torchrl_ere.training.config import TrainConfig, method_name, to_train_config
from torchrl_ere.training.metrics import format_rates, outcome_rates, rate_metrics
from torchrl_ere.training.normalization import ReturnNormalizer, normalize_collected
from torchrl_ere.training.objectives import Objective
from torchrl_ere.training.harness import (RunLoop, episode_metrics, finished_episodes, ppo_update, run_logging, say,
                                          seed_everything, workers_ignore_stop_signals)
from torchrl_ere.training.sweeps import run_label
from torchrl_ere.victims.normalization import ObservationNormalizer


STALENESS_BINS = ("0", "1", "2", "3plus")


def staleness(data: TensorDictBase, version: int) -> dict[str, float]:
    """Share of the trained steps collected 0, 1, 2 and >= 3 policy updates before this update (``version``
    updates so far), and their mean age. ERE trains held fragments of unfinished episodes once their
    episode finishes, so its data can be older than the batch; PPO's never is."""
    n = data.batch_size.numel()
    if n == 0:
        return {f"train/stale_{b}": math.nan for b in STALENESS_BINS} | {"train/mean_age": math.nan}
    age = version - data.get(POLICY_VERSION_KEY).reshape(-1)
    counts = torch.bincount(age.clamp(0, 3), minlength=4).double() / n
    return {f"train/stale_{b}": c for b, c in zip(STALENESS_BINS, counts.tolist())} | {
        "train/mean_age": age.double().mean().item()}


def ere_diagnostics(data: TensorDictBase, revision) -> dict[str, float]:
    """The revision's own ``ere/`` metrics (memory loss, share revised, delta) plus the mean reward change."""
    out = dict(revision.diagnostics())
    if has_steps(data):
        out["ere/mean_revision"] = (data["next", "reward"] - data["next", "reward_env"]).mean().item()
    return out


@dataclasses.dataclass
class TrainingState:
    """What a training checkpoint holds beside the run's counters: the learners, the normalisers, the
    revision, the objective's own state (Guo's victim critic, Wu's victim models and their optimiser)."""

    cfg: TrainConfig
    obs_norm: ObservationNormalizer
    policy_net: torch.nn.Module
    value_net: torch.nn.Module
    optimizer: torch.optim.Optimizer
    objective: Objective
    reward_norm: ReturnNormalizer | None
    revision: Any
    obs_dim: int
    action_dim: int
    adversary: int

    def state_dict(self) -> dict[str, Any]:
        cfg = self.cfg
        return {
            "policy_config": {"obs_dim": self.obs_dim, "action_dim": self.action_dim, "hidden": list(cfg.ppo.hidden),
                              "game": cfg.env.name, "agent": self.adversary},
            "policy_state_dict": self.policy_net.state_dict(), "value_state_dict": self.value_net.state_dict(),
            "optimizer_state_dict": self.optimizer.state_dict(),
            "obs_norm_state": self.obs_norm.state_dict(),
            "reward_norm_state": None if self.reward_norm is None else self.reward_norm.state_dict(),
            "revision_state": None if self.revision is None else self.revision.resumable_state_dict(),
            "objective_state": self.objective.state_dict()}

    def load_state_dict(self, state: dict[str, Any]) -> None:
        self.policy_net.load_state_dict(state["policy_state_dict"])
        self.value_net.load_state_dict(state["value_state_dict"])
        self.optimizer.load_state_dict(state["optimizer_state_dict"])
        self.obs_norm.load_state_dict(state["obs_norm_state"])
        self.objective.load_state_dict(state.get("objective_state"))
        if self.reward_norm is not None:
            self.reward_norm.load_state_dict(state["reward_norm_state"])
        if self.revision is not None:
            # A resumed run starts new episodes with new trajectory ids: the killed run's unfinished
            # fragments can never finish. Memory, optimiser, normaliser and group statistics carry on.
            self.revision.load_state_dict(state["revision_state"])
            self.revision.drop_held()


def train(cfg: Any, run_dir: str | Path) -> dict[str, Any]:
    """Train an adversary as configured; returns the final rates over the last ``window`` episodes.

    ``cfg`` is a composed Hydra config (validated here) or an already validated :class:`TrainConfig`.
    """
    if not isinstance(cfg, TrainConfig):
        cfg = to_train_config(cfg)
    with run_logging(run_dir, cfg.experiment.threads):
        return _train(cfg, Path(run_dir))


def _train(cfg: TrainConfig, run_dir: Path) -> dict[str, Any]:
    seed_everything(cfg.seed)
    device = resolve_device(cfg.device)
    adversary, victim_agent = cfg.env.sides()

    name = run_label(cfg)

    # Setup chain (the logger first: a missing optional backend fails before any env starts).
    logger = make_logger(cfg, run_dir, name)
    specs = make_env(cfg, seed=cfg.seed, workers=1, games_per_worker=1, expose_victim=cfg.objective.expose_victim)
    obs_dim, action_dim = specs.observation_spec[OBS_KEY].shape[-1], specs.action_spec.shape[-1]
    obs_norm = make_normalizer(cfg, obs_dim)
    actor, critic, policy_net, value_net = make_policy(cfg, obs_dim, action_dim, device)
    revision = cfg.revision.make(obs_dim, cfg.memory, seed=cfg.seed, action_dim=action_dim)
    if revision is not None:
        revision = revision.to(device)
    reward_norm = ReturnNormalizer(cfg.ppo.gamma, clip=cfg.ppo.clip_reward) if cfg.ppo.norm_reward else None
    objective, optimizer = make_objective(cfg, actor, critic, specs)
    specs.close()
    state = TrainingState(cfg, obs_norm, policy_net, value_net, optimizer, objective, reward_norm, revision, obs_dim,
                          action_dim, adversary)
    loop = RunLoop(cfg, run_dir, name, state, logger)
    loop.resume()

    if logger is not None and loop.iteration == 0:
        logger.log_hparams({f"{g}.{k}": v if isinstance(v, (bool, int, float, str)) else str(v)  # TensorBoard: scalars
                            for g, sub in dataclasses.asdict(cfg).items() if isinstance(sub, dict) for k, v in sub.items()})
    say(f"[{name}] adversary agent {adversary} vs {cfg.victim.spec} (agent {victim_agent}, "
        f"{'deterministic' if cfg.victim.deterministic else 'stochastic'}{', masked' if cfg.victim.masked else ''}), "
        f"method {method_name(cfg)} (revision mode {cfg.revision.mode}, objective {cfg.objective.name}), "
        f"{loop.total_frames} frames, run dir {run_dir}")
    if loop.nothing_left():
        return loop.result()

    # A resumed run plays fresh episodes (games seeded from the frame count), not a replay of the first ones.
    with workers_ignore_stop_signals():  # the collector's processes: this one stops them
        collector = make_collector(cfg, acting_policy(obs_norm, actor), seed=cfg.seed + loop.frames,
                                   total_frames=loop.remaining, device=device,
                                   expose_victim=cfg.objective.expose_victim)
    with loop.collecting(collector):  # stop signals; the collector shut down however it ends
        for batch in loop.batches(collector, physics_clock(collector)):
            # 1. Collect: the batch's normalised observations (identity when norm_obs=false), its policy's version.
            normalize_collected(batch, obs_norm, in_key=OBS_KEY, out_key=NORM_OBS_KEY)
            stamp_policy_version(batch, loop.updates)
            loop.lap("collect")
            episodes = finished_episodes(batch, unstable="unstable")
            loop.window.extend(episodes["outcome"].tolist())
            step_reward = batch["next", "reward"].mean().item()  # env reward per frame, before revision and scaling

            # 2. Revise: finished episodes, revised (ERE), or the batch as collected (PPO).
            data = (revision.revise(batch) if revision is not None
                    else batch.set(("next", "reward_env"), batch["next", "reward"]))
            loop.lap("revise")
            metrics = ere_diagnostics(data, revision) if revision is not None else {}

            # 3. Scale the rewards, then the objective's per-batch step (advantages) on the revised rewards.
            if has_steps(data):
                if reward_norm is not None:
                    data.set(("next", "reward"), reward_norm(data["next", "reward"], data["next", "done"]))
                metrics.update(objective.prepare(data))
            loop.lap("gae")

            # 4. Buffer and loss, at the objective's rate; 5. the new weights to the collector.
            lr = loop.set_learning_rate(optimizer)
            metrics.update(ppo_update(data, objective.loss, optimizer, cfg, device))
            collector.update_policy_weights_()  # and the normaliser's statistics (collector processes)
            loop.lap("ppo")

            # Log (with how old the trained steps are), checkpoint.
            rates = outcome_rates(loop.window)
            metrics.update(staleness(data, loop.updates))
            metrics.update({
                **episode_metrics(episodes), "train/trained_frames": data.batch_size.numel(),
                "train/unstable_episodes": int(episodes["unstable"].sum()),  # diverged physics, ended as ties
                **rate_metrics("train/", rates), **rate_metrics("train/batch_", outcome_rates(episodes["outcome"].tolist())),
                "train/step_reward": step_reward, "train/action_std": policy_net.log_std.exp().mean().item(),
                "train/lr": lr, "victim/deterministic": float(cfg.victim.deterministic),
                "victim/masked": float(cfg.victim.masked)})
            loop.end_iteration(metrics, win=rates["win_rate"], non_loss=rates["non_loss_rate"])
    final = loop.result()
    loop.finish(f"rates over the last {format_rates(final)}", f"Rates so far over the last {format_rates(final)}")
    return final
