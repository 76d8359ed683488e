"""Victim retraining: PPO on the zoo victim (from its published weights) against a fixed adversary.

The roles of :mod:`torchrl_ere.training.loop` swap: the learner is the zoo victim on its own side,
the adversary checkpoint is embedded in the env (with, in ``dual`` mode, the victim's zoo opponent
drawn per episode). One iteration per collected batch:

1. collect ``frames_per_batch`` frames of all games (LSTM states carried in the tensordict);
2. log the adversary's win / tie / loss / non-loss rates over its finished episodes;
3. scale rewards, values one step per frame from the stored states, GAE;
4. ClipPPOLoss on whole-game sequences in recurrent mode (LSTM victims) or on frames (MLP victims);
5. every ``evaluation.every`` iterations, play the victim against its original zoo opponent; checkpoint.
"""

from __future__ import annotations

import dataclasses
import functools
import json
import logging
import math
import os
import time
from collections import deque
from pathlib import Path
from typing import Any

import torch
from tensordict import TensorDictBase
from torchrl.collectors import Collector
from torchrl.envs import Compose, InitTracker, ParallelEnv, RewardSum, StepCounter, TransformedEnv
from torchrl.objectives.value import GAE
from tqdm.auto import tqdm

from torchrl_ere.defense.config import RetrainConfig, to_retrain_config
from torchrl_ere.defense.learner import Learner, zoo_learner
from torchrl_ere.defense.opponents import CHOICE_KEY, OpponentMix, RetrainEnv
from torchrl_ere.defense.recurrent import bootstrap_values, sequences
from torchrl_ere.training.builders import make_logger, make_objective, resolve_device
from torchrl_ere.training.checkpoint import CHECKPOINT_NAME, load_checkpoint, rng_state, save_checkpoint, set_rng_state
from torchrl_ere.training.config import TrainConfig, _victim_label
from torchrl_ere.training.evaluation import play
from torchrl_ere.training.loop import ppo_update, run_logging, say, seed_everything
from torchrl_ere.training.metrics import MetricSink, format_rates, outcome_rates
from torchrl_ere.training.normalization import ReturnNormalizer
from torchrl_ere.victims.players import make_player

RATES = ("win_rate", "tie_rate", "loss_rate", "non_loss_rate")
META_NAME = "retrain.json"


def retrain_name(cfg: RetrainConfig, adv: TrainConfig) -> str:
    label = Path(cfg.adversary).parent.name if Path(cfg.adversary).is_file() else Path(cfg.adversary).name
    return (f"{adv.env.name}__retrain-{cfg.mode.name}__{_victim_label(cfg.victim_spec(adv))}__vs-{label}"
            f"__seed{cfg.seed}")


def opponents(cfg: RetrainConfig, adv: TrainConfig, specs: list[str], probs: list[float], seed: int) -> OpponentMix:
    """The players of ``specs`` on the adversary's side, drawn per episode with ``probs``."""
    game, side = adv.env.name, adv.env.sides()[0]
    players = [make_player(spec, game, side, deterministic=cfg.adversary_deterministic and spec == cfg.adversary,
                           zoo_dir=cfg.zoo_dir, seed=seed + i) for i, spec in enumerate(specs)]
    return OpponentMix(players, probs, seed=seed)


def opponent_specs(cfg: RetrainConfig) -> list[str]:
    """Player 0 is the adversary; in dual mode player 1 is the victim's zoo opponent."""
    return [cfg.adversary] if cfg.mode.name == "single" else [cfg.adversary, cfg.zoo_opponent]


def retrain_games(cfg: RetrainConfig, adv: TrainConfig, seed: int, *, num_games: int, threads: int,
                  specs: list[str], probs: list[float]) -> RetrainEnv:
    """``num_games`` games of the victim (the learner's side) against the mix; built inside the worker."""
    kwargs = dict(reward=cfg.reward, **adv.env.options)
    if cfg.reward == "anneal":
        kwargs["anneal_frames"] = cfg.anneal_frames
    return RetrainEnv(adv.env.name, opponents(cfg, adv, specs, probs, seed), adversary_agent=adv.env.sides()[1],
                      num_games=num_games, threads=threads, seed=seed, **kwargs)


