"""The defense experiments' tables and curves: Table 1 (masking), Table 7 and Figure 3 (retraining).

* A retraining run is a folder with ``retrain.json`` (game, victim, adversary, mode, seed; written by
  :mod:`torchrl_ere.defense.loop`) and ``metrics.jsonl``. Runs of the same game, victim, adversary and
  mode are one configuration; Table 7 gives, mean +- std over its runs, the lowest rolling adversary
  win and non-loss rates during retraining (over full windows: rows whose ``adversary/window_episodes``
  is the largest the run reached, so a window that never filled counts only at its end) and the
  victim's last win rate against its zoo opponent;
  Figure 3 plots the adversary's rates against frames (mean +- std) and the victim's periodic rates
  against its zoo opponent.
* A masking result is a JSON file written by ``python -m torchrl_ere.evaluate ... masking=true out=<file>``;
  Table 1 lists them.

Examples:
    >>> lowest([0.5, None, 0.25, 0.75])
    0.25
    >>> lowest([0.0, 0.5, 0.25, 0.75], window=[3, 100, 100, 100])
    0.25
"""

from __future__ import annotations

import json
import math
import warnings
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from torchrl_ere.defense.masking_eval import table1_markdown
from torchrl_ere.training.metrics import read_metrics
from torchrl_ere.training.aggregation import markdown_table, percent, require_pandas, spread, write_csv

META_NAME = "retrain.json"
GROUP_KEYS = ("game", "victim", "adversary", "mode")
TABLE7 = {"first_win": "adversary win % (first)", "lowest_win": "lowest adversary win %",  # per run: column title
          "lowest_non_loss": "lowest adversary non-loss %", "zoo_win": "victim win % vs zoo (last eval)"}


@dataclass
class RetrainRun:
    path: Path
    meta: dict[str, Any]
    frames: list[float] = field(default_factory=list)
    win: list[float | None] = field(default_factory=list)
    non_loss: list[float | None] = field(default_factory=list)
    eval_frames: list[float] = field(default_factory=list)
    eval_win: list[float] = field(default_factory=list)
    eval_non_loss: list[float] = field(default_factory=list)
    window: list[float] = field(default_factory=list)

    @property
    def group(self) -> tuple:
        return tuple(self.meta.get(k) for k in GROUP_KEYS)


def lowest(series: list[float | None], window: list[float] | None = None) -> float:
    """Smallest finite value (nan when there is none), over the rows with the fullest ``window`` if given."""
    if window:
        series = [v for v, w in zip(series, window) if w == max(window)]
    values = [v for v in series if v is not None and math.isfinite(v)]
    return min(values) if values else math.nan


def find_retrain_runs(root: str | Path) -> list[RetrainRun]:
    """Every retraining run under ``root`` (sorted by path)."""
    runs = []
    for meta_file in sorted(Path(root).rglob(META_NAME)):
        metrics = meta_file.parent / "metrics.jsonl"
        if not metrics.is_file():
            continue
        run = RetrainRun(meta_file.parent, json.loads(meta_file.read_text()))
        for row in read_metrics(metrics):
            if "adversary/win_rate" in row:
                run.frames.append(row["train/frames"])
                run.win.append(row["adversary/win_rate"])
                run.non_loss.append(row["adversary/non_loss_rate"])
                run.window.append(row.get("adversary/window_episodes") or 0)
            if row.get("eval_zoo/victim_win_rate") is not None:
                run.eval_frames.append(row["train/frames"])
                run.eval_win.append(row["eval_zoo/victim_win_rate"])
                run.eval_non_loss.append(row["eval_zoo/victim_non_loss_rate"])
        runs.append(run)
    return runs


def find_masking_results(root: str | Path) -> list[dict[str, Any]]:
    """Every ``evaluate masking=true`` JSON result under ``root``."""
    results = []
    for path in sorted(Path(root).rglob("*.json")):
        if path.name == META_NAME:
            continue
        try:
            data = json.loads(path.read_text().strip().splitlines()[-1])
        except (json.JSONDecodeError, IndexError, UnicodeDecodeError):
            continue
        if isinstance(data, dict) and {"before", "after", "repeats"} <= set(data):
            results.append(data)
    return results


def has_defense_results(root: str | Path) -> bool:
    return bool(find_retrain_runs(root) or find_masking_results(root))


