"""Evaluate a trained adversary: N episodes against its victim (or any player), rates with 95% CIs.

Episodes are played by ``workers x games`` games at once; game ``i`` contributes its first ``m_i``
finished episodes (the quotas sum to N), so short episodes are not over-represented.
:func:`memory_check` plays fresh episodes of an ERE checkpoint to measure its memory on them.
"""

from __future__ import annotations

import dataclasses
from pathlib import Path
from typing import Any

import torch
from omegaconf import OmegaConf
from omegaconf.errors import OmegaConfBaseException
from torchrl.collectors import Collector

from torchrl_ere.cli import one_line
from torchrl_ere.ere.diagnostics import memory_accuracy
from torchrl_ere.ere.episodes import EpisodeAssembler
from torchrl_ere.training.builders import adversary_env, make_env
from torchrl_ere.training.checkpoint import CheckpointError, load_checkpoint
from torchrl_ere.training.config import TrainConfig
from torchrl_ere.training.metrics import outcome_rates
from torchrl_ere.training.resume import upgraded
from torchrl_ere.victims.adversary import load_adversary_policy, read_adversary
from torchrl_ere.victims.players import parse_player_spec


def config_of(checkpoint: str | Path) -> TrainConfig:
    """The training config stored in an adversary's checkpoint, as dataclasses."""
    state = read_adversary(checkpoint)
    if "config" not in state:
        raise CheckpointError(f"checkpoint {checkpoint} has no training config")
    try:
        return OmegaConf.to_object(OmegaConf.merge(OmegaConf.structured(TrainConfig), upgraded(state["config"])))
    except OmegaConfBaseException as err:  # not a training config of this release
        raise CheckpointError(f"checkpoint {checkpoint} holds no training config of this torchrl_ere: "
                              f"{one_line(err)}") from None


