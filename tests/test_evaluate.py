"""evaluate: a trained checkpoint plays N episodes in parallel; rates with CIs; it is also a match player."""

from __future__ import annotations

import errno
import json
import os
import subprocess
import sys
from pathlib import Path

import pytest
import torch
from hydra import compose, initialize_config_dir

import torchrl_ere.cli as cli
from torchrl_ere import CONFIG_DIR
from torchrl_ere.training import train
from torchrl_ere.training.config import register_configs, to_train_config
from torchrl_ere.evaluate import EvalConfig, emit, parse
from torchrl_ere.training.evaluation import evaluate, memory_check, quotas

pytestmark = pytest.mark.slow

REPO = Path(__file__).resolve().parents[1]



def smoke_checkpoint(run: Path, method: str) -> Path:
    """One 500-frame iteration of ``method`` against the lifeless victim (no zoo needed)."""
    register_configs()
    with initialize_config_dir(config_dir=str(CONFIG_DIR), version_base="1.3"):
        cfg = compose("config", overrides=["experiment=smoke", "experiment.total_frames=500",
                                           "experiment.frames_per_batch=500", method, "victim=zero"])
    train(to_train_config(cfg), run)
    return run / "checkpoint.pt"


@pytest.fixture(scope="module")
def checkpoint(tmp_path_factory) -> Path:
    return smoke_checkpoint(tmp_path_factory.mktemp("run"), "revision=none")


def test_quotas_split_episodes_evenly():
    assert quotas(7, 3).tolist() == [3, 2, 2] and quotas(4, 2).tolist() == [2, 2]


def test_evaluate_plays_exactly_n_episodes_with_intervals(checkpoint):
    result = evaluate(checkpoint, episodes=3, games=2, seed=1, deterministic=True)
    assert result["episodes"] == 3 and result["opponent"] == "zero" and result["game"] == "SumoAnts"
    assert result["win_rate"] + result["tie_rate"] + result["loss_rate"] == pytest.approx(1.0)
    for name in ("win", "tie", "loss", "non_loss"):
        assert result[f"{name}_ci_low"] <= result[f"{name}_rate"] <= result[f"{name}_ci_high"]
    assert 1 <= result["mean_length"] <= 500
    again = evaluate(checkpoint, episodes=3, games=2, seed=1, deterministic=True)
    assert again == result  # same seed, same episodes


def test_evaluate_command_prints_json_last(checkpoint, tmp_path):
    env = {**os.environ, "PYTHONPATH": str(REPO), "MUJOCO_GL": "egl"}
    out = tmp_path / "new folder" / "result.json"  # made by evaluate, so the result is not lost
    res = subprocess.run([sys.executable, "-m", "torchrl_ere.evaluate", f"checkpoint={checkpoint}", "episodes=2",
                          "games=2", "opponent=random", f"out={out}"], env=env, capture_output=True, text=True,
                         timeout=180)
    assert res.returncode == 0, res.stderr[-3000:]
    result = json.loads(res.stdout.strip().splitlines()[-1])
    assert result["episodes"] == 2 and result["opponent"] == "random" and json.loads(out.read_text()) == result
    bad = subprocess.run([sys.executable, "-m", "torchrl_ere.evaluate", "episodes=2"], env=env, capture_output=True,
                         text=True, timeout=60)
    assert bad.returncode != 0 and "checkpoint=<path> is required" in bad.stderr


def test_checkpoint_is_a_player_for_the_match_command(checkpoint):
    from tensordict import TensorDict

    from torchrl_ere.victims import make_player

    player = make_player(str(checkpoint), "SumoAnts", 1)
    td = player(TensorDict(observation=torch.zeros(137), is_init=torch.ones(1, dtype=torch.bool)))
    assert td["action"].shape == (8,) and torch.isfinite(td["action"]).all()
    with pytest.raises(ValueError, match="agent"):
        make_player(str(checkpoint), "SumoAnts", 0)  # trained as agent 1


@pytest.fixture(scope="module")
def ere_checkpoint(tmp_path_factory) -> Path:
    return smoke_checkpoint(tmp_path_factory.mktemp("ere_run"), "method=ere")


def test_memory_check_scores_fresh_episodes_of_an_ere_checkpoint(ere_checkpoint, checkpoint):
    result = memory_check(ere_checkpoint, episodes=2, games=2)
    m = {k.removeprefix("memory/"): v for k, v in result.items()}
    assert m["episodes"] >= 2 and m["win_episodes"] + m["loss_episodes"] + m["tie_episodes"] == m["episodes"]
    assert m["patterns"] > 0 and "heldout_mse" in m and "insample_mse" in m
    assert result["frames"] == 500 and result["opponent"] == "zero"
    with pytest.raises(ValueError, match="no learnt episodic memory"):
        memory_check(checkpoint, episodes=2, games=2)  # PPO: revision mode none
    with pytest.raises(ValueError, match="memory=true plays"):
        parse([f"checkpoint={ere_checkpoint}", "memory=true", "opponent=random"])


def test_evaluate_prints_its_result_before_a_full_disk_loses_the_file(tmp_path, monkeypatch, capsys):
    def disk_full(fd):
        raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))

    monkeypatch.setattr(cli.os, "fsync", disk_full)
    out = tmp_path / "result.json"
    with pytest.raises(SystemExit) as stop:
        emit(EvalConfig(checkpoint="x.pt", out=str(out)), {"win_rate": 0.5})
    captured = capsys.readouterr()
    assert stop.value.code == 2 and json.loads(captured.out) == {"win_rate": 0.5}
    assert captured.err == (f"torchrl_ere.evaluate: error: no space left on device writing {out}; "
                            "the result is the JSON line above\n")
    assert not out.exists() and not (tmp_path / "result.json.tmp").exists()
