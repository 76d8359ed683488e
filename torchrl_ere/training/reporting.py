"""Aggregate training runs into the paper's tables (Tables 5-11) and curves (Figures 2 and 11).

A run is a directory holding ``metrics.jsonl`` (written by the loop) and Hydra's
``.hydra/overrides.yaml``. Runs are grouped into configurations by their overrides minus ``seed``
(and Hydra's own); per configuration the summary gives mean +- std over seeds of the best and the
final win and non-loss rates (rolling over the last ``experiment.window`` episodes, as logged). The best
is taken over the rows whose window is full (at least ``window`` episodes finished so far), so a lucky
first batch of a few episodes is not a run's best; a run that never fills its window uses all rows.

The paper's layout (:func:`paper_tables`): rows = games (the paper's order), columns = settings (a
configuration's overrides minus ``env``, ``seed`` and ``sweep``, and minus what all runs share, so a
``sweep=table8`` multirun has the columns ppo, ere, necsa), one table per statistic: best win rate
(Table 5), best non-loss rate (Table 6), final win and final non-loss rates, and the paper's metric of
Tables 7-11 (win rate, non-loss rate in SumoAnts). Each cell: mean +- std over seeds, with the number
of seeds and the frames each run reached.

Final checkpoints evaluated with ``python -m torchrl_ere.evaluate ... out=<run dir>/eval<anything>.json``
get their own table (:func:`evaluation_table`): per game, setting and opponent, the outcomes pooled over
seeds with 95% Wilson intervals, the spread over seeds and each seed's win rate.
"""

from __future__ import annotations

import collections
import csv
import itertools
import math
import statistics
import warnings
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path

import json

import yaml

from torchrl_ere.training.config import method_label
from torchrl_ere.training.metrics import read_metrics, wilson_interval

CURVES = ("train/win_rate", "train/non_loss_rate")
GAME_ORDER = ("YouShallNotPassHumans", "KickAndDefend", "SumoAnts", "SumoHumans")  # the paper's rows
NON_LOSS_GAMES = ("SumoAnts",)  # where the paper's Tables 7-11 give the non-loss rate
SETTING_DROPS = ("seed", "env", "sweep")  # rows, spread and the preset are not columns
STATISTICS = (  # (title, statistic, metric or None for the paper's choice per game)
    ("Best win rate (%), Table 5", "best", "win"),
    ("Best non-loss rate (%), Table 6", "best", "non_loss"),
    ("Final win rate (%)", "final", "win"),
    ("Final non-loss rate (%)", "final", "non_loss"),
    ("Best win rate (%; non-loss rate in SumoAnts), Tables 7-11", "best", None),
)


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
    overrides: list[str] = field(default_factory=list)
    setting: str = ""
    """The overrides that tell this run's column apart; when none do, its method (:func:`method_of`)."""
    method: str | None = None
    """The run's method label (``ppo``, ``ere``, ``ere+guo``), from its saved config."""
    full_window: list[bool] = field(default_factory=list)
    """Per row: at least ``experiment.window`` episodes had finished (rows without episode counts: True)."""
    evaluations: list[dict] = field(default_factory=list)
    """``python -m torchrl_ere.evaluate`` results found in the run folder (:func:`read_evaluations`)."""

    def best(self, series: list[float]) -> float:
        values = [v for v in series if v is not None and math.isfinite(v)]
        full = [v for v, f in zip(series, self.full_window) if f and v is not None and math.isfinite(v)]
        return max(full or values) if values else math.nan

    def final(self, series: list[float]) -> float:
        values = [v for v in series if v is not None and math.isfinite(v)]
        return values[-1] if values else math.nan


def _label(overrides: list[str]) -> tuple[str, int | None]:
    """The run's overrides minus seed and Hydra's (sorted, joined; empty when none), and its seed."""
    seed, kept = None, []
    for item in overrides:
        key, _, value = item.partition("=")
        key = key.lstrip("+~")
        if key == "seed":
            seed = int(value)
        elif not key.startswith("hydra") and key not in ("resume", "resume_from"):
            kept.append(f"{key}={value}")
    return ",".join(sorted(kept)), seed


