"""The training loop: Collector -> ERE revision -> reward scaling -> advantages -> buffer -> the objective's loss.

Read top to bottom: seeding, setup chain, (resume), then one iteration per collected batch:
1. collect ``frames_per_batch`` frames of all games with the current policy (in this process or in
   collector processes), then complete the batch's normalised observations and merge the batch into
   the observation statistics; tag its steps with the number of policy updates so far;
2. revise: the ERE transform returns the batch's finished episodes with revised rewards (unfinished
   fragments wait for a later batch); plain PPO uses the batch as collected;
3. scale rewards VecNormalize-style, then the objective's per-batch step on the revised, scaled
   rewards (GAE; Guo: both critics' GAE; Wu: also fits the victim models and the attention weights);
4. extend a fresh buffer once with the batch; the objective's loss (ClipPPOLoss and its extra terms)
   for epochs x minibatches, at the objective's learning rate;
5. send the new weights to the collector; log (with how old the trained steps are), checkpoint.
"""

from __future__ import annotations

import contextlib
import dataclasses
import logging
import math
import random
import time
from collections import deque
from pathlib import Path
from typing import Any

import numpy as np
import torch
from tensordict import TensorDictBase
from torchrl.modules import set_recurrent_mode
from tqdm.auto import tqdm

from torchrl_ere.ere.collector import POLICY_VERSION_KEY
from torchrl_ere.training.builders import (NORM_OBS_KEY, OBS_KEY, acting_policy, make_buffer, make_collector, make_env,
                                           make_logger, make_normalizer, make_objective, make_policy, resolve_device)
from torchrl_ere.training.checkpoint import CHECKPOINT_NAME, load_checkpoint, rng_state, save_checkpoint, set_rng_state
from torchrl_ere.training.config import TrainConfig, method_name, to_train_config
from torchrl_ere.training.metrics import MetricSink, format_rates, outcome_rates
from torchrl_ere.training.normalization import ReturnNormalizer, normalize_collected
from torchrl_ere.training.objectives import Objective
from torchrl_ere.training.sweeps import run_label
from torchrl_ere.victims.normalization import ObservationNormalizer


def run_name(cfg: TrainConfig) -> str:
    """``<game>__<method>__<victim>__seed<s>``, then the values this job's sweep varies (if any)."""
    return run_label(cfg)


SUMMARY_LOG = "train.log"
_summary = logging.getLogger("torchrl_ere.run")
_summary.propagate = False  # printed here; Hydra's console handler would print it twice


def say(message: str) -> None:
    """Print one of the run's summary lines and append it to ``<run dir>/train.log``."""
    print(message, flush=True)
    _summary.info(message)


def seed_everything(seed: int) -> None:
    random.seed(seed)
    np.random.seed(seed)
    torch.manual_seed(seed)


def finished_episodes(batch: TensorDictBase) -> dict[str, torch.Tensor]:
    """Outcome, instability, length and env return of every episode that ended in a collected batch."""
    done = batch["next", "done"].squeeze(-1)
    return {"outcome": batch["next", "outcome"].squeeze(-1)[done],
            "unstable": batch["next", "unstable"].squeeze(-1)[done],
            "length": batch["next", "step_count"].squeeze(-1)[done].float(),
            "reward": batch["next", "episode_reward"].squeeze(-1)[done]}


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
    if data.batch_size.numel() > 0:
        out["ere/mean_revision"] = (data["next", "reward"] - data["next", "reward_env"]).mean().item()
    return out


