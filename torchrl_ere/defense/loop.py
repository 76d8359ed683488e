"""Victim retraining: PPO on the zoo victim (from its published weights) against a fixed adversary.

The roles of :mod:`torchrl_ere.training.loop` swap: the learner is the zoo victim on its own side,
the adversary checkpoint is embedded in the env (with, in ``dual`` mode, the victim's zoo opponent
drawn per episode). One iteration per collected batch:

1. collect ``frames_per_batch`` frames of all games (LSTM states carried in the tensordict);
2. log the adversary's win / tie / loss / non-loss rates over its finished episodes;
3. scale rewards, values one step per frame from the stored states, GAE;
4. ClipPPOLoss on whole-game sequences in recurrent mode (LSTM victims) or on frames (MLP victims);
5. every ``evaluation.every`` iterations, play the victim against its original zoo opponent; checkpoint.

The run's frame (counters, resume, checkpoint cadence, stop, metric rows, summary lines) is
:class:`~torchrl_ere.training.harness.RunLoop`, shared with training.
"""

from __future__ import annotations

import dataclasses
import functools
import json
from pathlib import Path
from typing import Any

import torch
from torchrl.collectors import Collector
from torchrl.envs import Compose, InitTracker, ParallelEnv, RewardSum, StepCounter, TransformedEnv
from torchrl.objectives.value import GAE

from torchrl_ere.cli import write_atomically
from torchrl_ere.defense.config import RetrainConfig, to_retrain_config
from torchrl_ere.defense.learner import Learner, zoo_learner
from torchrl_ere.defense.opponents import CHOICE_KEY, OpponentMix, RetrainEnv
from torchrl_ere.defense.recurrent import bootstrap_values, sequences
from torchrl_ere.training.builders import make_logger, make_objective, resolve_device
from torchrl_ere.training.config import TrainConfig, victim_label
from torchrl_ere.training.evaluation import play
from torchrl_ere.training.metrics import format_rates, outcome_rates, rate_metrics
from torchrl_ere.training.normalization import ReturnNormalizer
from torchrl_ere.training.harness import (RunLoop, episode_metrics, finished_episodes, ppo_update, run_logging, say,
                                          seed_everything, workers_ignore_stop_signals)
from torchrl_ere.victims.adversary import RETRAINED_VICTIM_KIND
from torchrl_ere.victims.players import make_player

META_NAME = "retrain.json"


def retrain_name(cfg: RetrainConfig, adv: TrainConfig) -> str:
    label = Path(cfg.adversary).parent.name if Path(cfg.adversary).is_file() else Path(cfg.adversary).name
    return (f"{adv.env.name}__retrain-{cfg.opponents.name}__{victim_label(cfg.victim_spec(adv))}__vs-{label}"
            f"__seed{cfg.seed}")


def opponents(cfg: RetrainConfig, adv: TrainConfig, specs: list[str], probs: list[float], seed: int) -> OpponentMix:
    """The players of ``specs`` on the adversary's side, drawn per episode with ``probs``."""
    game, side = adv.env.name, adv.env.sides()[0]
    players = [make_player(spec, game, side, deterministic=cfg.adversary_deterministic and spec == cfg.adversary,
                           zoo_dir=cfg.zoo_dir, seed=seed + i) for i, spec in enumerate(specs)]
    return OpponentMix(players, probs, seed=seed)


def opponent_specs(cfg: RetrainConfig) -> list[str]:
    """Player 0 is the adversary; in dual mode player 1 is the victim's zoo opponent."""
    return [cfg.adversary] if cfg.opponents.name == "single" else [cfg.adversary, cfg.zoo_opponent]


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
class RetrainingState:
    """What a retraining checkpoint holds beside the run's counters: the victim's networks (as a player
    reads them), its optimiser, the reward scaling, the lowest full-window adversary rates so far."""

    learner: Learner
    optimizer: torch.optim.Optimizer
    reward_norm: ReturnNormalizer | None
    game: str
    agent: int
    version: int
    lowest: dict = dataclasses.field(default_factory=dict)

    def state_dict(self) -> dict[str, Any]:
        return {
            "lowest": dict(self.lowest),
            "policy_config": {"kind": f"{RETRAINED_VICTIM_KIND}_{self.learner.kind}", "game": self.game, "agent": self.agent,
                              "zoo_version": self.version},
            "policy_state_dict": self.learner.networks().state_dict(), "obs_norm_state": {},
            "optimizer_state_dict": self.optimizer.state_dict(),
            "reward_norm_state": None if self.reward_norm is None else self.reward_norm.state_dict()}

    def load_state_dict(self, state: dict[str, Any]) -> None:
        self.learner.networks().load_state_dict(state["policy_state_dict"])
        self.optimizer.load_state_dict(state["optimizer_state_dict"])
        if self.reward_norm is not None:
            self.reward_norm.load_state_dict(state["reward_norm_state"])
        self.lowest.update(state["lowest"])