def method_of(config_file: Path) -> str | None:
    """The method label of a run (``ppo``, ``ere``, ``necsa``, ``guo``, ``ere+guo``) from its saved
    ``.hydra/config.yaml``, as training names it (:func:`~torchrl_ere.training.config.method_label`);
    None without a config."""
    if not config_file.is_file():
        return None
    cfg = yaml.safe_load(config_file.read_text()) or {}
    revision, objective = cfg.get("revision") or {}, cfg.get("objective") or {}
    return method_label(revision.get("name", "ere"), revision.get("mode", "two_case"), objective.get("name", "ppo"))


def _unnamed(run: Run) -> str:
    """The label of a run no override tells apart: its method (a lone run of the main job is ``ere``)."""
    return run.method or "(no overrides, no saved config)"


def _natural(path: Path) -> list:
    """Sort key putting job folders 2 before 10 (Hydra's job numbers: the sweep's launch order)."""
    return [int(part) if part.isdigit() else part for part in path.parts]


def _setting_parts(overrides: list[str]) -> list[str]:
    kept = []
    for item in overrides:
        key = item.partition("=")[0].lstrip("+~")
        if not key.startswith("hydra") and key not in (*SETTING_DROPS, "resume", "resume_from"):
            kept.append(item.lstrip("+~"))
    return kept


def _roots(root: str | Path | Sequence[str | Path]) -> list[Path]:
    roots = [Path(root)] if isinstance(root, (str, Path)) else [Path(r) for r in root]
    if not roots:
        raise FileNotFoundError("no run folders given")
    for r in roots:
        if not r.is_dir():
            raise FileNotFoundError(f"no such directory: {r}")
    return roots


def _per_game_keys(runs: list[Run], parts: list[list[str]]) -> set[str]:
    """Overrides that are fixed within each game but differ between games (e.g. each game's frame budget in
    a study run game by game): like ``env``, they belong to the row, not to a column."""
    values: dict[str, dict[str | None, set[str]]] = {}
    holders: collections.Counter[str] = collections.Counter()  # runs that set the key
    for run, p in zip(runs, parts):
        for item in p:
            key, _, value = item.partition("=")
            values.setdefault(key, {}).setdefault(run.game, set()).add(value)
            holders[key] += 1
    return {key for key, by_game in values.items()
            if holders[key] == len(runs) and all(len(v) == 1 for v in by_game.values())
            and len(set().union(*by_game.values())) > 1}


def find_runs(root: str | Path | Sequence[str | Path]) -> list[Run]:
    """Every run under ``root`` (a multirun directory, one run directory, or several of either: e.g. one
    sweep per game), folder by folder in launch order."""
    runs = []
    found = [m for r in _roots(root) for m in sorted(r.rglob("metrics.jsonl"), key=lambda m: _natural(m.relative_to(r)))]
    seen = collections.Counter(m.resolve() for m in found)
    twice = sorted({str(m.parent) for m in found if seen[m.resolve()] > 1})
    if twice:
        raise ValueError(f"run folders overlap: {', '.join(twice)} would be counted twice")
    for metrics in found:
        run_dir = metrics.parent
        overrides_file = run_dir / ".hydra" / "overrides.yaml"
        overrides = yaml.safe_load(overrides_file.read_text()) if overrides_file.is_file() else []
        label, seed = _label(overrides or [])
        rows = read_metrics(metrics)
        game, victim = _game_and_victim(run_dir / ".hydra" / "config.yaml")
        window = _window(run_dir / ".hydra" / "config.yaml")
        finished = itertools.accumulate(r.get("train/episodes", math.inf) for r in rows)
        runs.append(Run(run_dir, label, seed, [r.get("train/frames") for r in rows],
                        [r.get(CURVES[0]) for r in rows], [r.get(CURVES[1]) for r in rows], game, victim,
                        list(overrides or []), method=method_of(run_dir / ".hydra" / "config.yaml"),
                        full_window=[n >= window for n in finished], evaluations=read_evaluations(run_dir)))
    if not runs:
        raise FileNotFoundError(f"no training runs (metrics.jsonl) under {', '.join(map(str, _roots(root)))}")
    parts = [_setting_parts(r.overrides) for r in runs]
    per_game = _per_game_keys(runs, parts)
    parts = [[x for x in p if x.partition("=")[0] not in per_game] for p in parts]
    shared = set.intersection(*map(set, parts)) if len({tuple(p) for p in parts}) > 1 else set()
    for r, p in zip(runs, parts):
        r.setting = ",".join(x for x in p if x not in shared) or _unnamed(r)
    common = set.intersection(*(set(r.label.split(",")) for r in runs)) if len(runs) > 1 else set()
    if len({r.label for r in runs}) > 1:  # name configurations by what differs between them
        for r in runs:
            r.label = ",".join(p for p in r.label.split(",") if p not in common)
    for r in runs:
        r.label = r.label or _unnamed(r)
    return runs


