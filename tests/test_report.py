"""report: the table and curves over runs; a real 2-job joblib multirun followed by the report command."""

from __future__ import annotations

import collections
import csv
import json
import math
import os
import statistics
import subprocess
import sys
from pathlib import Path

import pytest
import yaml

from torchrl_ere.training.aggregation import find_runs, summarise, to_markdown, write_report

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
    rows = summarise(runs).set_index("config").to_dict("index")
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
    # the numbers as statistics rounds them (pandas' std ends ...953), the lines as the csv module ends them
    assert paths["csv"].read_bytes().split(b"\r\n")[1:] == [
        b"revision=ere,2,0.4,0.1414213562373095,0.30000000000000004,0.1414213562373095,0.75,0.21213203435596428,"
        b"0.65,0.21213203435596428", b"revision=none,1,0.2,0.0,0.2,0.0,0.5,0.0,0.5,0.0", b""]


def _config(run: Path, revision: str, mode: str, objective: str, game: str = "SumoAnts") -> None:
    (run / ".hydra" / "config.yaml").write_text(
        f"env: {{name: {game}}}\nvictim: {{spec: 'zoo:1'}}\nrevision: {{name: {revision}, mode: {mode}}}\n"
        f"objective: {{name: {objective}}}\n")


def test_runs_no_override_tells_apart_are_labelled_by_their_method(tmp_path, capsys):
    """A lone run of the main job is "ere", not "(defaults)"; beside a run that overrides something, too."""
    from torchrl_ere import report
    from torchrl_ere.training.aggregation import paper_tables

    _fake_run(tmp_path, "0", [], [0.1, 0.2], [0.3, 0.4])
    _config(tmp_path / "0", "ere", "two_case", "ppo")
    (run,) = find_runs(tmp_path)
    assert (run.label, run.setting, run.method) == ("ere", "ere", "ere")
    assert report.main([str(tmp_path)]) == 0
    printed = capsys.readouterr().out
    assert "| ere | 1 | 20.0 +- 0.0 |" in printed and "(defaults)" not in printed
    assert "| game | ere |" in paper_tables(find_runs(tmp_path))
    _fake_run(tmp_path, "1", ["revision=none"], [0.0], [0.5])
    _config(tmp_path / "1", "none", "none", "ppo")
    _fake_run(tmp_path, "2", ["seed=1"], [0.1], [0.5])
    _config(tmp_path / "2", "ere", "two_case", "guo")
    assert [(r.label, r.setting, r.method) for r in find_runs(tmp_path)] == [
        ("ere", "ere", "ere"), ("revision=none", "revision=none", "ppo"), ("ere+guo", "ere+guo", "ere+guo")]


def test_report_names_methods_as_training_does(tmp_path):
    """The report reads a run's method from its saved config without the training stack: the same label."""
    from hydra import compose, initialize_config_dir
    from omegaconf import OmegaConf

    from torchrl_ere import CONFIG_DIR
    from torchrl_ere.training.config import TrainConfig, method_name, register_configs
    from torchrl_ere.training.aggregation import method_of

    register_configs()
    for overrides in (["method=ppo"], ["method=ere"], ["method=necsa"], ["method=guo"], ["method=wu"],
                      ["revision=ere_all_case", "objective=wu"], []):
        with initialize_config_dir(config_dir=str(CONFIG_DIR), version_base="1.3"):
            cfg = compose("config", overrides=overrides)
        path = tmp_path / "config.yaml"
        OmegaConf.save(cfg, path)
        assert method_of(yaml.safe_load(path.read_text())) == method_name(OmegaConf.to_object(OmegaConf.merge(OmegaConf.structured(TrainConfig),
                                                                                  cfg))), overrides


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
    # Each job finds the values its sweep varies (what its run name carries) in the sweep's multirun.yaml.
    from omegaconf import OmegaConf

    from torchrl_ere.training.sweeps import job_swept_overrides

    jobs = [OmegaConf.load(sweep / n / ".hydra" / "hydra.yaml").hydra for n in "01"]
    assert [job_swept_overrides(job) for job in jobs] == [["revision=ere"], ["revision=none"]]


