"""The run framework both loops share (RunLoop): counters, checkpoint cadence, stop_after, resume, kill safety,
stop signals, full disks.

A toy state (one tensor bumped once per iteration) and batches of zeros stand in for the learner and
the collector, so each test runs in milliseconds; signals are sent to this process from inside an
iteration. The loops' own end-to-end runs are in test_train.py, test_resume.py, test_preemption.py and
test_defense_retrain.py.
"""

from __future__ import annotations

import dataclasses
import errno
import os
import re
import signal
import time
from pathlib import Path
from types import SimpleNamespace

import pytest
import torch
from tensordict import TensorDict

import torchrl_ere.cli as cli
from torchrl_ere.cli import OutputError
from torchrl_ere.training import harness
from torchrl_ere.training.checkpoint import load_checkpoint
from torchrl_ere.training.config import ExperimentConfig, PPOConfig, TrainConfig
from torchrl_ere.training.metrics import read_metrics
from torchrl_ere.training.objectives import ObjectiveConfig
from torchrl_ere.training.harness import Interrupted, RunLoop, run_logging

FRAMES = 4  # per batch; 5 batches make the run


def disk_full(*args):
    raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))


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


class Collector:
    """Batches of zeros, and whether the loop shut it down."""

    def __init__(self, batches: int):
        self.batches, self.shut_down = batches, False

    def __iter__(self):
        return (TensorDict({"x": torch.zeros(FRAMES)}, batch_size=[FRAMES]) for _ in range(self.batches))

    def shutdown(self):
        self.shut_down = True