EVALUATION_KEYS = ("episodes", "win_rate", "tie_rate", "loss_rate", "opponent", "adversary_deterministic")
OUTCOMES = {"win": "wins", "tie": "ties", "loss": "losses", "non_loss": "non_losses"}  # rate name: count name


def read_evaluations(run_dir: Path) -> list[dict]:
    """The evaluation results in ``run_dir``: every ``eval*.json`` holding one ``python -m
    torchrl_ere.evaluate`` result (masking results, which have ``repeats``, belong to the defense report).
    A file that is not such a JSON object is an error naming it, not a silently missing row."""
    found = []
    for path in sorted(Path(run_dir).glob("eval*.json")):
        try:
            result = json.loads(path.read_text())
        except (json.JSONDecodeError, UnicodeDecodeError) as err:
            raise ValueError(f"{path}: not an evaluation result (invalid JSON: {err})") from None
        if isinstance(result, dict) and "repeats" in result:
            continue
        missing = [k for k in EVALUATION_KEYS if not isinstance(result, dict) or k not in result]
        if missing:
            raise ValueError(f"{path}: not an evaluation result of python -m torchrl_ere.evaluate "
                             f"(missing {', '.join(missing)})")
        if not (isinstance(result["episodes"], int) and result["episodes"] >= 1):
            raise ValueError(f"{path}: episodes must be a positive integer, got {result['episodes']!r}")
        found.append({**result, "file": str(path)})
    return found


def _opponent(result: dict) -> str:
    flags = [f for f, key in (("masked", "opponent_masked"), ("deterministic", "opponent_deterministic"))
             if result.get(key)]
    return ", ".join([result["opponent"], *flags])


def evaluation_rows(runs: list[Run]) -> list[dict]:
    """Per (game, setting, opponent, adversary mode): seeds, episodes, the outcome counts pooled over
    seeds with 95% Wilson intervals, mean and std over seeds of each rate, and each seed's win rate."""
    groups: dict[tuple, list[tuple[Run, dict]]] = {}
    for run in runs:
        for result in run.evaluations:
            adversary = "deterministic" if result["adversary_deterministic"] else "stochastic"
            key = (result.get("game") or run.game or "unknown game", run.setting, _opponent(result), adversary)
            groups.setdefault(key, []).append((run, result))
    present = list(dict.fromkeys(key[0] for key in groups))
    order = {g: i for i, g in enumerate([g for g in GAME_ORDER if g in present] + [g for g in present if g not in GAME_ORDER])}
    rows = []
    for (game, setting, opponent, adversary), members in sorted(groups.items(), key=lambda kv: order[kv[0][0]]):
        episodes = [res["episodes"] for _, res in members]
        row = {"game": game, "setting": setting, "opponent": opponent, "adversary": adversary,
               "seeds": len(members), "episodes": sum(episodes)}
        for name, counted in OUTCOMES.items():
            rates = [res[f"{name}_rate"] if name != "non_loss" else res["win_rate"] + res["tie_rate"]
                     for _, res in members]
            count = sum(round(rate * n) for rate, n in zip(rates, episodes))
            row[counted] = count
            row[f"{name}_rate"] = count / row["episodes"]
            row[f"{name}_ci_low"], row[f"{name}_ci_high"] = wilson_interval(count, row["episodes"])
            row[f"{name}_seed_mean"], row[f"{name}_seed_std"] = _mean_std(rates)
        row["per_seed_win_rate"] = {str(run.seed): res["win_rate"] for run, res in members}
        rows.append(row)
    return rows


