"""Resume from the run folder: the checkpoint's config is the truth; tuning overrides are recorded, others refused."""

from __future__ import annotations

import dataclasses
import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

from torchrl_ere.training.checkpoint import load_checkpoint, save_checkpoint
from torchrl_ere.training.config import ExperimentConfig, TrainConfig
from torchrl_ere.training.metrics import read_metrics
from torchrl_ere.training.resume import record_resume, requested_values, resumable, resume_config
from torchrl_ere.victims.config import VictimConfig

REPO = Path(__file__).resolve().parents[1]


@pytest.fixture
def run_dir(tmp_path) -> Path:
    """A run folder whose checkpoint was written by a run with non-default settings (no weights needed)."""
    cfg = TrainConfig(victim=VictimConfig(spec="zero"), seed=3,
                      experiment=ExperimentConfig(total_frames=2000, frames_per_batch=1000, stop_after=1))
    save_checkpoint(tmp_path / "checkpoint.pt", {"config": dataclasses.asdict(cfg), "frames": 1000, "iteration": 1,
                                                 "policy_state_dict": {}, "policy_config": {}, "obs_norm_state": {}})
    return tmp_path


def test_resume_keeps_the_runs_config_and_records_tuning(run_dir):
    cfg, changes, state = resume_config(run_dir, {"resume": True, "experiment.total_frames": 4000,
                                                  "logger.backend": "jsonl", "seed": 3})
    assert cfg.seed == 3 and cfg.victim.spec == "zero" and cfg.resume and cfg.experiment.total_frames == 4000
    assert cfg.experiment.stop_after is None  # one process's planned stop is not carried into the resume
    assert changes == {"experiment.total_frames": (2000, 4000)}
    record_resume(run_dir, state, changes, ["resume=true", "experiment.total_frames=4000"])
    row = json.loads((run_dir / "resumes.jsonl").read_text())
    assert row["frames"] == 1000 and row["changes"] == {"experiment.total_frames": [2000, 4000]}


def test_resume_refuses_overrides_that_change_what_is_trained(run_dir):
    with pytest.raises(ValueError) as err:
        resume_config(run_dir, {"seed": 4, "victim.spec": "zoo:1", "experiment.frames_per_batch": 1000,
                                "experiment.games_per_worker": 8, "ppo.hidden": [32]})
    message = str(err.value)
    assert "seed (run: 3, override: 4)" in message and "victim.spec (run: 'zero', override: 'zoo:1')" in message
    assert "experiment.games_per_worker (run: 32, override: 8)" in message and "ppo.hidden" in message
    assert "frames_per_batch" not in message  # the same value is no contradiction
    assert not resumable("memory.hidden") and resumable("logger.project") and resumable("device")


def test_requested_values_cover_whole_groups():
    composed = {"seed": 1, "victim": {"spec": "zoo:1", "masked": False}, "env": {"name": "SumoAnts"}}
    assert requested_values(composed, ["victim=zoo", "seed=1", "hydra.run.dir=x"]) == {
        "seed": 1, "victim.spec": "zoo:1", "victim.masked": False}


def train_command(*args: str, cwd: Path) -> subprocess.CompletedProcess:
    env = {**os.environ, "PYTHONPATH": str(REPO), "MUJOCO_GL": "egl", "PYTHONWARNINGS": "ignore"}
    return subprocess.run([sys.executable, "-m", "torchrl_ere.train", *args], cwd=cwd, env=env, capture_output=True,
                          text=True, timeout=300)


@pytest.mark.slow
def test_resume_command_needs_nothing_but_the_run_folder(tmp_path):
    run = tmp_path / "run"
    first = train_command("experiment=smoke", "revision=none", "env.reward=dense", "victim=zero", "seed=3",
                          "experiment.stop_after=1", f"hydra.run.dir={run}", cwd=tmp_path)
    assert first.returncode == 0, first.stderr[-3000:]
    assert load_checkpoint(run)["frames"] == 1000
    original = (run / ".hydra" / "config.yaml").read_text()

    refused = train_command("resume=true", f"hydra.run.dir={run}", "seed=4", "env=KickAndDefend", cwd=tmp_path)
    assert refused.returncode == 2 and len(refused.stderr.strip().splitlines()) == 1, refused.stderr[-3000:]
    assert "seed (run: 3, override: 4)" in refused.stderr
    assert "env.name (run: 'SumoAnts', override: 'KickAndDefend')" in refused.stderr

    resumed = train_command("resume=true", f"hydra.run.dir={run}", cwd=tmp_path)
    assert resumed.returncode == 0, resumed.stderr[-3000:]
    assert "final rates over the last" in resumed.stdout.splitlines()[-1]
    state = load_checkpoint(run)
    assert state["frames"] == 2000 and state["iteration"] == 2
    saved = state["config"]
    assert (saved["seed"], saved["env"]["reward"], saved["victim"]["spec"], saved["revision"]["mode"]) == \
        (3, "dense", "zero", "none")
    assert [r["train/iteration"] for r in read_metrics(run / "metrics.jsonl")] == [1.0, 2.0]
    assert (run / ".hydra" / "config.yaml").read_text() == original
    assert len((run / "resumes.jsonl").read_text().splitlines()) == 1