def run(cfg: TrainConfig, run_dir, *, kill_at: int | None = None, during=None,
        collector: Collector | None = None) -> tuple[RunLoop, Counter, list[float]]:
    """One process of a run: resume if asked, then one toy update per batch; ``kill_at``: die after
    logging that iteration (before any checkpoint of it); ``during(iteration)``: called in each update."""
    state, rates = Counter(), []
    optimizer = torch.optim.SGD([torch.zeros(1, requires_grad=True)], lr=0.0)
    loop = RunLoop(cfg, run_dir, "toy", state)
    loop.resume()
    if loop.nothing_left():
        return loop, state, rates
    collector = collector or Collector(loop.remaining // FRAMES)
    with loop.collecting(collector):
        for _ in loop.batches(collector):
            rates.append(loop.set_learning_rate(optimizer))
            state.updates += 1
            if during is not None:
                during(loop.iteration)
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


def send(signum: int, at: int, times: int = 1):
    """A ``during`` that sends ``signum`` to this process ``times`` times in iteration ``at``."""
    def during(iteration):
        if iteration == at:
            for _ in range(times):
                os.kill(os.getpid(), signum)
    return during


@pytest.mark.parametrize("signum", [signal.SIGTERM, signal.SIGINT, signal.SIGUSR1, signal.SIGUSR2])
def test_a_stop_signal_checkpoints_the_iteration_under_way_and_exits_128_plus_its_number(tmp_path, capsys, signum):
    before = signal.getsignal(signum)
    with pytest.raises(Interrupted) as stop:
        run(config(checkpoint_every=100), tmp_path, during=send(signum, at=3))
    assert stop.value.code == 128 + signum and signal.getsignal(signum) is before
    assert load_checkpoint(tmp_path / "checkpoint.pt")["iteration"] == 3  # the iteration under way, finished
    out = capsys.readouterr().out.splitlines()
    assert len(out) == 1 and re.fullmatch(
        rf"\[toy\] stopped by {signal.Signals(signum).name} at 12 of 20 frames \(iteration 3, checkpointed; "
        rf"\d+\.\d s after the signal\); resume with: python -m torchrl_ere.train resume=true "
        rf"hydra.run.dir={re.escape(str(tmp_path))}", out[0]), out

    loop, state, _ = run(dataclasses.replace(config(), resume=True), tmp_path)
    assert loop.frames == 20 and state.updates.item() == 5
    assert [r["train/iteration"] for r in read_metrics(tmp_path / "metrics.jsonl")] == [1, 2, 3, 4, 5]


def test_a_second_signal_exits_at_once_and_the_last_checkpoint_stays_whole(tmp_path, capsys):
    collector = Collector(5)
    with pytest.raises(Interrupted) as stop:
        run(config(checkpoint_every=2), tmp_path, during=send(signal.SIGTERM, at=3, times=2), collector=collector)
    assert stop.value.code == 143 and collector.shut_down
    assert load_checkpoint(tmp_path / "checkpoint.pt")["iteration"] == 2
    assert not (tmp_path / "checkpoint.pt.tmp").exists()
    assert capsys.readouterr().out.splitlines() == [
        "[toy] stopped at once by a second signal (SIGTERM): the last checkpoint (iteration 2, 8 frames) is whole; "
        f"resume with: python -m torchrl_ere.train resume=true hydra.run.dir={tmp_path}"]


def test_the_handler_installed_before_runs_after_the_checkpoint(tmp_path):
    """submitit's: it requeues the job (saving its resubmission) and exits; it must find the checkpoint written."""
    seen = []

    def requeue(signum, frame):
        seen.append(load_checkpoint(tmp_path / "checkpoint.pt")["iteration"])
        raise SystemExit(144)  # submitit_local's requeue exit status

    previous = signal.signal(signal.SIGUSR2, requeue)
    try:
        with pytest.raises(SystemExit) as stop:
            run(config(checkpoint_every=100), tmp_path, during=send(signal.SIGUSR2, at=2))
    finally:
        signal.signal(signal.SIGUSR2, previous)
    assert stop.value.code == 144 and seen == [2]


def test_checkpoints_come_by_time_as_well_as_by_iterations(tmp_path, monkeypatch):
    clock = [0.0]
    monkeypatch.setattr(harness, "time", SimpleNamespace(monotonic=lambda: clock[0], perf_counter=time.perf_counter))
    written = []

    def during(iteration):
        clock[0] += 40.0  # each iteration takes 40 s
        written.append(load_checkpoint(tmp_path / "checkpoint.pt")["iteration"]
                       if (tmp_path / "checkpoint.pt").exists() else 0)

    run(config(checkpoint_every=100, checkpoint_minutes=1.0), tmp_path, during=during)
    # 60 s after the last checkpoint: at the ends of iterations 2 and 4 (80 s each), then the last one.
    assert written == [0, 0, 2, 2, 4]
    assert load_checkpoint(tmp_path / "checkpoint.pt")["iteration"] == 5


def test_a_full_disk_at_a_checkpoint_is_one_line_and_leaves_the_last_checkpoint_whole(tmp_path, monkeypatch):
    real_fsync, calls = os.fsync, []

    def fsync(fd):  # the second checkpoint's bytes are in the temporary file when the disk fills
        calls.append(fd)
        if len(calls) == 2:
            disk_full()
        real_fsync(fd)

    monkeypatch.setattr(cli.os, "fsync", fsync)
    collector = Collector(5)
    with pytest.raises(OutputError) as err:
        run(config(checkpoint_every=2), tmp_path, collector=collector)
    assert str(err.value) == (f"no space left on device writing {tmp_path / 'checkpoint.pt'}; "
                              "the last checkpoint (iteration 2, 8 frames) is whole")
    assert not (tmp_path / "checkpoint.pt.tmp").exists() and collector.shut_down
    assert load_checkpoint(tmp_path / "checkpoint.pt")["iteration"] == 2


def test_a_full_disk_at_a_metrics_row_cuts_the_torn_line_off(tmp_path, monkeypatch):
    real_open = open

    class Full:
        """A file that takes half of what is written to it, then has no space left."""

        def __init__(self, path, mode):
            self.f = real_open(path, mode)

        def write(self, data):
            self.f.write(data[: len(data) // 2])
            self.f.flush()
            disk_full()

        def __enter__(self):
            return self

        def __exit__(self, *exc):
            self.f.close()

    def full_at_iteration_3(path, mode="r", *args, **kwargs):
        if str(path).endswith("metrics.jsonl") and Path(path).exists() and len(read_metrics(Path(path))) == 2:
            return Full(path, mode)
        return real_open(path, mode, *args, **kwargs)

    monkeypatch.setattr(cli, "open", full_at_iteration_3, raising=False)
    with pytest.raises(OutputError, match=re.escape(f"no space left on device writing {tmp_path / 'metrics.jsonl'}; "
                                                    "the last checkpoint (iteration 2, 8 frames) is whole")):
        run(config(checkpoint_every=2), tmp_path)
    assert [r["train/iteration"] for r in read_metrics(tmp_path / "metrics.jsonl")] == [1, 2]  # no torn row
    monkeypatch.undo()
    run(dataclasses.replace(config(), resume=True), tmp_path)
    assert [r["train/iteration"] for r in read_metrics(tmp_path / "metrics.jsonl")] == [1, 2, 3, 4, 5]


def test_the_collector_is_shut_down_however_the_run_ends(tmp_path):
    loop = RunLoop(config(), tmp_path, "toy", Counter())
    collector = Collector(5)
    with pytest.raises(RuntimeError, match="a bug"):
        with loop.collecting(collector):
            for _ in loop.batches(collector):
                raise RuntimeError("a bug")
    assert collector.shut_down


def test_an_unwritable_run_folder_is_refused_before_any_work():
    with pytest.raises(OutputError, match="cannot write the run folder '/proc/torchrl_ere_run'"):
        with run_logging("/proc/torchrl_ere_run", threads=1):
            pytest.fail("the run started")