def final_rates(loop: RunLoop, lowest: dict[str, float], final_eval: dict[str, float]) -> tuple[dict[str, Any], str]:
    """The run's result (the adversary's rates, the lowest full-window ones, the last zoo evaluation) and its
    summary line."""
    final = {**loop.result(), **final_eval}
    # The window never filled: the lowest full-window rate is not defined; report the last rates instead.
    filled = bool(lowest)
    lowest = lowest or {"win_rate": final["win_rate"], "win_rate_frames": loop.frames,
                        "non_loss_rate": final["non_loss_rate"], "non_loss_rate_frames": loop.frames}
    final.update({f"lowest_{k}": v for k, v in lowest.items()})
    if len(loop.window) == 0:
        summary = "no adversary episodes finished yet"
    else:
        summary = (f"adversary rates over the last {format_rates(final)}; lowest adversary win rate "
                   f"{lowest['win_rate']:.3f} (at {lowest['win_rate_frames']} frames), lowest non-loss "
                   f"{lowest['non_loss_rate']:.3f}{'' if filled else ' (window never filled: last rates)'}")
    if final_eval:
        summary += (f"; victim vs {loop.cfg.zoo_opponent}: win {final_eval['eval_zoo/victim_win_rate']:.3f} "
                    f"non-loss {final_eval['eval_zoo/victim_non_loss_rate']:.3f} "
                    f"({int(final_eval['eval_zoo/episodes'])} episodes)")
    return final, summary


def retrain(cfg: Any, run_dir: str | Path) -> dict[str, Any]:
    """Retrain the victim as configured; returns the adversary's final rates and the lowest during retraining."""
    if not isinstance(cfg, RetrainConfig):
        cfg = to_retrain_config(cfg)
    with run_logging(run_dir, cfg.experiment.threads):
        return _retrain(cfg, Path(run_dir))


