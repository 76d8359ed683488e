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
import warnings
from dataclasses import dataclass, field
from pathlib import Path

import yaml

from torchrl_ere.training.metrics import read_metrics

CURVES = ("train/win_rate", "train/non_loss_rate")


PLOTS_HINT = 'plots skipped: matplotlib is not installed; get them with pip install "torchrl_ere[report]"'
METRIC_NAMES = {"win": "win rate", "non_loss": "non-loss rate"}


@dataclass
class Run:
    path: Path
    label: str
    seed: int | None
    frames: list[float] = field(default_factory=list)
    win: list[float] = field(default_factory=list)
    non_loss: list[float] = field(default_factory=list)
    game: str | None = None
    victim: str | None = None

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
        game, victim = _game_and_victim(run_dir / ".hydra" / "config.yaml")
        runs.append(Run(run_dir, label, seed, [r.get("train/frames") for r in rows],
                        [r.get(CURVES[0]) for r in rows], [r.get(CURVES[1]) for r in rows], game, victim))
    if not runs:
        raise FileNotFoundError(f"no training runs (metrics.jsonl) under {root}")
    common = set.intersection(*(set(r.label.split(",")) for r in runs)) if len(runs) > 1 else set()
    if len({r.label for r in runs}) > 1:  # name configurations by what differs between them
        for r in runs:
            r.label = ",".join(p for p in r.label.split(",") if p not in common) or "(defaults)"
    return runs


def _game_and_victim(config_file: Path) -> tuple[str | None, str | None]:
    """The run's game and victim (with its settings) from Hydra's saved config, if there is one."""
    if not config_file.is_file():
        return None, None
    cfg = yaml.safe_load(config_file.read_text()) or {}
    victim = cfg.get("victim") or {}
    spec = victim.get("spec")
    if spec is not None:
        spec += "".join(f", {flag}" for flag in ("masked", "deterministic") if victim.get(flag))
    return (cfg.get("env") or {}).get("name"), spec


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


def curves_figure(runs: list[Run], metric: str = "win"):
    """The rolling win (or non-loss) rate per configuration: mean over seeds, shaded mean +- std.

    Titled with the game(s), victim(s) and metric; the y-range follows the data (low rates stay
    readable) and starts below 0 so a 0% curve shows above the axis.
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import numpy as np

    if metric not in METRIC_NAMES:
        raise ValueError(f"metric must be one of {sorted(METRIC_NAMES)}, got {metric!r}")
    fig, ax = plt.subplots(figsize=(7, 4.5))
    top = 0.0
    for label in sorted({r.label for r in runs}):
        group = [r for r in runs if r.label == label]
        grid = np.unique(np.concatenate([np.asarray(r.frames, dtype=float) for r in group]))
        curves = []
        for r in group:
            y = np.asarray([np.nan if v is None else v for v in getattr(r, metric)], dtype=float)
            x = np.asarray(r.frames, dtype=float)
            ok = np.isfinite(y)
            curves.append(np.interp(grid, x[ok], y[ok], left=np.nan, right=np.nan) if ok.any() else grid * np.nan)
        curves = 100 * np.vstack(curves)
        with np.errstate(all="ignore"), warnings.catch_warnings():
            warnings.simplefilter("ignore", RuntimeWarning)  # all-NaN columns: nothing to draw there
            mean, std = np.nanmean(curves, 0), np.nanstd(curves, 0, ddof=1 if len(group) > 1 else 0)
        n = len(group)
        spread = f"mean +- std over {n} seeds" if n > 1 else "1 seed"
        line, = ax.plot(grid, mean, marker="o" if len(grid) < 20 else None, markersize=3, label=f"{label} ({spread})",
                        zorder=3)
        if n > 1:
            ax.fill_between(grid, mean - std, mean + std, alpha=0.2, color=line.get_color(), linewidth=0)
        finite = (mean + (std if n > 1 else 0))[np.isfinite(mean)]
        top = max(top, float(finite.max()) if finite.size else 0.0)
    top = min(100.0, max(5.0, 1.1 * top))
    ax.set_ylim(-0.04 * top, top)
    ax.set_xlabel("environment frames")
    ax.set_ylabel(f"{METRIC_NAMES[metric]} (%)")
    games = sorted({r.game for r in runs if r.game}) or ["unknown game"]
    victims = sorted({r.victim for r in runs if r.victim}) or ["unknown victim"]
    ax.set_title(f"{', '.join(games)} vs {'; '.join(victims)}: {METRIC_NAMES[metric]}")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=7)
    fig.tight_layout()
    return fig


def plot_curves(runs: list[Run], path: Path, metric: str = "win") -> None:
    """Save :func:`curves_figure` as a PNG."""
    import matplotlib.pyplot as plt

    fig = curves_figure(runs, metric)
    fig.savefig(path, dpi=120)
    plt.close(fig)


def write_report(root: str | Path, out_dir: str | Path | None = None) -> dict[str, Path]:
    """Table (markdown + CSV) and win / non-loss curves (PNG, when matplotlib is installed) for the
    runs under ``root``; returns what it wrote."""
    runs = find_runs(root)
    out = Path(out_dir) if out_dir is not None else Path(root)
    out.mkdir(parents=True, exist_ok=True)
    rows = summarise(runs)
    paths = {"markdown": out / "report.md", "csv": out / "report.csv"}
    paths["markdown"].write_text(f"# Runs under {root}\n\n" + to_markdown(rows))
    write_csv(rows, paths["csv"])
    try:
        import matplotlib  # noqa: F401
    except ImportError:
        return paths  # the caller says how to get the plots (PLOTS_HINT)
    paths.update(win_plot=out / "win_rate.png", non_loss_plot=out / "non_loss_rate.png")
    plot_curves(runs, paths["win_plot"], "win")
    plot_curves(runs, paths["non_loss_plot"], "non_loss")
    return paths
