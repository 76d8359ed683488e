"""report: the table and curves over runs; a real 2-job joblib multirun followed by the report command."""

from __future__ import annotations

import csv
import json
import os
import statistics
import subprocess
import sys
from pathlib import Path

import pytest

from torchrl_ere.training.reporting import find_runs, summarise, to_markdown, write_report

REPO = Path(__file__).resolve().parents[1]


def _fake_run(root: Path, name: str, overrides: list[str], wins: list[float], non_loss: list[float]) -> None:
    run = root / name
    (run / ".hydra").mkdir(parents=True)
    (run / ".hydra" / "overrides.yaml").write_text("".join(f"- {o}\n" for o in overrides))
    with open(run / "metrics.jsonl", "w") as f:
        for i, (w, n) in enumerate(zip(wins, non_loss)):
            f.write(json.dumps({"train/frames": 1000.0 * (i + 1), "train/win_rate": w, "train/non_loss_rate": n}) + "\n")


def test_table_gives_best_and_final_mean_and_std_over_seeds(tmp_path):
    _fake_run(tmp_path, "0", ["revision=ere", "seed=0", "experiment=smoke"], [0.1, 0.5, 0.4], [0.2, 0.6, 0.5])
    _fake_run(tmp_path, "1", ["revision=ere", "seed=1", "experiment=smoke"], [0.3, 0.2, None], [0.4, 0.9, 0.8])
    _fake_run(tmp_path, "2", ["revision=none", "seed=0", "experiment=smoke"], [0.0, 0.1, 0.2], [0.5, 0.5, 0.5])
    runs = find_runs(tmp_path)
    assert sorted({r.label for r in runs}) == ["revision=ere", "revision=none"]  # seed and shared overrides dropped
    rows = {row["config"]: row for row in summarise(runs)}
    ere = rows["revision=ere"]
    assert ere["seeds"] == 2
    assert ere["best_win_mean"] == pytest.approx(0.4) and ere["best_win_std"] == pytest.approx(statistics.stdev([0.5, 0.3]))
    assert ere["final_win_mean"] == pytest.approx(0.3)  # the last finite value of each run: 0.4 and 0.2
    assert ere["best_non_loss_mean"] == pytest.approx(0.75) and ere["final_non_loss_mean"] == pytest.approx(0.65)
    assert rows["revision=none"]["best_win_std"] == 0.0 and rows["revision=none"]["final_win_mean"] == pytest.approx(0.2)
    table = to_markdown(summarise(runs))
    assert "| revision=ere | 2 | 40.0 +- 14.1 | 30.0 +- 14.1 | 75.0 +- 21.2 | 65.0 +- 21.2 |" in table
    paths = write_report(tmp_path, tmp_path / "out")
    assert all(p.is_file() and p.stat().st_size > 0 for p in paths.values())
    with open(paths["csv"]) as f:
        assert [r["config"] for r in csv.DictReader(f)] == ["revision=ere", "revision=none"]


def test_report_fails_clearly_without_runs(tmp_path):
    with pytest.raises(FileNotFoundError, match="no training runs"):
        find_runs(tmp_path)
    res = subprocess.run([sys.executable, "-m", "torchrl_ere.report", str(tmp_path)], capture_output=True, text=True,
                         env={**os.environ, "PYTHONPATH": str(REPO)}, timeout=120)
    assert res.returncode == 2 and "no training runs" in res.stderr


@pytest.mark.slow
def test_joblib_multirun_then_report(tmp_path):
    """Two real SumoAnts jobs (ERE and PPO against the lifeless victim) through the joblib launcher."""
    pytest.importorskip("hydra_plugins.hydra_joblib_launcher")
    env = {**os.environ, "PYTHONPATH": str(REPO), "MUJOCO_GL": "egl"}
    sweep = tmp_path / "multirun"
    cmd = [sys.executable, "-m", "torchrl_ere.train", "-m", "hydra/launcher=joblib", "hydra.launcher.n_jobs=2",
           f"hydra.sweep.dir={sweep}", "experiment=smoke", "experiment.total_frames=1000", "experiment.frames_per_batch=500",
           "victim=zero", "revision=ere,none"]
    res = subprocess.run(cmd, cwd=tmp_path, env=env, capture_output=True, text=True, timeout=240)
    assert res.returncode == 0, res.stdout[-3000:] + res.stderr[-3000:]
    assert sorted(p.name for p in sweep.iterdir() if p.is_dir() and (p / "checkpoint.pt").is_file()) == ["0", "1"]
    rep = subprocess.run([sys.executable, "-m", "torchrl_ere.report", str(sweep)], env=env, capture_output=True,
                         text=True, timeout=120)
    assert rep.returncode == 0, rep.stderr[-3000:]
    assert "| revision=ere | 1 |" in rep.stdout and "| revision=none | 1 |" in rep.stdout
    assert (sweep / "report.md").is_file() and (sweep / "report.csv").is_file()
    assert (sweep / "win_rate.png").read_bytes()[:4] == b"\x89PNG"


def test_curves_figure_titles_labels_spread_and_low_rates(tmp_path):
    pytest.importorskip("matplotlib")
    from torchrl_ere.training.reporting import curves_figure

    for i, (seed, wins) in enumerate([(0, [0.01, 0.03, 0.05]), (1, [0.02, 0.04, 0.02])]):
        _fake_run(tmp_path, str(i), ["revision=ere", f"seed={seed}"], wins, wins)
        (tmp_path / str(i) / ".hydra" / "config.yaml").write_text(
            "env: {name: SumoAnts}\nvictim: {spec: 'zoo:1', masked: true, deterministic: false}\n")
    _fake_run(tmp_path, "2", ["revision=none", "seed=0"], [0.0, 0.0, 0.0], [0.0, 0.0, 0.0])
    fig = curves_figure(find_runs(tmp_path), "win")
    ax = fig.axes[0]
    assert ax.get_title() == "SumoAnts vs zoo:1, masked: win rate"
    assert ax.get_xlabel() == "environment frames" and ax.get_ylabel() == "win rate (%)"
    legend = [t.get_text() for t in ax.get_legend().get_texts()]
    assert legend == ["revision=ere (mean +- std over 2 seeds)", "revision=none (1 seed)"]
    low, high = ax.get_ylim()
    assert low < 0 < high <= 10  # rates of a few percent fill the plot; the 0% curve sits above the axis
    zero = ax.get_lines()[1]
    assert list(zero.get_ydata()) == [0.0, 0.0, 0.0] and zero.get_visible() and low < 0.0
    with pytest.raises(ValueError, match="metric"):
        curves_figure(find_runs(tmp_path), "loss")


def test_report_without_matplotlib_writes_tables_and_says_how(tmp_path, monkeypatch, capsys):
    from torchrl_ere import report

    _fake_run(tmp_path, "0", ["seed=0"], [0.1], [0.2])
    monkeypatch.setitem(sys.modules, "matplotlib", None)  # import matplotlib -> ImportError
    assert report.main([str(tmp_path)]) == 0
    out = capsys.readouterr().out.splitlines()
    assert (tmp_path / "report.md").is_file() and (tmp_path / "report.csv").is_file()
    assert not (tmp_path / "win_rate.png").exists()
    assert out[-1] == 'plots skipped: matplotlib is not installed; get them with pip install "torchrl_ere[report]"'