def _retrain(cfg: RetrainConfig, run_dir: Path) -> dict[str, Any]:
    seed_everything(cfg.seed)
    device = resolve_device(cfg.device)
    adv = cfg.adversary_config()
    adversary_side, victim_side = adv.env.sides()
    victim = cfg.victim_spec(adv)
    version = victim.version

    name = retrain_name(cfg, adv)
    logger = make_logger(cfg, run_dir, name)
    learner = zoo_learner(adv.env.name, victim_side, version, cfg.zoo_dir)
    learner.actor.to(device), learner.critic.to(device)
    with workers_ignore_stop_signals():  # its processes (ParallelEnv): this one stops them
        env = make_retrain_env(cfg, adv, learner, seed=cfg.seed, specs=opponent_specs(cfg), probs=cfg.opponents.probs)
    length = cfg.sequence_length or cfg.experiment.frames_per_game
    objective, optimizer = make_objective(cfg, learner.actor, learner.critic, env)  # objective=ppo: its loss
    gae = GAE(gamma=cfg.ppo.gamma, lmbda=cfg.ppo.gae_lambda, value_network=None, average_gae=False, vectorized=True)
    reward_norm = ReturnNormalizer(cfg.ppo.gamma, clip=cfg.ppo.clip_reward) if cfg.ppo.norm_reward else None
    state = RetrainingState(learner, optimizer, reward_norm, adv.env.name, victim_side, version)
    loop = RunLoop(cfg, run_dir, name, state, logger, command="torchrl_ere.retrain")
    if loop.resume():
        env.set_seed(cfg.seed + loop.frames)
    else:
        meta = {"game": adv.env.name, "victim": str(victim), "victim_agent": victim_side, "victim_kind": learner.kind,
                "adversary": str(cfg.adversary), "adversary_agent": adversary_side, "mode": cfg.opponents.name,
                "adversary_prob": cfg.opponents.probs[0], "zoo_opponent": cfg.zoo_opponent, "seed": cfg.seed, "name": name}
        write_atomically(run_dir / META_NAME, (json.dumps(meta, indent=1) + "\n").encode())
    say(f"[{name}] retraining {adv.env.name} zoo victim {victim} (agent {victim_side}, {learner.kind.upper()}"
        f"{', recurrent PPO on ' + str(length) + '-frame sequences' if learner.recurrent else ''}) against adversary "
        f"{cfg.adversary} (agent {adversary_side}), opponents {cfg.opponents.name}"
        + (f" (adversary in {cfg.opponents.adversary_prob:.0%} of episodes, else {cfg.zoo_opponent})"
           if cfg.opponents.name == "dual" else "")
        + f", {loop.total_frames} frames, run dir {run_dir}")
    if loop.nothing_left():
        env.close()
        return final_rates(loop, state.lowest, {})[0]

    def evaluation() -> dict[str, float]:
        rates = evaluate_against_zoo(cfg, adv, learner, seed=cfg.seed + 1_000_003)
        return {"eval_zoo/episodes": rates["episodes"], **rate_metrics("eval_zoo/victim_", rates)}

    final_eval: dict[str, float] = {}
    if loop.iteration == 0 and cfg.evaluation.every:
        final_eval = evaluation()
        loop.sink.log({"train/frames": 0, "train/iteration": 0, **final_eval}, step=0)
    with workers_ignore_stop_signals():  # the env's processes may start at the collector's first reset
        collector = Collector(env, learner.policy(), frames_per_batch=cfg.experiment.batch_size,
                              total_frames=loop.remaining, env_device="cpu", policy_device=device,
                              storing_device=device, split_trajs=False, auto_register_policy_transforms=False)
    with loop.collecting(collector):  # stop signals; the collector shut down however it ends
        for batch in loop.batches(collector):
            # 1. Collect (LSTM states carried in the batch); 2. the adversary's outcomes against this victim.
            loop.lap("collect")
            data = batch.reshape(-1, cfg.experiment.frames_per_game)  # [games, T] whatever the worker layout
            episodes = finished_episodes(data, opponent=CHOICE_KEY)
            against = episodes["opponent"] == 0
            adversary_outcomes = (-episodes["outcome"][against]).tolist()
            loop.window.extend(adversary_outcomes)
            rates = outcome_rates(loop.window)
            for key in ("win_rate", "non_loss_rate"):  # over full windows only: a few episodes say little
                if len(loop.window) == loop.window.maxlen and (key not in state.lowest or rates[key] < state.lowest[key]):
                    state.lowest[key], state.lowest[f"{key}_frames"] = rates[key], loop.frames
            step_reward = data["next", "reward"].mean().item()

            # 3. Scale the rewards; values of every frame from the stored LSTM states; GAE.
            if reward_norm is not None:
                data.set(("next", "reward"), reward_norm(data["next", "reward"], data["next", "done"]))
            bootstrap_values(data, learner.critic)
            with torch.no_grad():
                gae(data)
            loop.lap("gae")

            # 4. Buffer and loss: whole-game sequences in recurrent mode (LSTM victims), else frames.
            lr = loop.set_learning_rate(optimizer)
            if learner.recurrent:
                metrics = ppo_update(sequences(data, length, state_keys=learner.state_keys), objective.loss, optimizer,
                                     cfg, device, recurrent=True)
            else:
                metrics = ppo_update(data, objective.loss, optimizer, cfg, device)
            loop.lap("ppo")

            # 5. Log; evaluate against the zoo opponent every evaluation.every iterations and at the end.
            metrics.update({
                **episode_metrics(episodes), "adversary/episodes": len(adversary_outcomes),
                **rate_metrics("adversary/", rates), **rate_metrics("adversary/batch_", outcome_rates(adversary_outcomes)),
                "train/step_reward": step_reward, "adversary/window_episodes": len(loop.window),
                "train/action_std": batch["scale"].mean().item(), "train/lr": lr})
            if cfg.opponents.name == "dual":
                zoo_rates = outcome_rates(episodes["outcome"][~against].tolist())
                metrics.update({"zoo/episodes": zoo_rates["episodes"], **rate_metrics("zoo/victim_", zoo_rates)})
            if cfg.evaluation.every and (loop.iteration % cfg.evaluation.every == 0 or loop.last):
                final_eval = evaluation()
                metrics.update(final_eval)
            loop.end_iteration(metrics, adv_win=rates["win_rate"], adv_non_loss=rates["non_loss_rate"])
    if not env.is_closed:
        env.close()
    final, summary = final_rates(loop, state.lowest, final_eval)
    loop.finish(summary, f"So far: {summary}")
    return final