def ppo_update(data: TensorDictBase, loss_module, optimizer, cfg: TrainConfig, device, *,
               recurrent: bool = False) -> dict[str, float]:
    """Epochs x minibatches of the objective's loss (every ``loss_*`` term summed) on one batch (buffer
    extended once).

    ``recurrent``: ``data`` is ``[sequences, length]`` (:func:`torchrl_ere.defense.recurrent.sequences`),
    minibatches are whole sequences and the networks run in recurrent mode.
    """
    n = data.batch_size[0] if recurrent else data.batch_size.numel()
    minibatch = n // cfg.ppo.num_minibatches
    if minibatch == 0:
        return {}
    rows = data if recurrent else data.reshape(-1)
    buffer = make_buffer(n, minibatch, device)
    buffer.extend(rows)
    sums: dict[str, float] = {}
    for _ in range(cfg.ppo.epochs):
        for _ in range(cfg.ppo.num_minibatches):
            with set_recurrent_mode(True) if recurrent else contextlib.nullcontext():
                losses = loss_module(buffer.sample())
            total = sum(v for k, v in losses.items() if k.startswith("loss_"))
            optimizer.zero_grad()
            total.backward()
            grad_norm = torch.nn.utils.clip_grad_norm_(loss_module.parameters(), cfg.ppo.max_grad_norm)
            optimizer.step()
            for k, v in losses.items():
                if v.numel() == 1:
                    sums[f"loss/{k.removeprefix('loss_')}"] = sums.get(f"loss/{k.removeprefix('loss_')}", 0.0) + v.item()
            sums["loss/grad_norm"] = sums.get("loss/grad_norm", 0.0) + grad_norm.item()
    updates = cfg.ppo.epochs * cfg.ppo.num_minibatches
    return {k: v / updates for k, v in sums.items()}


@dataclasses.dataclass
class Run:
    """Everything a checkpoint holds: the learners, the normalisers, the revision, the objective's own
    state (Guo's victim critic, Wu's victim models and their optimiser), the counters."""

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
    frames: int = 0
    iteration: int = 0
    window: deque = dataclasses.field(default_factory=deque)

    def state_dict(self) -> dict[str, Any]:
        cfg = self.cfg
        return {
            "config": dataclasses.asdict(cfg), "frames": self.frames, "iteration": self.iteration,
            "window": list(self.window),
            "policy_config": {"obs_dim": self.obs_dim, "action_dim": self.action_dim, "hidden": list(cfg.ppo.hidden),
                              "game": cfg.env.name, "agent": self.adversary},
            "policy_state_dict": self.policy_net.state_dict(), "value_state_dict": self.value_net.state_dict(),
            "optimizer_state_dict": self.optimizer.state_dict(),
            "obs_norm_state": self.obs_norm.state_dict(),
            "reward_norm_state": None if self.reward_norm is None else self.reward_norm.state_dict(),
            "revision_state": None if self.revision is None else self.revision.state_dict(),
            "objective_state": self.objective.state_dict(),
            "rng": rng_state()}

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
        self.frames, self.iteration = state["frames"], state["iteration"]
        self.window.extend(state["window"])
        set_rng_state(state["rng"])


def train(cfg: Any, run_dir: str | Path) -> dict[str, Any]:
    """Train an adversary as configured; returns the final rates over the last ``window`` episodes.

    ``cfg`` is a composed Hydra config (validated here) or an already validated :class:`TrainConfig`.
    """
    if not isinstance(cfg, TrainConfig):
        cfg = to_train_config(cfg)
    with run_logging(run_dir, cfg.experiment.threads):
        return _train(cfg, Path(run_dir))


@contextlib.contextmanager
def run_logging(run_dir: str | Path, threads: int):
    """Within: ``threads`` torch threads and :func:`say` lines appended to ``<run_dir>/train.log``."""
    previous = torch.get_num_threads()
    torch.set_num_threads(threads)
    Path(run_dir).mkdir(parents=True, exist_ok=True)
    handler = logging.FileHandler(Path(run_dir) / SUMMARY_LOG)  # appends
    handler.setFormatter(logging.Formatter("[%(asctime)s] %(message)s"))
    _summary.addHandler(handler)
    _summary.setLevel(logging.INFO)
    try:
        yield
    finally:
        torch.set_num_threads(previous)  # closing a batched env also changes it
        _summary.removeHandler(handler)
        handler.close()