def evaluation_table(runs: list[Run]) -> str:
    """Markdown of :func:`evaluation_rows` (percentages); empty when no run has an evaluation."""
    rows = evaluation_rows(runs)
    if not rows:
        return ""

    def pooled(row, name):
        return (f"{100 * row[f'{name}_rate']:.1f} [{100 * row[f'{name}_ci_low']:.1f}, "
                f"{100 * row[f'{name}_ci_high']:.1f}]")

    lines = ["## Final checkpoints evaluated (python -m torchrl_ere.evaluate)", "",
             "pooled over seeds: % of all episodes [95% Wilson interval]; spread: mean +- std over seeds", "",
             "| game | setting | opponent | adversary | seeds | episodes | win % | win % over seeds | tie % | "
             "non-loss % | non-loss % over seeds | win % per seed |",
             "| --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- |"]
    for row in rows:
        per_seed = ", ".join(f"{seed}: {100 * rate:.1f}" for seed, rate in row["per_seed_win_rate"].items())
        lines.append(
            f"| {row['game']} | {row['setting']} | {row['opponent']} | {row['adversary']} | {row['seeds']} | "
            f"{row['episodes']} | {pooled(row, 'win')} | {100 * row['win_seed_mean']:.1f} +- "
            f"{100 * row['win_seed_std']:.1f} | {pooled(row, 'tie')} | {pooled(row, 'non_loss')} | "
            f"{100 * row['non_loss_seed_mean']:.1f} +- {100 * row['non_loss_seed_std']:.1f} | {per_seed} |")
    return "\n".join(lines) + "\n"


def write_evaluations_csv(rows: list[dict], path: Path) -> None:
    """:func:`evaluation_rows` as CSV (fractions; the per-seed win rates as ``seed:rate`` pairs)."""
    flat = [{**row, "per_seed_win_rate": " ".join(f"{k}:{v}" for k, v in row["per_seed_win_rate"].items())}
            for row in rows]
    write_csv(flat, path)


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


def _window(config_file: Path) -> int:
    """The rolling window of the logged rates (``experiment.window``; 100 when no config says)."""
    cfg = yaml.safe_load(config_file.read_text()) if config_file.is_file() else None
    return int(((cfg or {}).get("experiment") or {}).get("window") or 100)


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


def _fmt_frames(frames: list[float]) -> str:
    def one(n: float) -> str:
        return f"{n / 1e6:.1f}M" if n >= 1e6 else f"{n / 1e3:.1f}k" if n >= 1e4 else f"{n:.0f}"

    frames = [f for f in frames if f is not None and math.isfinite(f)]
    if not frames:
        return "no frames"
    lo, hi = min(frames), max(frames)
    return one(lo) if lo == hi else f"{one(lo)}-{one(hi)}"


def layout(runs: list[Run]) -> tuple[list[str], list[str], dict[tuple[str, str], dict]]:
    """``(games, settings, cells)``: the paper's rows and columns, and per (game, setting) the seeds, the
    frames each run reached and mean/std over seeds of the best and final win and non-loss rates."""
    present = list(dict.fromkeys(r.game or "unknown game" for r in runs))
    games = [g for g in GAME_ORDER if g in present] + [g for g in present if g not in GAME_ORDER]
    settings = list(dict.fromkeys(r.setting for r in runs))
    cells = {}
    for game in games:
        for setting in settings:
            group = [r for r in runs if (r.game or "unknown game") == game and r.setting == setting]
            if not group:
                continue
            cell = {"seeds": len(group), "frames": [r.final(r.frames) for r in group]}
            for metric in ("win", "non_loss"):
                for which in ("best", "final"):
                    cell[f"{which}_{metric}"] = _mean_std([getattr(r, which)(getattr(r, metric)) for r in group])
            cells[game, setting] = cell
    return games, settings, cells


