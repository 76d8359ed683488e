"""Aggregate training runs into the paper's kind of table (Tables 5-6) and curves (Figure 2).

A run is a directory holding ``metrics.jsonl`` (written by the loop) and Hydra's
``.hydra/overrides.yaml``. Runs are grouped into configurations by their overrides minus ``seed``
(and Hydra's own); per configuration the table gives mean +- std over seeds of the best and the final
win and non-loss rates (rolling over the last ``experiment.window`` episodes, as logged).
"""

from __future__ import annotations

import csv
import math
import statistics
from dataclasses import dataclass, field
from pathlib import Path

import yaml

from torchrl_ere.training.metrics import read_metrics

CURVES = ("train/win_rate", "train/non_loss_rate")


@dataclass
class Run:
    path: Path
    label: str
    seed: int | None
    frames: list[float] = field(default_factory=list)
    win: list[float] = field(default_factory=list)
    non_loss: list[float] = field(default_factory=list)

    def best(self, series: list[float]) -> float:
        values = [v for v in series if v is not None and math.isfinite(v)]
        return max(values) if values else math.nan

    def final(self, series: list[float]) -> float:
        values = [v for v in series if v is not None and math.isfinite(v)]
        return values[-1] if values else math.nan


def _label(overrides: list[str]) -> tuple[str, int | None]:
    seed, kept = None, []
    for item in overrides:
        key, _, value = item.partition("=")
        key = key.lstrip("+~")
        if key == "seed":
            seed = int(value)
        elif not key.startswith("hydra") and key not in ("resume", "resume_from"):
            kept.append(f"{key}={value}")
    return (",".join(sorted(kept)) or "(defaults)"), seed


def find_runs(root: str | Path) -> list[Run]:
    """Every run under ``root`` (a multirun directory, or one run directory)."""
    root = Path(root)
    if not root.is_dir():
        raise FileNotFoundError(f"no such directory: {root}")
    runs = []
    for metrics in sorted(root.rglob("metrics.jsonl")):
        run_dir = metrics.parent
        overrides_file = run_dir / ".hydra" / "overrides.yaml"
        overrides = yaml.safe_load(overrides_file.read_text()) if overrides_file.is_file() else []
        label, seed = _label(overrides or [])
        rows = read_metrics(metrics)
        runs.append(Run(run_dir, label, seed, [r.get("train/frames") for r in rows],
                        [r.get(CURVES[0]) for r in rows], [r.get(CURVES[1]) for r in rows]))
    if not runs:
        raise FileNotFoundError(f"no training runs (metrics.jsonl) under {root}")
    common = set.intersection(*(set(r.label.split(",")) for r in runs)) if len(runs) > 1 else set()
    if len({r.label for r in runs}) > 1:  # name configurations by what differs between them
        for r in runs:
            r.label = ",".join(p for p in r.label.split(",") if p not in common) or "(defaults)"
    return runs


def _mean_std(values: list[float]) -> tuple[float, float]:
    values = [v for v in values if math.isfinite(v)]
    if not values:
        return math.nan, math.nan
    return statistics.fmean(values), statistics.stdev(values) if len(values) > 1 else 0.0


def summarise(runs: list[Run]) -> list[dict]:
    """One row per configuration: seeds and mean/std of best and final win and non-loss rates."""
    rows = []
    for label in sorted({r.label for r in runs}):
        group = [r for r in runs if r.label == label]
        row = {"config": label, "seeds": len(group)}
        for name, attr in (("win", "win"), ("non_loss", "non_loss")):
            for which in ("best", "final"):
                mean, std = _mean_std([getattr(r, which)(getattr(r, attr)) for r in group])
                row[f"{which}_{name}_mean"], row[f"{which}_{name}_std"] = mean, std
        rows.append(row)
    return rows


def to_markdown(rows: list[dict]) -> str:
    def cell(row, key):
        mean, std = row[f"{key}_mean"], row[f"{key}_std"]
        return "n/a" if math.isnan(mean) else f"{100 * mean:.1f} +- {100 * std:.1f}"

    lines = ["| config | seeds | best win % | final win % | best non-loss % | final non-loss % |",
             "| --- | --- | --- | --- | --- | --- |"]
    for row in rows:
        lines.append(f"| {row['config']} | {row['seeds']} | {cell(row, 'best_win')} | {cell(row, 'final_win')} | "
                     f"{cell(row, 'best_non_loss')} | {cell(row, 'final_non_loss')} |")
    return "\n".join(lines) + "\n"


def write_csv(rows: list[dict], path: Path) -> None:
    with open(path, "w", newline="") as f:
        writer = csv.DictWriter(f, fieldnames=list(rows[0]))
        writer.writeheader()
        writer.writerows(rows)


def plot_curves(runs: list[Run], path: Path, metric: str = "win") -> None:
    """Mean over seeds and min-max spread of the rolling win (or non-loss) rate per configuration."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import numpy as np

    fig, ax = plt.subplots(figsize=(7, 4.5))
    for label in sorted({r.label for r in runs}):
        group = [r for r in runs if r.label == label]
        grid = np.unique(np.concatenate([np.asarray(r.frames, dtype=float) for r in group]))
        curves = []
        for r in group:
            y = np.asarray([np.nan if v is None else v for v in getattr(r, metric)], dtype=float)
            x = np.asarray(r.frames, dtype=float)
            ok = np.isfinite(y)
            curves.append(np.interp(grid, x[ok], y[ok], left=np.nan, right=np.nan) if ok.any() else grid * np.nan)
        curves = np.vstack(curves)
        with np.errstate(all="ignore"):
            mean = np.nanmean(curves, 0)
        line, = ax.plot(grid, 100 * mean, label=f"{label} (n={len(group)})")
        if len(group) > 1:
            ax.fill_between(grid, 100 * np.nanmin(curves, 0), 100 * np.nanmax(curves, 0), alpha=0.2,
                            color=line.get_color())
    ax.set_xlabel("environment frames")
    ax.set_ylabel(f"{'win' if metric == 'win' else 'non-loss'} rate (%)")
    ax.set_ylim(0, 100)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def write_report(root: str | Path, out_dir: str | Path | None = None) -> dict[str, Path]:
    """Table (markdown + CSV) and win / non-loss curves (PNG) for the runs under ``root``."""
    runs = find_runs(root)
    out = Path(out_dir) if out_dir is not None else Path(root)
    out.mkdir(parents=True, exist_ok=True)
    rows = summarise(runs)
    paths = {"markdown": out / "report.md", "csv": out / "report.csv", "win_plot": out / "win_rate.png",
             "non_loss_plot": out / "non_loss_rate.png"}
    paths["markdown"].write_text(f"# Runs under {root}\n\n" + to_markdown(rows))
    write_csv(rows, paths["csv"])
    plot_curves(runs, paths["win_plot"], "win")
    plot_curves(runs, paths["non_loss_plot"], "non_loss")
    return paths
