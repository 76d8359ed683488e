"""Fault injection, short: a real training run SIGKILLed twice (once inside a checkpoint write when the
schedule says so), resumed each time; nothing lost, nothing repeated (benchmarks/bench_faults.py at full size)."""

from __future__ import annotations

import random

import pytest

from benchmarks import bench_faults as faults


@pytest.mark.slow
@pytest.mark.zoo
def test_killed_runs_resume_to_the_end_without_losing_state(zoo_dir, tmp_path):
    run = tmp_path / "run"
    run.mkdir()
    overrides = ["experiment=smoke", "victim.spec=zoo:1", f"victim.zoo_dir={zoo_dir}", "experiment.frames_per_batch=500",
                 "experiment.total_frames=2000", "experiment.checkpoint_every=2", "seed=1"]
    result = faults.fault_run(run, overrides, kills=2, rng=random.Random(3), batch=500, total=2000, max_delay=4.0,
                              tmp_share=0.5)
    assert result["kills_tried"] >= 1 and result["kills_survived"] == result["kills_tried"], result["events"]
    assert all(result["checks"].values()), result