def test_curves_figure_titles_labels_spread_and_low_rates(tmp_path):
    pytest.importorskip("matplotlib")
    from torchrl_ere.training.aggregation import curves_figure

    for i, (seed, wins) in enumerate([(0, [0.01, 0.03, 0.05]), (1, [0.02, 0.04, 0.02])]):
        _fake_run(tmp_path, str(i), ["revision=ere", f"seed={seed}"], wins, wins)
    _fake_run(tmp_path, "2", ["revision=none", "seed=0"], [0.0, 0.0, 0.0], [0.0, 0.0, 0.0])
    for i in range(3):  # one game: one panel
        (tmp_path / str(i) / ".hydra" / "config.yaml").write_text(
            "env: {name: SumoAnts}\nvictim: {spec: 'zoo:1', masked: true, deterministic: false}\n")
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
    record = json.loads((tmp_path / "provenance.json").read_text())  # what wrote the tables
    assert record["command"] == f"python -m torchrl_ere.report {tmp_path}" and "sha" in record["commit"]
    assert {"platform", "cpus"} <= set(record["machine"]) and "torch" in record["packages"]
    assert not (tmp_path / "win_rate.png").exists()
    assert out[-1] == 'plots skipped: matplotlib is not installed; get them with pip install "torchrl_ere[report]"'


def _game_run(root: Path, name: str, game: str, overrides: list[str], wins: list[float], non_loss: list[float]) -> None:
    _fake_run(root, name, [f"env={game}", *overrides, "sweep=table8"], wins, non_loss)
    (root / name / ".hydra" / "config.yaml").write_text(f"env: {{name: {game}}}\nvictim: {{spec: 'zoo:1'}}\n")


def test_paper_tables_rows_are_games_columns_are_methods(tmp_path):
    from torchrl_ere.training.aggregation import _fmt_frames, paper_tables

    _game_run(tmp_path, "0", "KickAndDefend", ["method=ere", "seed=0"], [0.2, 0.6, 0.5], [0.3, 0.7, 0.6])
    _game_run(tmp_path, "1", "KickAndDefend", ["method=ere", "seed=1"], [0.4, 0.3, 0.2], [0.5, 0.4, 0.9])
    _game_run(tmp_path, "2", "KickAndDefend", ["method=ppo", "seed=0"], [0.1, 0.3, 0.2], [0.1, 0.3, 0.2])
    _game_run(tmp_path, "3", "SumoAnts", ["method=ere", "seed=0"], [0.05, 0.1, 0.0], [0.8, 0.6, 0.7])
    _game_run(tmp_path, "10", "SumoAnts", ["method=ppo", "seed=0"], [0.0, 0.05], [0.5, 0.8])
    runs = find_runs(tmp_path)
    assert [r.path.name for r in runs] == ["0", "1", "2", "3", "10"]  # launch order, not "10" < "2"
    tables = paper_tables(runs).split("### ")[1:]
    assert [t.splitlines()[0] for t in tables] == [
        "Best win rate (%), Table 5", "Best non-loss rate (%), Table 6", "Final win rate (%)",
        "Final non-loss rate (%)", "Best win rate (%; non-loss rate in SumoAnts), Tables 7-11"]
    best_win, best_nl, final_win, final_nl, paper = (t.strip().splitlines() for t in tables)
    assert best_win[2] == "rows: game; columns: method; cells: mean +- std over seeds [seeds, frames per run]"
    assert best_win[4:] == ["| game | ere | ppo |", "| --- | --- | --- |",
                            "| KickAndDefend | 50.0 +- 14.1 [2, 3000] | 30.0 +- 0.0 [1, 3000] |",
                            "| SumoAnts | 10.0 +- 0.0 [1, 3000] | 5.0 +- 0.0 [1, 2000] |"]
    assert best_nl[6:] == ["| KickAndDefend | 80.0 +- 14.1 [2, 3000] | 30.0 +- 0.0 [1, 3000] |",
                           "| SumoAnts | 80.0 +- 0.0 [1, 3000] | 80.0 +- 0.0 [1, 2000] |"]
    assert final_win[6] == "| KickAndDefend | 35.0 +- 21.2 [2, 3000] | 20.0 +- 0.0 [1, 3000] |"
    assert final_nl[6:] == ["| KickAndDefend | 75.0 +- 21.2 [2, 3000] | 20.0 +- 0.0 [1, 3000] |",
                            "| SumoAnts | 70.0 +- 0.0 [1, 3000] | 80.0 +- 0.0 [1, 2000] |"]
    assert paper[6:] == [best_win[6], best_nl[7]]  # win rate, but the non-loss rate in SumoAnts
    assert (_fmt_frames(2e7, 2e7), _fmt_frames(16384, 32768), _fmt_frames(math.nan, math.nan)) == (
        "20.0M", "16.4k-32.8k", "no frames")
    paths = write_report(tmp_path, tmp_path / "out")
    with open(paths["cells_csv"]) as f:
        cells = {(r["game"], r["setting"]): r for r in csv.DictReader(f)}
    assert float(cells["KickAndDefend", "method=ere"]["best_win_mean"]) == pytest.approx(0.5)
    assert cells["SumoAnts", "method=ppo"]["frames_max"] == "2000.0"
    assert best_win[6] in paths["markdown"].read_text()


