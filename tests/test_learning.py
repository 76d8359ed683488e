"""The loop learns, and ERE revises in the right direction, on real (short) runs.

Learning: SumoHumans adversary vs the lifeless ``zero`` victim with Gleave et al.'s AutoContact rule
(whoever falls first loses), dense reward, plain PPO: the easiest task the games offer, where the
adversary must learn to stay up (``benchmarks/bench_learning.py``: win rate ~0.22 -> 0.58-0.75 in
204,800 frames, every seed). The games of a batched env reset together, so the per-step reward drifts with
the episode phase even for a fixed policy; the reference is therefore the *same seeded run with the
optimiser step disabled* (a frozen policy on the same schedule), not the first batch.
"""

from __future__ import annotations

import math
from pathlib import Path

import pytest
import torch
from hydra import compose, initialize_config_dir

from torchrl_ere import CONFIG_DIR
from torchrl_ere.training import train
from torchrl_ere.training.config import register_configs, to_train_config
from torchrl_ere.training.metrics import read_metrics

pytestmark = pytest.mark.slow

# 8 batches of 16 games x 128 steps; a higher lr and more epochs than the paper's so that 7 updates show.
LEARN = ["env=SumoHumans", "env.autocontact=true", "victim=zero", "env.reward=dense", "revision=none",
         "experiment=smoke", "experiment.total_frames=16384", "experiment.frames_per_batch=2048",
         "experiment.games_per_worker=16", "experiment.threads_per_worker=1", "experiment.checkpoint_every=1000",
         "ppo.lr=0.003", "ppo.epochs=10"]
LAST = 3
"""Batches averaged at the end of the run."""
MARGIN = 0.025
"""Per-step dense reward that training must add over the frozen policy (last 3 of 8 batches).

Measured on this config: trained - frozen = +0.046 (seed 0), +0.043 (seed 1), +0.055 (seed 2), with
the frozen policy at -0.101 / -0.089 / -0.104; single batches scatter by about +-0.03. The run is
deterministic, so seed 0 is asserted. Mutations measured on seed 0: policy-gradient sign flipped
(``loss_objective`` negated) +0.008, optimizer.step() skipped 0 (the frozen run itself): both fail."""


def config(*overrides: str):
    register_configs()
    with initialize_config_dir(config_dir=str(CONFIG_DIR), version_base="1.3"):
        return to_train_config(compose("config", overrides=list(overrides)))


def late_step_reward(run_dir: Path) -> float:
    rows = read_metrics(run_dir / "metrics.jsonl")
    return sum(r["train/step_reward"] for r in rows[-LAST:]) / LAST


def learning_gain(tmp_path: Path, seed: int, monkeypatch) -> tuple[float, float]:
    """(trained, frozen) mean per-step env reward over the last batches of one seeded run."""
    train(config(*LEARN, f"seed={seed}"), tmp_path / "trained")
    with monkeypatch.context() as m:
        m.setattr(torch.optim.Adam, "step", lambda self, *a, **k: None)
        train(config(*LEARN, f"seed={seed}"), tmp_path / "frozen")
    return late_step_reward(tmp_path / "trained"), late_step_reward(tmp_path / "frozen")


def test_ppo_earns_more_dense_reward_than_the_frozen_policy(tmp_path, monkeypatch):
    trained, frozen = learning_gain(tmp_path, seed=0, monkeypatch=monkeypatch)
    print(f"per-step dense reward over the last {LAST} batches: trained {trained:.4f}, frozen {frozen:.4f}")
    assert math.isfinite(trained) and math.isfinite(frozen)
    assert trained - frozen > MARGIN, f"trained {trained:.4f} vs frozen {frozen:.4f} per step"


# SumoHumans with autocontact: the lifeless victim and the untrained adversary both fall within about
# 60 steps, and whoever falls first loses, so one short run has won and lost episodes. Sparse reward
# (the paper's): won and lost returns are far apart, so the memory's feedback has both signs.
REVISE = ["env=SumoHumans", "env.autocontact=true", "victim=zero", "revision=ere", "experiment=smoke",
          "experiment.total_frames=2048", "experiment.frames_per_batch=1024", "experiment.games_per_worker=16",
          "experiment.threads_per_worker=1", "experiment.checkpoint_every=1000", "memory.hidden=32", "memory.mlp=32"]


def test_ere_revises_won_episodes_up_and_lost_episodes_down_in_a_real_run(tmp_path):
    train(config(*REVISE), tmp_path)
    rows = [r for r in read_metrics(tmp_path / "metrics.jsonl") if r["ere/episodes"]]
    assert rows
    for r in rows:
        if r["ere/win_revised_steps"]:
            assert r["ere/win_delta_min"] > 0 and r["ere/win_change_min"] > 0, r
        if r["ere/loss_revised_steps"]:
            assert r["ere/loss_delta_max"] < 0 and r["ere/loss_change_max"] < 0, r
        assert r["ere/eps_residual_max"] < 1e-5, r  # change = eps * delta (float32 rewards)
        assert r["ere/unrevised_change_absmax"] == 0.0, r
    total = {k: sum(r[k] for r in rows) for k in ("ere/win_steps", "ere/loss_steps", "ere/tie_steps",
                                                  "ere/win_revised_steps", "ere/loss_revised_steps",
                                                  "ere/tie_revised_steps")}
    assert total["ere/win_revised_steps"] > 0 and total["ere/loss_revised_steps"] > 0, total
    # Ties are never revised. Tied episodes are rare here (both fall on one step): seed 0 had 55 tie steps
    # before the games' 2026-12 changes and has none since (neither have seeds 1, 2), so this can be vacuous.
    assert total["ere/tie_revised_steps"] == 0, total