def quotas(episodes: int, games: int) -> torch.Tensor:
    """Episodes per game, as even as possible, summing to ``episodes``."""
    base = torch.full((games,), episodes // games, dtype=torch.long)
    base[: episodes % games] += 1
    return base


@torch.no_grad()
def play(env, policy, episodes: int) -> tuple[list[int], list[int]]:
    """Outcomes and lengths of ``episodes`` episodes of ``policy`` in ``env`` (closed afterwards).

    Game ``i`` of the env's ``[games]`` (or ``[workers, games]``) batch contributes its first ``m_i``
    finished episodes, the quotas summing to ``episodes``.
    """
    num_envs = env.batch_size.numel()
    want = quotas(episodes, num_envs)
    outcomes: list[list[int]] = [[] for _ in range(num_envs)]
    lengths: list[list[int]] = [[] for _ in range(num_envs)]
    steps = torch.zeros(num_envs, dtype=torch.long)
    collector = Collector(env, policy, frames_per_batch=num_envs * 500, total_frames=-1, split_trajs=False,
                          auto_register_policy_transforms=False)
    for batch in collector:  # [games, T] or [workers, games, T]
        done = batch["next", "done"].reshape(num_envs, -1)
        outcome = batch["next", "outcome"].reshape(num_envs, -1)
        for i in range(num_envs):  # per sub-env bookkeeping, once per batch
            ends = done[i].nonzero().squeeze(-1)
            prev = -1
            for t in ends.tolist():
                lengths[i].append(int(steps[i]) + t - prev)
                steps[i] = 0
                prev = t
                outcomes[i].append(int(outcome[i, t]))
            steps[i] += done.shape[1] - 1 - prev
        if all(len(o) >= int(w) for o, w in zip(outcomes, want)):
            break
    collector.shutdown()
    if not env.is_closed:
        env.close()
    chosen = [o for os_, w in zip(outcomes, want) for o in os_[: int(w)]]
    played = [length for ls, w in zip(lengths, want) for length in ls[: int(w)]]
    return chosen, played


@torch.no_grad()
def evaluate(checkpoint: str | Path, *, episodes: int = 100, deterministic: bool = False, opponent: str | None = None,
             victim_deterministic: bool | None = None, games: int = 16, workers: int = 1, seed: int = 0,
             video: str | None = None, video_episodes: int = 2, victim_masked: bool | None = None,
             mask_relxy: str | None = None) -> dict[str, Any]:
    """Play ``episodes`` episodes of the checkpoint's adversary; returns rates with Wilson 95% CIs.

    ``victim_masked`` / ``mask_relxy`` override the training run's victim masking (None: as trained).
    """
    if episodes < 1:
        raise ValueError(f"episodes must be >= 1, got {episodes}")
    games = max(1, min(games, -(-episodes // workers)))
    cfg = config_of(checkpoint)
    victim = {k: v for k, v in (("masked", victim_masked), ("mask_relxy", mask_relxy)) if v is not None}
    cfg = dataclasses.replace(cfg, victim=dataclasses.replace(cfg.victim, **victim)) if victim else cfg
    opponent = opponent or cfg.victim.spec
    opponent_spec = parse_player_spec(opponent)
    victim_det = cfg.victim.deterministic if victim_deterministic is None else victim_deterministic
    player = load_adversary_policy(checkpoint, deterministic=deterministic, seed=seed)
    env = make_env(cfg, seed=seed, workers=workers, games_per_worker=games, victim_spec=opponent_spec,
                   deterministic_victim=victim_det)
    chosen, played = play(env, player, episodes)
    result: dict[str, Any] = outcome_rates(chosen, with_ci=True)
    adversary, victim_agent = cfg.env.sides()
    result.update(game=cfg.env.name, checkpoint=str(checkpoint), adversary_agent=adversary, opponent=opponent,
                  opponent_deterministic=victim_det, opponent_masked=cfg.victim.masked,
                  opponent_mask_relxy=cfg.victim.mask_relxy if cfg.victim.masked else None,
                  adversary_deterministic=deterministic, seed=seed,
                  mean_length=sum(played) / len(played))
    if video:
        from torchrl_ere.games.video import write_match_video

        single = adversary_env(cfg.env, cfg.victim, seed, victim_spec=opponent_spec, deterministic_victim=victim_det)
        result["video"] = write_match_video(video, single, adversary=player, episodes=video_episodes, seed=seed)
    return result


@torch.no_grad()
def memory_check(checkpoint: str | Path, *, episodes: int = 200, games: int = 16, seed: int = 1) -> dict[str, Any]:
    """The checkpoint's episodic memory on at least ``episodes`` fresh episodes of its own adversary
    (stochastic) against its victim: :func:`~torchrl_ere.ere.diagnostics.memory_accuracy`'s held-out and
    in-sample measures, plus where they came from.

    Every episode that finishes by the collected batch in which the count reaches ``episodes`` is scored
    (each game's unfinished last one is not: a slight lean to short episodes). The games are seeded from
    ``seed``, away from the training run's streams (seeded from its frame counts).
    """
    if episodes < 1:
        raise ValueError(f"episodes must be >= 1, got {episodes}")
    cfg = config_of(checkpoint)
    if not cfg.revision.learns_memory:
        raise ValueError(f"checkpoint {checkpoint} was trained with revision mode {cfg.revision.mode!r}: "
                         "it has no learnt episodic memory to check")
    state = load_checkpoint(checkpoint)
    pc = state["policy_config"]
    revision = cfg.revision.make(pc["obs_dim"], cfg.memory, seed=cfg.seed, action_dim=pc["action_dim"])
    revision.load_state_dict(state["revision_state"])
    player = load_adversary_policy(checkpoint, deterministic=False, seed=seed)
    env = make_env(cfg, seed=seed, workers=1, games_per_worker=games, victim_spec=parse_player_spec(cfg.victim.spec),
                   deterministic_victim=cfg.victim.deterministic)
    collector = Collector(env, player, frames_per_batch=games * 200, total_frames=-1, split_trajs=False,
                          auto_register_policy_transforms=False)
    assembler = EpisodeAssembler(traj_key=revision.assembler.traj_key, done_key=revision.assembler.done_key)
    finished, count = [], 0
    for batch in collector:
        finished.append(assembler(batch))
        count += int(finished[-1].get(revision.done_key).sum())
        if count >= episodes:
            break
    collector.shutdown()
    if not env.is_closed:
        env.close()
    result: dict[str, Any] = memory_accuracy(revision, torch.cat(finished))
    result.update(game=cfg.env.name, checkpoint=str(checkpoint), frames=state.get("frames"), opponent=cfg.victim.spec,
                  opponent_deterministic=cfg.victim.deterministic, seed=seed, games=games)
    return result