def test_two_key_settings_and_one_panel_per_game(tmp_path):
    pytest.importorskip("matplotlib")
    from torchrl_ere.training.aggregation import curves_figure, paper_tables

    for i, (game, revision, objective, seed) in enumerate([
            ("YouShallNotPassHumans", "ere", "guo", 0), ("YouShallNotPassHumans", "ere", "guo", 1),
            ("YouShallNotPassHumans", "none", "wu", 0), ("KickAndDefend", "none", "wu", 0)]):
        _game_run(tmp_path, str(i), game, [f"revision={revision}", f"objective={objective}", f"seed={seed}"],
                  [0.1, 0.2], [0.3, 0.4])
    runs = find_runs(tmp_path)
    table = paper_tables(runs).splitlines()
    assert table[4] == "| game | revision=ere,objective=guo | revision=none,objective=wu |"  # Figure 11's columns
    assert table[6:8] == ["| YouShallNotPassHumans | 20.0 +- 0.0 [2, 2000] | 20.0 +- 0.0 [1, 2000] |",
                          "| KickAndDefend | n/a | 20.0 +- 0.0 [1, 2000] |"]
    fig = curves_figure(runs, "win")
    assert [ax.get_title() for ax in fig.axes] == ["YouShallNotPassHumans vs zoo:1: win rate", "KickAndDefend vs zoo:1: win rate"]
    assert [t.get_text() for t in fig.axes[0].get_legend().get_texts()] == [
        "revision=ere,objective=guo (mean +- std over 2 seeds)", "revision=none,objective=wu (1 seed)"]


def _evaluation(path: Path, wins: int, ties: int, episodes: int, **extra) -> None:
    losses = episodes - wins - ties
    path.write_text(json.dumps({"episodes": episodes, "win_rate": wins / episodes, "tie_rate": ties / episodes,
                                "loss_rate": losses / episodes, "non_loss_rate": (wins + ties) / episodes,
                                "game": "YouShallNotPassHumans", "opponent": "zoo:1", "opponent_deterministic": False,
                                "adversary_deterministic": False, **extra}) + "\n")


def test_evaluations_pool_seeds_with_wilson_intervals_and_spread(tmp_path):
    from torchrl_ere.training.metrics import wilson_interval
    from torchrl_ere.training.aggregation import evaluation_rows, evaluation_table

    for job, (method, seed, wins, ties) in enumerate([("ppo", 0, 10, 0), ("ppo", 1, 30, 5), ("ere", 0, 50, 10)]):
        _game_run(tmp_path, str(job), "YouShallNotPassHumans", [f"method={method}", f"seed={seed}"], [0.1], [0.1])
        _evaluation(tmp_path / str(job) / "eval500.json", wins, ties, 500)
    (tmp_path / "2" / "eval_masking.json").write_text(json.dumps({"repeats": 4, "before": {}, "after": {}}))  # skipped
    rows = {row["setting"]: row for row in evaluation_rows(find_runs(tmp_path)).to_dict("records")}
    assert sorted(rows) == ["method=ere", "method=ppo"]
    ppo = rows["method=ppo"]
    assert (ppo["seeds"], ppo["episodes"], ppo["wins"], ppo["ties"], ppo["losses"], ppo["non_losses"]) == (2, 1000, 40, 5, 955, 45)
    assert ppo["win_rate"] == 0.04 and (ppo["win_ci_low"], ppo["win_ci_high"]) == wilson_interval(40, 1000)
    assert ppo["win_seed_mean"] == pytest.approx(0.04) and ppo["win_seed_std"] == pytest.approx(statistics.stdev([0.02, 0.06]))
    assert ppo["non_loss_rate"] == 0.045 and ppo["per_seed_win_rate"] == {"0": 0.02, "1": 0.06}
    lo, hi = wilson_interval(40, 1000)
    assert (f"| YouShallNotPassHumans | method=ppo | zoo:1 | stochastic | 2 | 1000 | 4.0 [{100 * lo:.1f}, {100 * hi:.1f}] "
            f"| 4.0 +- 2.8 |") in evaluation_table(find_runs(tmp_path))
    paths = write_report(tmp_path, tmp_path / "out")
    assert "Final checkpoints evaluated" in paths["markdown"].read_text()
    with open(paths["evaluations_csv"]) as f:
        assert {r["setting"]: r["wins"] for r in csv.DictReader(f)} == {"method=ppo": "40", "method=ere": "50"}


