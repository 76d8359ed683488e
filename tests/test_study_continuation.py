"""The study's continuation state (benchmarks/bench_study.py): what one stage leaves in the repository
rebuilds, on a fresh machine, the run folders the next stage resumes, byte for byte."""

from __future__ import annotations

import os
from pathlib import Path

import pytest

from benchmarks import bench_study as study


def _sweep(root: Path) -> list[Path]:
    root.mkdir(parents=True)
    (root / "multirun.yaml").write_text("hydra: {overrides: {task: [method=ppo], hydra: [a, hydra.mode=MULTIRUN]}}\n")
    runs = []
    for job in ("0", "1"):
        run = root / job
        (run / ".hydra").mkdir(parents=True)
        (run / "metrics.jsonl").write_text(f'{{"train/frames": 16384.0, "job": {job}}}\n')
        for name in ("overrides.yaml", "config.yaml"):
            (run / ".hydra" / name).write_text(f"job: {job}\n")
        (run / "eval500.json").write_text("{}\n")
        (run / "checkpoint.pt").write_bytes(os.urandom(4096) + bytes(60_000))  # noise and zeros: both must survive
        runs.append(run)
    return runs


def test_continuation_state_rebuilds_the_runs(tmp_path):
    runs = _sweep(tmp_path / "sweep")
    out = tmp_path / "results"
    study.publish(runs, out)
    size = study.save_continuation(runs, tmp_path / "sweep", out)
    stored = sorted(p.name for p in (out / "continuation").iterdir())
    assert stored == ["0.pt.xz", "1.pt.xz", "multirun.yaml"]
    assert size == sum(p.stat().st_size for p in (out / "continuation").iterdir()) < 2 * 64_096

    fresh = tmp_path / "fresh" / "sweep"
    study.restore_continuation(out, fresh)
    assert [r.name for r in study.run_dirs(fresh)] == ["0", "1"]
    for run in runs:
        for name in ("checkpoint.pt", "metrics.jsonl", ".hydra/config.yaml", ".hydra/overrides.yaml"):
            assert (fresh / run.name / name).read_bytes() == (run / name).read_bytes(), name
    assert (fresh / "multirun.yaml").read_bytes() == (tmp_path / "sweep" / "multirun.yaml").read_bytes()
    assert all(study.evaluated(fresh / run.name, 500) for run in runs)  # published evaluations are not played again

    runs[0].joinpath("checkpoint.pt").write_bytes(b"stage two")  # the next stage replaces the state
    study.save_continuation(runs[:1], tmp_path / "sweep", out)
    assert sorted(p.name for p in (out / "continuation").iterdir()) == ["0.pt.xz", "multirun.yaml"]


def test_restore_without_state_fails_loudly(tmp_path):
    with pytest.raises(SystemExit, match="holds no continuation state"):
        study.restore_continuation(tmp_path / "results", tmp_path / "sweep")


def test_separation_pools_each_interval_by_episodes(tmp_path):
    """Interval rates weight each batch by its episodes; the table gives each method over seeds and the Welch
    difference of the second minus the first."""
    import json

    def rows(rates):  # one batch of 250,000 frames per (win rate, episodes)
        return [{"train/frames": 250_000 * (i + 1), "train/batch_win_rate": w, "train/episodes": n}
                for i, (w, n) in enumerate(rates)]

    grid = {"0": ("ppo", [(0.0, 10), (0.1, 30), (0.2, 10)]), "1": ("ppo", [(0.0, 10), (0.1, 10), (0.4, 10)]),
            "2": ("ere", [(0.1, 10), (0.1, 10), (0.3, 10)]), "3": ("ere", [(0.0, 10), (0.3, 10), (0.5, 10)])}
    for job, (_, r) in grid.items():
        (tmp_path / job).mkdir()
        (tmp_path / job / "metrics.jsonl").write_text("".join(json.dumps(x) + "\n" for x in rows(r)))
    assert study.interval_rates(rows(grid["0"][1]), [500_000, 750_000], "win_rate") == [0.075, 0.2]
    none_ended = rows([(0.0, 10), (None, 0), (0.2, 10)])  # a batch in which no episode ended has no rate
    assert study.interval_rates(none_ended, [500_000, 750_000], "win_rate") == [0.0, 0.2]
    described = [{"job": job, "method": method, "frames": 750_000} for job, (method, _) in grid.items()]
    table = study.separation(described, tmp_path, ["ppo", "ere"], "win_rate")
    assert [row["frames"] for row in table] == [[0, 500_000], [500_000, 750_000]]
    assert [row["frames"] for row in study.separation(described, tmp_path, ["ppo", "ere"], "win_rate", step=600_000)
            ] == [[0, 750_000]]  # no interval of less than half a step at the end
    assert table[0]["ppo"]["seeds"] == [0.075, 0.05] and table[0]["ere"]["seeds"] == [0.1, 0.15]
    assert table[1]["ere_minus_ppo"]["difference"] == pytest.approx(0.1)  # (0.3 + 0.5) / 2 - (0.2 + 0.4) / 2
    markdown = study.separation_markdown(table, ["ppo", "ere"], "win_rate")
    assert "| 0.5M-0.75M | 30.0 +- 14.1 | 40.0 +- 14.1 | +10.0 [" in markdown


def test_continue_starts_the_pairs_the_grid_lacks(tmp_path):
    """``--continue --seeds 0 1 2`` on a grid of seeds 0 and 1: one new run per method, numbered after the
    grid's jobs, with the overrides of a run of its method but its own seed, frames and layout."""
    import argparse

    import yaml

    grid = {"0": ("ppo", 0), "1": ("ppo", 1), "2": ("ere", 0), "3": ("ere", 1)}
    runs = []
    for job, (method, seed) in grid.items():
        (tmp_path / job / ".hydra").mkdir(parents=True)
        overrides = ["env=YouShallNotPassHumans", f"method={method}", f"seed={seed}", r"victim.spec=zoo\:1",
                     "experiment.total_frames=2490368", "experiment.threads_per_worker=1", "experiment.threads=1"]
        (tmp_path / job / ".hydra" / "overrides.yaml").write_text(yaml.safe_dump(overrides))
        (tmp_path / job / ".hydra" / "config.yaml").write_text(yaml.safe_dump({"seed": seed}))
        runs.append(tmp_path / job)
    assert study.missing_runs(runs, tmp_path, None, None) == []
    missing = study.missing_runs(runs, tmp_path, None, [0, 1, 2])
    assert missing == [(tmp_path / "4", "ppo", 2), (tmp_path / "5", "ere", 2)]
    args = argparse.Namespace(frames=5013504, threads=2)
    command = study.new_run_command(runs, tmp_path / "5", "ere", 2, args)
    assert command[1:3] == ["-m", "torchrl_ere.train"]
    assert command[3:] == ["env=YouShallNotPassHumans", r"victim.spec=zoo\:1", "method=ere", "seed=2",
                           "experiment.total_frames=5013504", "experiment.threads_per_worker=2", "experiment.threads=2",
                           f"hydra.run.dir={tmp_path / '5'}"]
    assert study.missing_runs(runs, tmp_path, ["guo"], [0]) == [(tmp_path / "4", "guo", 0)]
