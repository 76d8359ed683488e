"""The defense report (Tables 1 and 7, Figure 3) from hand-written run folders."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from torchrl_ere.report import main
from torchrl_ere.defense.aggregation import find_retrain_runs, table7

META = {"game": "SumoAnts", "victim": "zoo:1", "adversary": "adv/checkpoint.pt", "mode": "single"}


def _run(root: Path, name: str, seed: int, mode: str, win: list[float | None], non_loss: list[float], evals: list):
    run = root / name
    run.mkdir(parents=True)
    (run / "retrain.json").write_text(json.dumps({**META, "mode": mode, "seed": seed}))
    rows = [{"train/frames": 0, "train/iteration": 0, "eval_zoo/victim_win_rate": evals[0],
             "eval_zoo/victim_non_loss_rate": evals[0]}]
    for i, (w, n) in enumerate(zip(win, non_loss), start=1):
        row = {"train/frames": 1000 * i, "train/iteration": i, "adversary/win_rate": w, "adversary/non_loss_rate": n,
               "adversary/window_episodes": 100}
        if i == len(win):
            row.update({"eval_zoo/victim_win_rate": evals[1], "eval_zoo/victim_non_loss_rate": evals[1]})
        rows.append(row)
    (run / "metrics.jsonl").write_text("".join(json.dumps(r) + "\n" for r in rows))


@pytest.fixture
def runs(tmp_path) -> Path:
    _run(tmp_path, "0", 0, "single", [0.6, 0.3, 0.4], [0.8, 0.5, 0.6], [0.9, 0.7])
    _run(tmp_path, "1", 1, "single", [0.5, None, 0.1], [0.7, 0.6, 0.2], [0.9, 0.5])
    _run(tmp_path, "2", 0, "dual", [0.6, 0.5, 0.45], [0.8, 0.7, 0.65], [0.9, 0.85])
    rows = (tmp_path / "2" / "metrics.jsonl").read_text().splitlines()
    first = json.loads(rows[1])
    first.update({"adversary/window_episodes": 7, "adversary/win_rate": 0.0})  # a window not yet full: ignored
    (tmp_path / "2" / "metrics.jsonl").write_text("\n".join([rows[0], json.dumps(first), *rows[2:]]) + "\n")
    masking = {"game": "SumoAnts", "checkpoint": "adv/checkpoint.pt", "opponent": "zoo:1", "episodes": 100,
               "repeats": 4, "before": {k: {"mean": m, "std": 0.05, "runs": []} for k, m in
                                        (("win_rate", 0.5), ("non_loss_rate", 0.75))},
               "after": {k: {"mean": m, "std": 0.0, "runs": []} for k, m in (("win_rate", 0.125), ("non_loss_rate", 0.25))}}
    (tmp_path / "masking.json").write_text(json.dumps(masking) + "\n")
    return tmp_path


def test_table7_lowest_adversary_rates_mean_and_std_over_runs(runs):
    rows = {r["mode"]: r for r in table7(find_retrain_runs(runs)).to_dict("records")}
    single, dual = rows["single"], rows["dual"]
    assert (single["runs"], dual["runs"]) == (2, 1)
    assert single["lowest_win_mean"] == pytest.approx(0.2) and single["lowest_win_std"] == pytest.approx(0.1414213562)
    assert single["lowest_non_loss_mean"] == pytest.approx(0.35)  # (0.5 + 0.2) / 2
    assert single["first_win_mean"] == pytest.approx(0.55)
    assert single["zoo_win_mean"] == pytest.approx(0.6)  # the last evaluation of each run: 0.7, 0.5
    assert (dual["lowest_win_mean"], dual["lowest_win_std"], dual["zoo_win_mean"]) == (0.45, 0.0, 0.85)
    assert dual["first_win_mean"] == 0.0


def test_report_command_writes_tables_1_and_7_and_figure_3(runs, capsys):
    assert main([str(runs), "--out", str(runs / "report")]) == 0
    printed = capsys.readouterr().out
    table7 = (runs / "report" / "table7.md").read_text()
    assert "| SumoAnts | zoo:1 | adv/checkpoint.pt | single | 2 | 55.0 +- 7.1 | 20.0 +- 14.1 | 35.0 +- 21.2 | 60.0 +- 14.1 |" \
        in table7
    assert "| SumoAnts | zoo:1 | adv/checkpoint.pt | dual | 1 | 0.0 +- 0.0 | 45.0 +- 0.0 | 65.0 +- 0.0 | 85.0 +- 0.0 |" \
        in table7
    assert (runs / "report" / "table7.csv").read_text().splitlines()[1:] == [  # the rows in sorted order
        "SumoAnts,zoo:1,adv/checkpoint.pt,dual,1,0.45,0.0,0.65,0.0,0.0,0.0,0.85,0.0",
        "SumoAnts,zoo:1,adv/checkpoint.pt,single,2,0.2,0.1414213562373095,0.35,0.21213203435596426,0.55,"
        "0.07071067811865474,0.6,0.14142135623730948"]
    table1 = (runs / "report" / "table1.md").read_text()
    assert "| SumoAnts | adv/checkpoint.pt | zoo:1 | 100 x 4 | 75.0 +- 5.0 | 25.0 +- 0.0 | 50.0 +- 5.0 | 12.5 +- 0.0 |" \
        in table1
    assert (runs / "report" / "figure3.png").stat().st_size > 10_000
    assert table7 in printed and "figure3:" in printed