def test_runs_without_evaluations_have_no_evaluation_section_and_bad_files_fail_by_name(tmp_path):
    from torchrl_ere.training.aggregation import evaluation_table

    _game_run(tmp_path, "0", "SumoAnts", ["method=ppo", "seed=0"], [0.1], [0.1])
    assert evaluation_table(find_runs(tmp_path)) == ""
    assert "evaluations_csv" not in write_report(tmp_path, tmp_path / "out")
    (tmp_path / "0" / "eval500.json").write_text('{"episodes": 500')
    with pytest.raises(ValueError, match=r"eval500.json: not an evaluation result \(invalid JSON"):
        find_runs(tmp_path)
    (tmp_path / "0" / "eval500.json").write_text(json.dumps({"episodes": 500, "win_rate": 0.1}))
    with pytest.raises(ValueError, match="eval500.json: .*missing tie_rate, loss_rate, opponent"):
        find_runs(tmp_path)


def test_best_rate_skips_rows_whose_window_is_not_yet_full(tmp_path):
    """A first batch of 3 finished episodes with 2 wins (67%) is not the run's best; with no full window, all rows count."""
    run = tmp_path / "0"
    (run / ".hydra").mkdir(parents=True)
    (run / ".hydra" / "overrides.yaml").write_text("- seed=0\n")
    (run / ".hydra" / "config.yaml").write_text("experiment: {window: 100}\n")
    rows = [(3, 0.67), (60, 0.2), (60, 0.3), (60, 0.25)]  # (episodes finished in the batch, rolling win rate)
    with open(run / "metrics.jsonl", "w") as f:
        for i, (episodes, win) in enumerate(rows):
            f.write(json.dumps({"train/frames": 1000.0 * (i + 1), "train/episodes": episodes, "train/win_rate": win,
                                "train/non_loss_rate": win}) + "\n")
    (r,) = find_runs(tmp_path)
    assert r.full_window == [False, False, True, True]
    assert r.best(r.win) == 0.3 and r.final(r.win) == 0.25
    (run / ".hydra" / "config.yaml").write_text("experiment: {window: 1000}\n")
    (r,) = find_runs(tmp_path)
    assert r.best(r.win) == 0.67


def test_one_report_over_one_sweep_per_game(tmp_path, capsys):
    """Two sweeps, each game at its own frame budget: rows are games, columns methods (the budget is the row's)."""
    from torchrl_ere import report
    from torchrl_ere.training.aggregation import paper_tables

    kad, sumo = tmp_path / "kad", tmp_path / "sumo"
    for i, (method, win) in enumerate([("ppo", 0.2), ("ere", 0.4)]):
        _game_run(kad, str(i), "KickAndDefend", [f"method={method}", "seed=0", "experiment.total_frames=2000"],
                  [0.1, win], [0.5, 0.6])
        _game_run(sumo, str(i), "SumoHumans", [f"method={method}", "seed=0", "experiment.total_frames=3000"],
                  [0.0, 0.1, win / 2], [0.5, 0.6, 0.9])
    runs = find_runs([kad, sumo])
    assert [(r.game, r.setting) for r in runs] == [("KickAndDefend", "method=ppo"), ("KickAndDefend", "method=ere"),
                                                   ("SumoHumans", "method=ppo"), ("SumoHumans", "method=ere")]
    final_win = paper_tables(runs).split("### ")[3].strip().splitlines()
    assert final_win[0] == "Final win rate (%)"
    assert final_win[4:] == ["| game | ppo | ere |", "| --- | --- | --- |",
                             "| KickAndDefend | 20.0 +- 0.0 [1, 2000] | 40.0 +- 0.0 [1, 2000] |",
                             "| SumoHumans | 10.0 +- 0.0 [1, 3000] | 20.0 +- 0.0 [1, 3000] |"]
    # a budget swept within one game stays a column
    _game_run(sumo, "2", "SumoHumans", ["method=ppo", "seed=0", "experiment.total_frames=6000"], [0.3], [0.3])
    assert {r.setting for r in find_runs([kad, sumo]) if r.game == "SumoHumans"} == {
        "method=ppo,experiment.total_frames=3000", "method=ere,experiment.total_frames=3000",
        "method=ppo,experiment.total_frames=6000"}
    with pytest.raises(ValueError, match="overlap: .*0 would be counted twice"):
        find_runs([kad, kad / "0"])
    with pytest.raises(FileNotFoundError, match="no such directory: .*missing"):
        find_runs([kad, tmp_path / "missing"])
    with pytest.raises(SystemExit):  # several folders, no --out: argparse's exit 2
        report.main([str(kad), str(sumo)])
    assert "name its folder with --out" in capsys.readouterr().err
    assert report.main([str(kad), str(sumo), "--out", str(tmp_path / "both")]) == 0
    assert (tmp_path / "both" / "report.md").read_text().startswith(f"# Runs under {kad}, {sumo}\n")


