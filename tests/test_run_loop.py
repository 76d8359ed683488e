"""The run framework both loops share (RunLoop): counters, checkpoint cadence, stop_after, resume, kill safety.

A toy state (one tensor bumped once per iteration) and batches of zeros stand in for the learner and
the collector, so each test runs in milliseconds; the loops' own end-to-end runs are in test_train.py,
test_resume.py and test_defense_retrain.py.
"""

from __future__ import annotations

import dataclasses

import pytest
import torch
from tensordict import TensorDict

from torchrl_ere.training.checkpoint import load_checkpoint
from torchrl_ere.training.config import ExperimentConfig, PPOConfig, TrainConfig
from torchrl_ere.training.metrics import read_metrics
from torchrl_ere.training.objectives import ObjectiveConfig
from torchrl_ere.training.run import RunLoop

FRAMES = 4  # per batch; 5 batches make the run


class Counter:
    """A learner state: how many updates it has had."""

    def __init__(self):
        self.updates = torch.zeros(())

    def state_dict(self):
        return {"policy_state_dict": {"updates": self.updates.clone()}, "policy_config": {}, "obs_norm_state": {}}

    def load_state_dict(self, state):
        self.updates = state["policy_state_dict"]["updates"].clone()


def config(**experiment) -> TrainConfig:
    settings = dict(total_frames=5 * FRAMES, frames_per_batch=FRAMES, games_per_worker=FRAMES, checkpoint_every=2,
                    progress_bar=False, window=3) | experiment
    return TrainConfig(experiment=ExperimentConfig(**settings), ppo=PPOConfig(lr=1.0),
                       objective=ObjectiveConfig(lr_schedule="linear"))


def run(cfg: TrainConfig, run_dir, *, kill_at: int | None = None) -> tuple[RunLoop, Counter, list[float]]:
    """One process of a run: resume if asked, then one toy update per batch; ``kill_at``: die after
    logging that iteration (before any checkpoint of it)."""
    state, rates = Counter(), []
    optimizer = torch.optim.SGD([torch.zeros(1, requires_grad=True)], lr=0.0)
    loop = RunLoop(cfg, run_dir, "toy", state)
    loop.resume()
    if loop.nothing_left():
        return loop, state, rates
    collector = (TensorDict({"x": torch.zeros(FRAMES)}, batch_size=[FRAMES]) for _ in range(loop.remaining // FRAMES))
    for _ in loop.batches(collector):
        rates.append(loop.set_learning_rate(optimizer))
        state.updates += 1
        loop.window.append(1)
        loop.lap("update")
        loop.end_iteration({"toy/updates": state.updates.item()}, win=1.0)
        if loop.iteration == kill_at:
            raise KeyboardInterrupt
    loop.finish("toy summary", "toy so far")
    return loop, state, rates


def test_stop_after_checkpoints_and_resume_runs_to_the_end(tmp_path, capsys):
    loop, state, rates = run(config(stop_after=3), tmp_path)
    assert loop.stopped and (loop.iteration, loop.frames, state.updates.item()) == (3, 12, 3)
    assert rates == pytest.approx([1.0, 0.8, 0.6])  # linear: over the frames before each batch
    assert load_checkpoint(tmp_path / "checkpoint.pt")["iteration"] == 3  # the stop writes one
    assert "[toy] stopped after 3 iterations (experiment.stop_after) at 12 of 20 frames; continue with " \
           "resume=true. toy so far" in capsys.readouterr().out

    resumed = dataclasses.replace(config(), resume=True)
    loop, state, rates = run(resumed, tmp_path)
    assert not loop.stopped and (loop.iteration, loop.frames, state.updates.item()) == (5, 20, 5)
    assert rates == pytest.approx([0.4, 0.2]) and loop.result()["episodes"] == 3  # window of 3
    rows = read_metrics(tmp_path / "metrics.jsonl")
    assert [r["train/iteration"] for r in rows] == [1, 2, 3, 4, 5]
    assert [r["train/frames"] for r in rows] == [4, 8, 12, 16, 20]
    assert all({"time/update", "time/iteration", "time/fps"} <= set(r) for r in rows)
    out = capsys.readouterr().out
    assert "[toy] resuming from" in out and "[toy] final toy summary  (20 frames)" in out

    loop, state, _ = run(resumed, tmp_path)
    assert loop.iteration == 5 and state.updates.item() == 5
    assert "[toy] nothing left to train" in capsys.readouterr().out


def test_a_killed_run_resumes_from_its_last_checkpoint_and_logs_each_iteration_once(tmp_path, capsys):
    with pytest.raises(KeyboardInterrupt):
        run(config(), tmp_path, kill_at=3)  # checkpoints at 2; row 3 logged, its checkpoint never written
    assert load_checkpoint(tmp_path / "checkpoint.pt")["iteration"] == 2
    loop, state, _ = run(dataclasses.replace(config(), resume=True), tmp_path)
    assert "dropped 1 metric rows logged after that checkpoint" in capsys.readouterr().out
    assert state.updates.item() == 5  # 2 from the checkpoint, 3 after it
    rows = read_metrics(tmp_path / "metrics.jsonl")
    assert [r["train/iteration"] for r in rows] == [1, 2, 3, 4, 5]
    assert [r["toy/updates"] for r in rows] == [1, 2, 3, 4, 5]