def make_retrain_env(cfg: RetrainConfig, adv: TrainConfig, learner: Learner, *, seed: int, specs: list[str],
                     probs: list[float], workers: int | None = None, games: int | None = None) -> TransformedEnv:
    """The learner's env: ``[games]`` (or ``[workers, games]`` in a ``ParallelEnv``), ``is_init``, zero LSTM
    states at every reset, episode return and length."""
    e = cfg.experiment
    workers = e.num_workers if workers is None else workers
    games = e.worker_games if games is None else games
    maker = functools.partial(retrain_games, cfg, adv, num_games=games, threads=e.threads_per_worker, specs=specs,
                              probs=probs)
    base = maker(seed) if workers == 1 else ParallelEnv(workers, [functools.partial(maker, seed + w * games)
                                                                  for w in range(workers)])
    return TransformedEnv(base, Compose(InitTracker(), *learner.primers(), RewardSum(in_keys=["reward"],
                                        out_keys=["episode_reward"]), StepCounter()))


@torch.no_grad()
def evaluate_against_zoo(cfg: RetrainConfig, adv: TrainConfig, learner: Learner, seed: int) -> dict[str, float]:
    """The current victim (sampling) against its original zoo opponent: the victim's rates."""
    env = make_retrain_env(cfg, adv, learner, seed=seed, specs=[cfg.zoo_opponent], probs=[1.0], workers=1,
                           games=min(cfg.evaluation.games, cfg.evaluation.episodes))
    outcomes, _ = play(env, learner.actor, cfg.evaluation.episodes)
    return outcome_rates(outcomes)


@dataclasses.dataclass
class RetrainRun:
    """Everything a retraining checkpoint holds."""

    cfg: RetrainConfig
    learner: Learner
    optimizer: torch.optim.Optimizer
    reward_norm: ReturnNormalizer | None
    game: str
    agent: int
    version: int
    frames: int = 0
    iteration: int = 0
    window: deque = dataclasses.field(default_factory=deque)
    lowest: dict = dataclasses.field(default_factory=dict)

    def state_dict(self) -> dict[str, Any]:
        return {
            "config": dataclasses.asdict(self.cfg), "frames": self.frames, "iteration": self.iteration,
            "window": list(self.window), "lowest": dict(self.lowest),
            "policy_config": {"kind": f"retrained_zoo_{self.learner.kind}", "game": self.game, "agent": self.agent,
                              "zoo_version": self.version},
            "policy_state_dict": self.learner.networks().state_dict(), "obs_norm_state": {},
            "optimizer_state_dict": self.optimizer.state_dict(),
            "reward_norm_state": None if self.reward_norm is None else self.reward_norm.state_dict(),
            "rng": rng_state()}

    def load_state_dict(self, state: dict[str, Any]) -> None:
        self.learner.networks().load_state_dict(state["policy_state_dict"])
        self.optimizer.load_state_dict(state["optimizer_state_dict"])
        if self.reward_norm is not None:
            self.reward_norm.load_state_dict(state["reward_norm_state"])
        self.frames, self.iteration = state["frames"], state["iteration"]
        self.window.extend(state["window"])
        self.lowest.update(state["lowest"])
        set_rng_state(state["rng"])


def finished(batch: TensorDictBase) -> dict[str, torch.Tensor]:
    """Per finished episode: the victim's outcome, the opponent index, length and env return."""
    done = batch["next", "done"].squeeze(-1)
    return {"outcome": batch["next", "outcome"].squeeze(-1)[done], "opponent": batch["next", CHOICE_KEY].squeeze(-1)[done],
            "length": batch["next", "step_count"].squeeze(-1)[done].float(),
            "reward": batch["next", "episode_reward"].squeeze(-1)[done]}


def retrain(cfg: Any, run_dir: str | Path) -> dict[str, Any]:
    """Retrain the victim as configured; returns the adversary's final rates and the lowest during retraining."""
    if not isinstance(cfg, RetrainConfig):
        cfg = to_retrain_config(cfg)
    with run_logging(run_dir, cfg.experiment.threads):
        return _retrain(cfg, Path(run_dir))