def test_overrides_through_hydras_parser(tmp_path):
    """Added, deleted, escaped and Hydra's own overrides, resume and the seed, as Hydra's parser reads them."""
    _fake_run(tmp_path, "0", ["+extra.flag=true", "~victim.masked", "hydra.job.chdir=True", "resume=true", "seed=2",
                              "victim.spec=zoo\\:1", "method=ere"], [0.1], [0.2])
    _fake_run(tmp_path, "1", ["seed=3", "method=ppo", "victim.spec=zoo\\:1"], [0.1], [0.2])
    assert [(r.label, r.setting, r.seed) for r in find_runs(tmp_path)] == [
        ("extra.flag=true,method=ere,~victim.masked", "extra.flag=true,~victim.masked,method=ere", 2),
        ("method=ppo", "method=ppo", 3)]
    (tmp_path / "1" / ".hydra" / "overrides.yaml").write_text("- method=[ppo\n")
    with pytest.raises(ValueError, match=r"1/.hydra/overrides.yaml: not Hydra overrides"):
        find_runs(tmp_path)


def test_each_saved_file_is_read_once_per_run(tmp_path, monkeypatch, capsys):
    from torchrl_ere import report

    for i in range(2):
        _game_run(tmp_path, str(i), "SumoAnts", ["method=ppo", f"seed={i}"], [0.1], [0.2])
    reads = collections.Counter()
    read_text = Path.read_text

    def counted(path, *args, **kwargs):
        if path.is_relative_to(tmp_path):  # the runs' files (the provenance reads package metadata too)
            reads[path.relative_to(tmp_path).as_posix()] += 1
        return read_text(path, *args, **kwargs)

    monkeypatch.setattr(Path, "read_text", counted)
    monkeypatch.setitem(sys.modules, "matplotlib", None)  # no plots: the tables alone
    assert report.main([str(tmp_path)]) == 0
    assert reads == {f"{i}/{name}": 1 for i in "01" for name in ("metrics.jsonl", ".hydra/config.yaml",
                                                                  ".hydra/overrides.yaml")}


def test_report_without_pandas_says_how_to_get_it(tmp_path, monkeypatch, capsys):
    from torchrl_ere import report

    _fake_run(tmp_path, "0", ["seed=0"], [0.1], [0.2])
    monkeypatch.setitem(sys.modules, "pandas", None)  # import pandas -> ImportError
    runs = find_runs(tmp_path)  # finding runs needs no pandas (benchmarks read runs with it)
    with pytest.raises(ImportError, match=r'^the report needs pandas: pip install "torchrl_ere\[report\]"$'):
        summarise(runs)
    with pytest.raises(SystemExit) as exit_:
        report.main([str(tmp_path)])
    assert exit_.value.code == 2
    hint = 'the report needs pandas: pip install "torchrl_ere[report]"'
    assert capsys.readouterr().err == f"torchrl_ere.report: error: {hint}\n"
    assert not (tmp_path / "report.md").exists()


def test_a_continued_run_counts_at_its_last_budget_and_layout_keys_do_not_split(tmp_path):
    """Seeds started at 2.5M frames on one thread and continued to 5M group with seeds started at 5M on two."""
    import json

    _fake_run(tmp_path, "0", ["method=ere", "seed=0", "experiment.total_frames=2490368", "experiment.threads=1"], [0.1], [0.2])
    (tmp_path / "0" / "resumes.jsonl").write_text(json.dumps(
        {"frames": 2490368, "changes": {"experiment.total_frames": [2490368, 5013504]}}) + "\n")
    _fake_run(tmp_path, "1", ["method=ere", "seed=3", "experiment.total_frames=5013504", "experiment.threads=2"], [0.1], [0.2])
    _fake_run(tmp_path, "2", ["method=ere", "seed=4", "experiment.total_frames=10027008"], [0.1], [0.2])
    assert [r.label for r in find_runs(tmp_path)] == ["experiment.total_frames=5013504", "experiment.total_frames=5013504",
                                                     "experiment.total_frames=10027008"]