def _headers(settings: list[str]) -> tuple[list[str], str]:
    """Column headers: the values alone when every setting is one ``key=value`` of the same key."""
    keys = {s.partition("=")[0] for s in settings}
    if len(keys) == 1 and all("=" in s and "," not in s for s in settings):
        return [s.partition("=")[2] for s in settings], next(iter(keys))
    return settings, "setting"


def paper_tables(runs: list[Run]) -> str:
    """The paper's tables (rows = games, columns = settings), one per statistic, as markdown."""
    games, settings, cells = layout(runs)
    headers, named = _headers(settings)
    out = []
    for title, which, metric in STATISTICS:
        lines = [f"### {title}", "",
                 f"rows: game; columns: {named}; cells: mean +- std over seeds [seeds, frames per run]", "",
                 "| game | " + " | ".join(headers) + " |", "| --- |" + " --- |" * len(headers)]
        for game in games:
            row = []
            for setting in settings:
                cell = cells.get((game, setting))
                if cell is None:
                    row.append("n/a")
                    continue
                chosen = metric or ("non_loss" if game in NON_LOSS_GAMES else "win")
                mean, std = cell[f"{which}_{chosen}"]
                value = "n/a" if math.isnan(mean) else f"{100 * mean:.1f} +- {100 * std:.1f}"
                row.append(f"{value} [{cell['seeds']}, {_fmt_frames(cell['frames'])}]")
            lines.append(f"| {game} | " + " | ".join(row) + " |")
        out.append("\n".join(lines))
    return "\n\n".join(out) + "\n"


def write_cells_csv(runs: list[Run], path: Path) -> None:
    """One row per (game, setting): seeds, frames and mean/std of every statistic (fractions, not %)."""
    _, _, cells = layout(runs)
    with open(path, "w", newline="") as f:
        writer = csv.writer(f)
        stats = [f"{w}_{m}" for m in ("win", "non_loss") for w in ("best", "final")]
        writer.writerow(["game", "setting", "seeds", "frames_min", "frames_max",
                         *(f"{s}_{x}" for s in stats for x in ("mean", "std"))])
        for (game, setting), cell in cells.items():
            frames = [v for v in cell["frames"] if v is not None and math.isfinite(v)] or [math.nan]
            writer.writerow([game, setting, cell["seeds"], min(frames), max(frames),
                             *(v for s in stats for v in cell[s])])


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


def report_markdown(runs: list[Run]) -> str:
    """The paper's tables, then one row per configuration, then the evaluations (if any)."""
    evaluations = evaluation_table(runs)
    return (f"## As the paper lays them out\n\n{paper_tables(runs)}\n"
            f"## Per configuration (all games)\n\n{to_markdown(summarise(runs))}"
            + (f"\n{evaluations}" if evaluations else ""))


def write_csv(rows: list[dict], path: Path) -> None:
    with open(path, "w", newline="") as f:
        writer = csv.DictWriter(f, fieldnames=list(rows[0]))
        writer.writeheader()
        writer.writerows(rows)