def _retrain(cfg: RetrainConfig, run_dir: Path) -> dict[str, Any]:
    logging.getLogger("torchrl").setLevel(logging.WARNING)
    seed_everything(cfg.seed)
    device = resolve_device(cfg.device)
    adv = cfg.adversary_config()
    adversary_side, victim_side = adv.env.sides()
    victim = cfg.victim_spec(adv)
    version = victim.version
    name = retrain_name(cfg, adv)
    batch_size = cfg.experiment.batch_size
    total_frames = math.ceil(cfg.experiment.total_frames / batch_size) * batch_size

    logger = make_logger(cfg, run_dir, name)
    sink = MetricSink(logger, run_dir / "metrics.jsonl")
    learner = zoo_learner(adv.env.name, victim_side, version, cfg.zoo_dir)
    learner.actor.to(device), learner.critic.to(device)
    env = make_retrain_env(cfg, adv, learner, seed=cfg.seed, specs=opponent_specs(cfg), probs=cfg.mode.probs)
    frames_per_game = cfg.experiment.frames_per_game
    length = cfg.sequence_length or frames_per_game
    objective, optimizer = make_objective(cfg, learner.actor, learner.critic, env)  # objective=ppo: its loss
    loss_module = objective.loss
    gae = GAE(gamma=cfg.ppo.gamma, lmbda=cfg.ppo.gae_lambda, value_network=None, average_gae=False, vectorized=True)
    reward_norm = ReturnNormalizer(cfg.ppo.gamma, clip=cfg.ppo.clip_reward) if cfg.ppo.norm_reward else None
    run = RetrainRun(cfg, learner, optimizer, reward_norm, adv.env.name, victim_side, version,
                     window=deque(maxlen=cfg.experiment.window))
    ckpt_path = run_dir / CHECKPOINT_NAME
    if cfg.resume:
        source = Path(cfg.resume_from) if cfg.resume_from else ckpt_path
        run.load_state_dict(load_checkpoint(source))
        dropped = sink.keep_until(run.iteration)
        say(f"[{name}] resuming from {source} at {run.frames} frames (iteration {run.iteration})"
            + (f"; dropped {dropped} metric rows logged after that checkpoint" if dropped else ""))
        env.set_seed(cfg.seed + run.frames)
    else:
        meta = {"game": adv.env.name, "victim": str(victim), "victim_agent": victim_side, "victim_kind": learner.kind,
                "adversary": str(cfg.adversary), "adversary_agent": adversary_side, "mode": cfg.mode.name,
                "adversary_prob": cfg.mode.probs[0], "zoo_opponent": cfg.zoo_opponent, "seed": cfg.seed, "name": name}
        tmp = run_dir / (META_NAME + ".tmp")
        tmp.write_text(json.dumps(meta, indent=1) + "\n")
        os.replace(tmp, run_dir / META_NAME)
    say(f"[{name}] retraining {adv.env.name} zoo victim {victim} (agent {victim_side}, {learner.kind.upper()}"
        f"{', recurrent PPO on ' + str(length) + '-frame sequences' if learner.recurrent else ''}) against adversary "
        f"{cfg.adversary} (agent {adversary_side}), mode {cfg.mode.name}"
        + (f" (adversary in {cfg.mode.adversary_prob:.0%} of episodes, else {cfg.zoo_opponent})"
           if cfg.mode.name == "dual" else "")
        + f", {total_frames} frames, run dir {run_dir}")

    def evaluation(step: int) -> dict[str, float]:
        if cfg.evaluation.every == 0:
            return {}
        rates = evaluate_against_zoo(cfg, adv, learner, seed=cfg.seed + 1_000_003)
        return {"eval_zoo/episodes": rates["episodes"], **{f"eval_zoo/victim_{k}": rates[k] for k in RATES}}

    remaining = total_frames - run.frames
    final_eval: dict[str, float] = {}
    if run.iteration == 0 and remaining > 0 and cfg.evaluation.every:
        final_eval = evaluation(0)
        sink.log({"train/frames": 0, "train/iteration": 0, **final_eval}, step=0)
    collector = None
    if remaining > 0:
        collector = Collector(env, learner.policy(), frames_per_batch=batch_size, total_frames=remaining,
                              env_device="cpu", policy_device=device, storing_device=device, split_trajs=False,
                              auto_register_policy_transforms=False)
    bar = tqdm(total=total_frames, initial=run.frames, unit="frames", disable=not cfg.experiment.progress_bar,
               dynamic_ncols=True)
    stopped_after, stopped = 0, False
    t_collect = time.perf_counter()
    for batch in collector or ():
        t0 = time.perf_counter()
        data = batch.reshape(-1, frames_per_game)  # [games, T] whatever the worker layout
        run.frames += data.numel()
        run.iteration += 1
        episodes = finished(data)
        against = episodes["opponent"] == 0
        adversary_outcomes = (-episodes["outcome"][against]).tolist()
        run.window.extend(adversary_outcomes)
        rates, batch_rates = outcome_rates(run.window), outcome_rates(adversary_outcomes)
        for key in ("win_rate", "non_loss_rate"):  # over full windows only: a few episodes say little
            if len(run.window) == run.window.maxlen and (key not in run.lowest or rates[key] < run.lowest[key]):
                run.lowest[key], run.lowest[f"{key}_frames"] = rates[key], run.frames
        step_reward = data["next", "reward"].mean().item()

        if reward_norm is not None:
            data.set(("next", "reward"), reward_norm(data["next", "reward"], data["next", "done"]))
        bootstrap_values(data, learner.critic)
        with torch.no_grad():
            gae(data)
        t1 = time.perf_counter()
        lr = cfg.objective.learning_rate(cfg.ppo.lr, run.frames - data.numel(), total_frames)
        for group in optimizer.param_groups:
            group["lr"] = lr
        if learner.recurrent:
            metrics = ppo_update(sequences(data, length, state_keys=learner.state_keys), loss_module, optimizer, cfg,
                                 device, recurrent=True)
        else:
            metrics = ppo_update(data, loss_module, optimizer, cfg, device)
        t2 = time.perf_counter()
        zoo_rates = outcome_rates(episodes["outcome"][~against].tolist())
        metrics.update({
            "train/frames": run.frames, "train/iteration": run.iteration, "train/episodes": len(episodes["outcome"]),
            "adversary/episodes": len(adversary_outcomes),
            **{f"adversary/{k}": rates[k] for k in RATES}, **{f"adversary/batch_{k}": batch_rates[k] for k in RATES},
            "train/episode_length": episodes["length"].mean().item() if len(episodes["length"]) else math.nan,
            "train/episode_reward": episodes["reward"].mean().item() if len(episodes["reward"]) else math.nan,
            "train/step_reward": step_reward, "adversary/window_episodes": len(run.window),
            "train/action_std": batch["scale"].mean().item(), "train/lr": lr,
            "time/collect": t0 - t_collect, "time/gae": t1 - t0, "time/ppo": t2 - t1,
        })
        if cfg.mode.name == "dual":
            metrics.update({"zoo/episodes": zoo_rates["episodes"], **{f"zoo/victim_{k}": zoo_rates[k] for k in RATES}})
        last = run.frames >= total_frames
        if cfg.evaluation.every and (run.iteration % cfg.evaluation.every == 0 or last):
            final_eval = evaluation(run.iteration)
            metrics.update(final_eval)
        metrics.update({"time/iteration": time.perf_counter() - t_collect,
                        "time/fps": data.numel() / (time.perf_counter() - t_collect)})
        sink.log(metrics, step=run.frames)
        if run.iteration % cfg.experiment.checkpoint_every == 0 or last:
            save_checkpoint(ckpt_path, run.state_dict())
        bar.update(data.numel())
        bar.set_postfix(adv_win=f"{rates['win_rate']:.2f}", adv_non_loss=f"{rates['non_loss_rate']:.2f}", refresh=False)
        stopped_after += 1
        if cfg.experiment.stop_after is not None and stopped_after >= cfg.experiment.stop_after and not last:
            save_checkpoint(ckpt_path, run.state_dict())
            stopped = True
            break
        t_collect = time.perf_counter()
    bar.close()
    if collector is not None:
        collector.shutdown()
    if not env.is_closed:
        env.close()
    final = {**outcome_rates(run.window, with_ci=True), "frames": run.frames, "iterations": run.iteration,
             "stopped": stopped, **final_eval}
    # The window never filled: the lowest full-window rate is not defined; report the last rates instead.
    lowest = run.lowest or {"win_rate": final["win_rate"], "win_rate_frames": run.frames,
                            "non_loss_rate": final["non_loss_rate"], "non_loss_rate_frames": run.frames}
    final.update({f"lowest_{k}": v for k, v in lowest.items()})
    if len(run.window) == 0:
        summary = "no adversary episodes finished yet"
    else:
        summary = (f"adversary rates over the last {format_rates(final)}; lowest adversary win rate "
                   f"{lowest['win_rate']:.3f} (at {lowest['win_rate_frames']} frames), lowest non-loss "
                   f"{lowest['non_loss_rate']:.3f}{'' if run.lowest else ' (window never filled: last rates)'}")
    if final_eval:
        summary += (f"; victim vs {cfg.zoo_opponent}: win {final_eval['eval_zoo/victim_win_rate']:.3f} "
                    f"non-loss {final_eval['eval_zoo/victim_non_loss_rate']:.3f} "
                    f"({int(final_eval['eval_zoo/episodes'])} episodes)")
    if stopped:
        say(f"[{name}] stopped after {stopped_after} iterations (experiment.stop_after) at {run.frames} of "
            f"{total_frames} frames; continue with resume=true. So far: {summary}")
    elif remaining <= 0:
        say(f"[{name}] nothing left to train: the checkpoint already reached the total frame count")
    else:
        say(f"[{name}] final {summary}  ({run.frames} frames)")
    return final