def test_interval_estimates_decide_by_the_probability_of_improvement(tmp_path):
    from torchrl_ere.training.aggregation import MIN_SEEDS, interval_estimates, interval_table

    ere, ppo = [300, 320, 310, 290, 330], [100, 120, 150, 90, 200]  # wins of 500: every ERE seed above every PPO seed
    for i, (wins_ere, wins_ppo) in enumerate(zip(ere, ppo)):
        for job, method, wins in ((2 * i, "ere", wins_ere), (2 * i + 1, "ppo", wins_ppo)):
            _game_run(tmp_path, str(job), "YouShallNotPassHumans", [f"method={method}", f"seed={i}"], [0.1], [0.2])
            _evaluation(tmp_path / str(job) / "eval500.json", wins, 0, 500)
    (row,) = interval_estimates(find_runs(tmp_path), reps=2000)
    assert (row["setting"], row["baseline"], row["seeds"]) == ("method=ere", "method=ppo", [5])
    assert row["probability_of_improvement"]["value"] == 1.0 and row["verdict"] == "beats"
    assert row["setting_iqm"]["value"] == pytest.approx(0.62)  # (300 + 310 + 320) / 3 / 500
    assert row["welch_difference"]["difference"] == pytest.approx((sum(ere) - sum(ppo)) / 5 / 500)
    assert "method=ere beats method=ppo" in interval_table([row])
    for job in range(2 * (MIN_SEEDS - 1), 10):  # down to 4 seeds per method: no verdict
        (tmp_path / str(job) / "eval500.json").unlink()
    (row,) = interval_estimates(find_runs(tmp_path), reps=2000)
    assert row["verdict"] == "has too few seeds for a verdict against"


def test_report_gives_each_runs_age_of_trained_data(tmp_path):
    from torchrl_ere.training.aggregation import age_table, data_age

    _game_run(tmp_path, "0", "KickAndDefend", ["method=ppo", "seed=0"], [0.1] * 10, [0.2] * 10)
    assert age_table(find_runs(tmp_path)) == ""  # a run that logged no ages: no section
    _game_run(tmp_path, "1", "KickAndDefend", ["method=ere", "seed=0"], [0.1] * 10, [0.2] * 10)
    fresh, older = {"0": 1.0, "1": 0.0, "2": 0.0, "3plus": 0.0}, {"0": 0.5, "1": 0.25, "2": 0.25, "3plus": 0.0}
    rows = [json.loads(line) for line in (tmp_path / "1" / "metrics.jsonl").read_text().splitlines()]
    rows = [{**row, **{f"train/stale_{k}": v for k, v in (older if i == 9 else fresh).items()},
             "train/mean_age": 2.0 if i == 9 else 0.0} for i, row in enumerate(rows)]  # the last tenth is older
    rows.insert(4, {"train/frames": 4500.0, "train/mean_age": float("nan")})  # a batch that trained nothing
    (tmp_path / "1" / "metrics.jsonl").write_text("".join(json.dumps(row) + "\n" for row in rows))
    age = data_age(rows)
    assert list(age) == ["train/stale_0", "train/stale_1", "train/stale_2", "train/stale_3plus", "train/mean_age"]
    assert age["train/mean_age"] == (pytest.approx(0.2), 2.0)  # the NaN row is skipped, not averaged
    assert age["train/stale_0"] == (pytest.approx(0.95), 0.5) and age["train/stale_3plus"] == (0.0, 0.0)
    table = age_table(find_runs(tmp_path))
    assert "| game | setting | seed | age 0 % | age 1 % | age 2 % | age 3+ % | mean age | mean age, last tenth |" in table
    assert "| KickAndDefend | method=ere | 0 | 95 | 2 | 2 | 0 | 0.20 | 2.00 |" in table
    assert "method=ppo" not in table  # it logged no ages: no row
    assert "## Age of the trained data, per run" in write_report(tmp_path, tmp_path / "out")["markdown"].read_text()