def curves_figure(runs: list[Run], metric: str = "win"):
    """The rolling win (or non-loss) rate per setting, one panel per game (Figures 2 and 11): mean over
    seeds, shaded mean +- std, the spread named in the legend.

    Each panel is titled with its game, victim(s) and metric; the y-range follows the data (low rates
    stay readable) and starts below 0 so a 0% curve shows above the axis.
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    if metric not in METRIC_NAMES:
        raise ValueError(f"metric must be one of {sorted(METRIC_NAMES)}, got {metric!r}")
    games, settings, _ = layout(runs)
    cols = min(2, len(games))
    rows = -(-len(games) // cols)
    fig, axes = plt.subplots(rows, cols, figsize=(7 * cols, 4.5 * rows), squeeze=False)
    for ax in axes.flat[len(games):]:
        ax.remove()
    for ax, game in zip(axes.flat, games):
        panel = [r for r in runs if (r.game or "unknown game") == game]
        _panel(ax, panel, [s for s in settings if any(r.setting == s for r in panel)], metric)
        victims = sorted({r.victim for r in panel if r.victim}) or ["unknown victim"]
        ax.set_title(f"{game} vs {'; '.join(victims)}: {METRIC_NAMES[metric]}")
    fig.tight_layout()
    return fig


def _panel(ax, runs: list[Run], settings: list[str], metric: str) -> None:
    import numpy as np

    top = 0.0
    styles, markers = ("-", "--", "-.", ":"), ("o", "s", "^", "D", "v", "P")
    for i, setting in enumerate(settings):
        group = [r for r in runs if r.setting == setting]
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
        # Curves that coincide (e.g. several at 0%) stay visible: each setting has its own dash and
        # marker, and the ones drawn first are wider, so later ones lie on top of them.
        line, = ax.plot(grid, mean, marker=markers[i % len(markers)] if len(grid) < 20 else None,
                        markersize=3 + 1.5 * (len(settings) - 1 - i), linestyle=styles[i % len(styles)],
                        linewidth=1.2 + 1.2 * (len(settings) - 1 - i), label=f"{setting} ({spread})", zorder=3 + i)
        if n > 1:
            ax.fill_between(grid, mean - std, mean + std, alpha=0.2, color=line.get_color(), linewidth=0)
        finite = (mean + (std if n > 1 else 0))[np.isfinite(mean)]
        top = max(top, float(finite.max()) if finite.size else 0.0)
    top = min(100.0, max(5.0, 1.1 * top))
    ax.set_ylim(-0.04 * top, top)
    ax.set_xlabel("environment frames")
    ax.set_ylabel(f"{METRIC_NAMES[metric]} (%)")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=7)


def plot_curves(runs: list[Run], path: Path, metric: str = "win") -> None:
    """Save :func:`curves_figure` as a PNG."""
    import matplotlib.pyplot as plt

    fig = curves_figure(runs, metric)
    fig.savefig(path, dpi=120)
    plt.close(fig)


def write_report(root: str | Path | Sequence[str | Path], out_dir: str | Path | None = None) -> dict[str, Path]:
    """The paper's tables and the per-configuration summary (markdown + CSV) and win / non-loss curves
    (PNG, when matplotlib is installed) for the runs under ``root`` (one folder or several, as
    :func:`find_runs`); returns what it wrote."""
    runs = find_runs(root)
    roots = _roots(root)
    if out_dir is None and len(roots) > 1:
        raise ValueError("a report over several run folders needs an output folder (out_dir)")
    out = Path(out_dir) if out_dir is not None else roots[0]
    out.mkdir(parents=True, exist_ok=True)
    rows = summarise(runs)
    paths = {"markdown": out / "report.md", "csv": out / "report.csv", "cells_csv": out / "report_cells.csv"}
    paths["markdown"].write_text(f"# Runs under {', '.join(map(str, roots))}\n\n" + report_markdown(runs))
    write_csv(rows, paths["csv"])
    write_cells_csv(runs, paths["cells_csv"])
    evaluations = evaluation_rows(runs)
    if evaluations:
        paths["evaluations_csv"] = out / "evaluations.csv"
        write_evaluations_csv(evaluations, paths["evaluations_csv"])
    try:
        import matplotlib  # noqa: F401
    except ImportError:
        return paths  # the caller says how to get the plots (PLOTS_HINT)
    paths.update(win_plot=out / "win_rate.png", non_loss_plot=out / "non_loss_rate.png")
    plot_curves(runs, paths["win_plot"], "win")
    plot_curves(runs, paths["non_loss_plot"], "non_loss")
    return paths