def collected(collector, threads: int):
    """The collector's batches, collected on one torch thread, with ``threads`` torch threads in between
    (revision, advantages, PPO). The policy's and victim's small ops gain nothing from more threads, and
    torch's OpenMP workers keep spinning after each op on the cores the physics threads need."""
    batches = iter(collector)
    while True:
        torch.set_num_threads(1)
        batch = next(batches, None)
        torch.set_num_threads(threads)
        if batch is None:
            return
        yield batch


def _train(cfg: TrainConfig, run_dir: Path) -> dict[str, Any]:
    logging.getLogger("torchrl").setLevel(logging.WARNING)  # one "Initialized storage" line per batch otherwise
    run_dir.mkdir(parents=True, exist_ok=True)
    seed_everything(cfg.seed)
    device = resolve_device(cfg.device)
    adversary, victim_agent = cfg.env.sides()
    batch_size = cfg.experiment.batch_size
    total_frames = math.ceil(cfg.experiment.total_frames / batch_size) * batch_size

    # Setup chain (the logger first: a missing optional backend fails before any env starts).
    logger = make_logger(cfg, run_dir, run_name(cfg))
    sink = MetricSink(logger, run_dir / "metrics.jsonl")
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
    run = Run(cfg, obs_norm, policy_net, value_net, optimizer, objective, reward_norm, revision, obs_dim, action_dim,
              adversary, window=deque(maxlen=cfg.experiment.window))
    window = run.window
    ckpt_path = run_dir / CHECKPOINT_NAME
    if cfg.resume:
        source = Path(cfg.resume_from) if cfg.resume_from else ckpt_path
        run.load_state_dict(load_checkpoint(source))
        dropped = sink.keep_until(run.iteration)
        say(f"[{run_name(cfg)}] resuming from {source} at {run.frames} frames (iteration {run.iteration})"
              + (f"; dropped {dropped} metric rows logged after that checkpoint" if dropped else ""))

    if logger is not None and run.iteration == 0:
        logger.log_hparams({f"{g}.{k}": v if isinstance(v, (bool, int, float, str)) else str(v)  # TensorBoard: scalars
                            for g, sub in dataclasses.asdict(cfg).items() if isinstance(sub, dict) for k, v in sub.items()})
    say(f"[{run_name(cfg)}] adversary agent {adversary} vs {cfg.victim.spec} (agent {victim_agent}, "
        f"{'deterministic' if cfg.victim.deterministic else 'stochastic'}{', masked' if cfg.victim.masked else ''}), "
        f"method {method_name(cfg)} (revision mode {cfg.revision.mode}, objective {cfg.objective.name}), "
        f"{total_frames} frames, run dir {run_dir}")

    remaining = total_frames - run.frames
    if remaining <= 0:
        say(f"[{run_name(cfg)}] nothing left to train: the checkpoint already reached the total frame count")
        return {**outcome_rates(window, with_ci=True), "frames": run.frames, "iterations": run.iteration,
                "stopped": False}
    # A resumed run plays fresh episodes (games seeded from the frame count), not a replay of the first ones.
    collector = make_collector(cfg, acting_policy(obs_norm, actor), seed=cfg.seed + run.frames, total_frames=remaining,
                               device=device, expose_victim=cfg.objective.expose_victim)
    bar = tqdm(total=total_frames, initial=run.frames, unit="frames", disable=not cfg.experiment.progress_bar,
               dynamic_ncols=True)
    stopped_after, stopped = 0, False
    t_collect = time.perf_counter()
    for batch in collected(collector, cfg.experiment.threads):
        normalize_collected(batch, obs_norm, in_key=OBS_KEY, out_key=NORM_OBS_KEY)  # identity when norm_obs=false
        batch.set(POLICY_VERSION_KEY, torch.full(batch.shape, run.iteration))  # updates its policy had had
        t0 = time.perf_counter()
        timings = {"time/collect": t0 - t_collect}
        run.frames += batch.numel()
        run.iteration += 1
        episodes = finished_episodes(batch)
        window.extend(episodes["outcome"].tolist())
        step_reward = batch["next", "reward"].mean().item()  # env reward per frame, before revision and scaling

        # Revision: finished episodes, revised (ERE) or the batch as collected (PPO).
        data = revision.revise(batch) if revision is not None else batch.set(("next", "reward_env"), batch["next", "reward"])
        t1 = time.perf_counter()
        timings["time/revise"] = t1 - t0
        metrics = ere_diagnostics(data, revision) if revision is not None else {}

        # Reward scaling, then the objective's per-batch step (advantages) on the revised rewards.
        if data.batch_size.numel() > 0:
            if reward_norm is not None:
                data.set(("next", "reward"), reward_norm(data["next", "reward"], data["next", "done"]))
            metrics.update(objective.prepare(data))
        t2 = time.perf_counter()
        timings["time/gae"] = t2 - t1

        lr = cfg.objective.learning_rate(cfg.ppo.lr, run.frames - batch.numel(), total_frames)
        for group in optimizer.param_groups:
            group["lr"] = lr
        metrics.update(ppo_update(data, objective.loss, optimizer, cfg, device))
        collector.update_policy_weights_()  # and the normaliser's statistics (collector processes)
        t3 = time.perf_counter()
        timings["time/ppo"] = t3 - t2

        rates = outcome_rates(window)
        batch_rates = outcome_rates(episodes["outcome"].tolist())
        metrics.update(staleness(data, run.iteration - 1))
        metrics.update({
            "train/frames": run.frames, "train/iteration": run.iteration, "train/episodes": len(episodes["outcome"]),
            "train/trained_frames": data.batch_size.numel(),
            "train/unstable_episodes": int(episodes["unstable"].sum()),  # diverged physics, ended as ties
            **{f"train/{k}": rates[k] for k in ("win_rate", "tie_rate", "loss_rate", "non_loss_rate")},
            **{f"train/batch_{k}": batch_rates[k] for k in ("win_rate", "tie_rate", "loss_rate", "non_loss_rate")},
            "train/episode_length": episodes["length"].mean().item() if len(episodes["length"]) else math.nan,
            "train/episode_reward": episodes["reward"].mean().item() if len(episodes["reward"]) else math.nan,
            "train/step_reward": step_reward,
            "train/action_std": policy_net.log_std.exp().mean().item(), "train/lr": lr,
            "victim/deterministic": float(cfg.victim.deterministic), "victim/masked": float(cfg.victim.masked),
            **timings, "time/iteration": t3 - t_collect, "time/fps": batch.numel() / (t3 - t_collect),
        })
        sink.log(metrics, step=run.frames)
        if run.iteration % cfg.experiment.checkpoint_every == 0 or run.frames >= total_frames:
            save_checkpoint(ckpt_path, run.state_dict())
        bar.set_postfix(win=f"{rates['win_rate']:.2f}", non_loss=f"{rates['non_loss_rate']:.2f}", refresh=False)
        bar.update(batch.numel())  # after the postfix: the bar shows this batch's rates, not the last one's
        stopped_after += 1
        if cfg.experiment.stop_after is not None and stopped_after >= cfg.experiment.stop_after \
                and run.frames < total_frames:
            save_checkpoint(ckpt_path, run.state_dict())
            stopped = True
            break
        t_collect = time.perf_counter()
    bar.close()
    collector.shutdown()
    frames = run.frames
    final = {**outcome_rates(window, with_ci=True), "frames": frames, "iterations": run.iteration, "stopped": stopped}
    if stopped:
        say(f"[{run_name(cfg)}] stopped after {stopped_after} iterations (experiment.stop_after) at {frames} of "
            f"{total_frames} frames; continue with resume=true. Rates so far over the last {format_rates(final)}")
    else:
        say(f"[{run_name(cfg)}] final rates over the last {format_rates(final)}  ({frames} frames)")
    return final