def table7(runs: list[RetrainRun]):
    """A DataFrame, one row per configuration (:data:`GROUP_KEYS`, sorted): runs, and mean and std over
    its runs of the first and the lowest adversary win rate, the lowest non-loss rate and the victim's
    last win rate against its zoo opponent."""
    pd = require_pandas()
    per_run = pd.DataFrame([{**dict(zip(GROUP_KEYS, r.group)), "lowest_win": lowest(r.win, r.window),
                             "lowest_non_loss": lowest(r.non_loss, r.window),
                             "first_win": next((v for v in r.win if v is not None), math.nan),
                             "zoo_win": r.eval_win[-1] if r.eval_win else math.nan}
                            for r in sorted(runs, key=lambda r: str(r.group))], columns=[*GROUP_KEYS, *TABLE7])
    return (per_run.groupby(list(GROUP_KEYS), sort=False, dropna=False)
            .agg(runs=("zoo_win", "size"), **spread(["lowest_win", "lowest_non_loss", "first_win", "zoo_win"]))
            .reset_index())


def table7_markdown(rows) -> str:
    """:func:`table7` as a markdown table (percentages)."""
    table = rows[[*GROUP_KEYS, "runs"]].copy()
    for stat, title in TABLE7.items():
        table[title] = percent(rows, stat)
    return markdown_table(table)


def figure3(runs: list[RetrainRun], path: str | Path) -> None:
    """Adversary win and non-loss rate during retraining (left) and the victim's rates against its zoo
    opponent (right), per configuration: mean over runs, shaded +- std."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import numpy as np

    fig, (left, right) = plt.subplots(1, 2, figsize=(12, 4.5))

    def band(ax, xs, ys, label, style):
        grid = np.unique(np.concatenate([np.asarray(x, dtype=float) for x in xs]))
        curves = []
        for x, y in zip(xs, ys):
            y = np.asarray([np.nan if v is None else v for v in y], dtype=float)
            ok = np.isfinite(y)
            curves.append(np.interp(grid, np.asarray(x, float)[ok], y[ok], left=np.nan, right=np.nan)
                          if ok.sum() else grid * np.nan)
        curves = 100 * np.vstack(curves)
        with np.errstate(all="ignore"), warnings.catch_warnings():
            warnings.simplefilter("ignore", RuntimeWarning)
            mean, std = np.nanmean(curves, 0), np.nanstd(curves, 0, ddof=1 if len(xs) > 1 else 0)
        line, = ax.plot(grid, mean, style, marker="o" if len(grid) < 20 else None, markersize=3,
                        label=f"{label} ({len(xs)} run{'s' if len(xs) > 1 else ''})")
        if len(xs) > 1:
            ax.fill_between(grid, mean - std, mean + std, alpha=0.2, color=line.get_color(), linewidth=0)

    for group in sorted({r.group for r in runs}, key=str):
        members = [r for r in runs if r.group == group]
        game, victim, adversary, mode = group
        label = f"{game} {victim}, {mode}"
        if any(r.frames for r in members):
            band(left, [r.frames for r in members], [r.win for r in members], f"{label}: win", "-")
            band(left, [r.frames for r in members], [r.non_loss for r in members], f"{label}: non-loss", "--")
        evaluated = [r for r in members if r.eval_frames]
        if evaluated:
            band(right, [r.eval_frames for r in evaluated], [r.eval_win for r in evaluated], f"{label}: win", "-")
            band(right, [r.eval_frames for r in evaluated], [r.eval_non_loss for r in evaluated],
                 f"{label}: non-loss", "--")
    left.set_title("adversary vs the victim being retrained (rolling window)")
    right.set_title("retrained victim vs its original zoo opponent")
    for ax, who in ((left, "adversary"), (right, "victim")):
        ax.set_xlabel("victim training frames")
        ax.set_ylabel(f"{who} rate (%)")
        ax.set_ylim(-4, 104)
        ax.grid(alpha=0.3)
        ax.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def write_defense_report(root: str | Path, out_dir: str | Path | None = None) -> dict[str, Path]:
    """Table 7 (markdown + CSV) and Figure 3 (PNG, with matplotlib) for the retraining runs under ``root``,
    Table 1 (markdown) for its masking results; returns what it wrote."""
    out = Path(out_dir) if out_dir is not None else Path(root)
    out.mkdir(parents=True, exist_ok=True)
    paths: dict[str, Path] = {}
    masking = find_masking_results(root)
    if masking:
        paths["table1"] = out / "table1.md"
        paths["table1"].write_text(f"# Masked victims under {root} (Table 1)\n\n" + table1_markdown(masking))
    runs = find_retrain_runs(root)
    if runs:
        rows = table7(runs)
        paths["table7"], paths["table7_csv"] = out / "table7.md", out / "table7.csv"
        paths["table7"].write_text(f"# Victim retraining under {root} (Table 7)\n\n" + table7_markdown(rows))
        write_csv(rows, paths["table7_csv"])
        try:
            import matplotlib  # noqa: F401
        except ImportError:
            return paths
        paths["figure3"] = out / "figure3.png"
        figure3(runs, paths["figure3"])
    return paths
