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

Finding runs needs only the core install; the tables are pandas DataFrames, grouped and aggregated by
pandas (the ``report`` extra, :func:`require_pandas`), written as markdown and CSV.
"""

from __future__ import annotations

import collections
import itertools
import json
import math
import statistics
import warnings
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path

import yaml
from hydra.core.override_parser.overrides_parser import OverridesParser
from hydra.errors import HydraException

from torchrl_ere.ere.config import RevisionConfig
from torchrl_ere.training.config import method_label
from torchrl_ere.training.metrics import read_metrics, wilson_interval
from torchrl_ere.training.objectives import ObjectiveConfig
from torchrl_ere.training.resume import resumable

CURVES = ("train/win_rate", "train/non_loss_rate")
GAME_ORDER = ("YouShallNotPassHumans", "KickAndDefend", "SumoAnts", "SumoHumans")  # the paper's rows
NON_LOSS_GAMES = ("SumoAnts",)  # where the paper's Tables 7-11 give the non-loss rate
UNKNOWN_GAME = "unknown game"
SETTING_DROPS = ("seed", "env", "sweep")  # rows, spread and the preset are not columns
BUDGET_KEY = "experiment.total_frames"  # a resumable key that still tells configurations apart
RUN_STATS = ("best_win", "final_win", "best_non_loss", "final_non_loss")  # per run, then mean +- std over seeds
STATISTICS = (  # (title, statistic, metric or None for the paper's choice per game)
    ("Best win rate (%), Table 5", "best", "win"),
    ("Best non-loss rate (%), Table 6", "best", "non_loss"),
    ("Final win rate (%)", "final", "win"),
    ("Final non-loss rate (%)", "final", "non_loss"),
    ("Best win rate (%; non-loss rate in SumoAnts), Tables 7-11", "best", None),
)


PANDAS_HINT = 'the report needs pandas: pip install "torchrl_ere[report]"'
PLOTS_HINT = 'plots skipped: matplotlib is not installed; get them with pip install "torchrl_ere[report]"'
METRIC_NAMES = {"win": "win rate", "non_loss": "non-loss rate"}


def require_pandas():
    """The ``pandas`` module (the ``report`` extra), or an ImportError that says how to install it."""
    try:
        import pandas
    except ImportError:
        raise ImportError(PANDAS_HINT) from None
    return pandas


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
    age: dict[str, tuple[float, float]] = field(default_factory=dict)
    """The age of the data it trained on, as the loop logged it (:func:`data_age`): ``(run, last tenth)``."""

    def best(self, series: list[float]) -> float:
        values = [v for v in series if v is not None and math.isfinite(v)]
        full = [v for v, f in zip(series, self.full_window) if f and v is not None and math.isfinite(v)]
        return max(full or values) if values else math.nan

    def final(self, series: list[float]) -> float:
        values = [v for v in series if v is not None and math.isfinite(v)]
        return values[-1] if values else math.nan


def _choices(run_dir: Path, parser: OverridesParser) -> tuple[list[str], list[tuple[str, str]], int | None]:
    """A run's saved overrides through Hydra's parser: the lines as saved, the ``(key, "key=value")`` pairs
    that choose its configuration (a deletion is ``~key``) and its seed.

    A key a resume changed (``resumes.jsonl``) counts at its last value: a run started at 2.5M frames and
    continued to 5M is a 5M-frame run. Hydra's own overrides are left out, and so are the keys a resume may
    change (:func:`~torchrl_ere.training.resume.resumable`: threads, checkpoint cadence, logger, ...), which
    change nothing trained, except the budget ``experiment.total_frames``: a swept budget stays a column.
    """
    overrides_file = run_dir / ".hydra" / "overrides.yaml"
    lines = list((yaml.safe_load(overrides_file.read_text()) if overrides_file.is_file() else None) or [])
    try:
        parsed = parser.parse_overrides(lines)
    except HydraException as err:
        raise ValueError(f"{overrides_file}: not Hydra overrides ({err})") from None
    resumed = _resumed_values(run_dir)
    seed, kept = None, []
    for override in parsed:
        key = override.key_or_group if override.package is None else f"{override.key_or_group}@{override.package}"
        if override.key_or_group == "seed":
            seed = int(override.value())
        elif not override.is_hydra_override() and (key == BUDGET_KEY or not resumable(key)):
            if override.is_delete() and override.value() is None:
                kept.append((key, f"~{key}"))
            else:
                kept.append((key, f"{key}={resumed[key] if key in resumed else override.get_value_string()}"))
    return lines, kept, seed


def _resumed_values(run_dir: Path) -> dict[str, str]:
    """The keys the run's resumes changed (``resumes.jsonl``, :func:`~torchrl_ere.training.resume.record_resume`)
    at their last values."""
    path = run_dir / "resumes.jsonl"
    values: dict[str, str] = {}
    for line in (path.read_text().splitlines() if path.is_file() else []):
        if line.strip():
            values.update({k: str(new) for k, (_, new) in json.loads(line).get("changes", {}).items()})
    return values


def _joined(pairs) -> str:
    return ",".join(text for _, text in pairs)


def _saved_config(run_dir: Path) -> dict:
    """The run's ``.hydra/config.yaml`` (empty when it has none), read once for all the report takes from it."""
    config_file = run_dir / ".hydra" / "config.yaml"
    return (yaml.safe_load(config_file.read_text()) if config_file.is_file() else None) or {}


def method_of(cfg: dict) -> str | None:
    """The method label of a run (``ppo``, ``ere``, ``necsa``, ``guo``, ``ere+guo``) from its saved config
    (:func:`_saved_config`), as training names it (:func:`~torchrl_ere.training.config.method_label`);
    None without a config."""
    if not cfg:
        return None
    revision, objective = cfg.get("revision") or {}, cfg.get("objective") or {}
    return method_label(revision.get("name", RevisionConfig.name), revision.get("mode", RevisionConfig.mode),
                        objective.get("name", ObjectiveConfig.name))


def _game_and_victim(cfg: dict) -> tuple[str | None, str | None]:
    """The run's game and victim (with its settings) from its saved config."""
    victim = cfg.get("victim") or {}
    spec = victim.get("spec")
    if spec is not None:
        spec += "".join(f", {flag}" for flag in ("masked", "deterministic") if victim.get(flag))
    return (cfg.get("env") or {}).get("name"), spec


def _unnamed(run: Run) -> str:
    """The label of a run no override tells apart: its method (a lone run of the main job is ``ere``)."""
    return run.method or "(no overrides, no saved config)"


def _natural(path: Path) -> list:
    """Sort key putting job folders 2 before 10 (Hydra's job numbers: the sweep's launch order)."""
    return [int(part) if part.isdigit() else part for part in path.parts]


def _roots(root: str | Path | Sequence[str | Path]) -> list[Path]:
    roots = [Path(root)] if isinstance(root, (str, Path)) else [Path(r) for r in root]
    if not roots:
        raise FileNotFoundError("no run folders given")
    for r in roots:
        if not r.is_dir():
            raise FileNotFoundError(f"no such directory: {r}")
    return roots


def _per_game_keys(runs: list[Run], parts: list[list[tuple[str, str]]]) -> set[str]:
    """Overrides that are fixed within each game but differ between games (e.g. each game's frame budget in
    a study run game by game): like ``env``, they belong to the row, not to a column."""
    values: dict[str, dict[str | None, set[str]]] = {}
    holders: collections.Counter[str] = collections.Counter()  # runs that set the key
    for run, p in zip(runs, parts):
        for key, text in p:
            values.setdefault(key, {}).setdefault(run.game, set()).add(text)
            holders[key] += 1
    return {key for key, by_game in values.items()
            if holders[key] == len(runs) and all(len(v) == 1 for v in by_game.values())
            and len(set().union(*by_game.values())) > 1}


def find_runs(root: str | Path | Sequence[str | Path]) -> list[Run]:
    """Every run under ``root`` (a multirun directory, one run directory, or several of either: e.g. one
    sweep per game), folder by folder in launch order."""
    runs, choices, parser = [], [], OverridesParser.create()
    found = [m for r in _roots(root) for m in sorted(r.rglob("metrics.jsonl"), key=lambda m: _natural(m.relative_to(r)))]
    seen = collections.Counter(m.resolve() for m in found)
    twice = sorted({str(m.parent) for m in found if seen[m.resolve()] > 1})
    if twice:
        raise ValueError(f"run folders overlap: {', '.join(twice)} would be counted twice")
    for metrics in found:
        run_dir = metrics.parent
        overrides, kept, seed = _choices(run_dir, parser)
        cfg = _saved_config(run_dir)
        rows = read_metrics(metrics)
        game, victim = _game_and_victim(cfg)
        window = int((cfg.get("experiment") or {}).get("window") or 100)
        finished = itertools.accumulate(r.get("train/episodes", math.inf) for r in rows)
        runs.append(Run(run_dir, "", seed, [r.get("train/frames") for r in rows],
                        [r.get(CURVES[0]) for r in rows], [r.get(CURVES[1]) for r in rows], game, victim,
                        overrides, method=method_of(cfg),
                        full_window=[n >= window for n in finished], evaluations=read_evaluations(run_dir),
                        age=data_age(rows)))
        choices.append(kept)
    if not runs:
        raise FileNotFoundError(f"no training runs (metrics.jsonl) under {', '.join(map(str, _roots(root)))}")
    parts = [[(key, text) for key, text in kept if key not in SETTING_DROPS] for kept in choices]
    per_game = _per_game_keys(runs, parts)
    parts = [[(key, text) for key, text in p if key not in per_game] for p in parts]
    shared = set.intersection(*map(set, parts)) if len({tuple(p) for p in parts}) > 1 else set()
    labels = [sorted(kept, key=lambda pair: pair[1]) for kept in choices]  # a configuration: its overrides in any order
    common = set.intersection(*map(set, labels)) if len({_joined(lab) for lab in labels}) > 1 else set()
    for r, p, lab in zip(runs, parts, labels):  # name columns and configurations by what differs between them
        r.setting = _joined(x for x in p if x not in shared) or _unnamed(r)
        r.label = _joined(x for x in lab if x not in common) or _unnamed(r)
    return runs


AGE_SHARE = "train/stale_"  # + "<k>": the share of trained steps collected k policy updates earlier
AGE_MEAN = "train/mean_age"


def data_age(rows: list[dict]) -> dict[str, tuple[float, float]]:
    """Each age-of-data metric a run logged (``train/stale_<k>``: the share of its trained steps collected
    ``k`` policy updates before the update that used them; ``train/mean_age``), averaged over its iterations
    and over their last tenth: ``{key: (run, last tenth)}``, in the order the loop logs them."""
    keys = [k for k in dict.fromkeys(k for r in rows for k in r) if k.startswith(AGE_SHARE) or k == AGE_MEAN]
    last = rows[-max(1, len(rows) // 10):]

    def mean(some: list[dict], key: str) -> float:
        values = [r[key] for r in some if isinstance(r.get(key), (int, float)) and math.isfinite(r[key])]
        return statistics.fmean(values) if values else math.nan

    return {key: (mean(rows, key), mean(last, key)) for key in keys}


def age_table(runs: list[Run]) -> str:
    """Markdown, one row per run that logged the age of its trained data (:func:`data_age`), games in the
    paper's order; empty when none did."""
    aged = [r for r in runs if r.age]
    if not aged:
        return ""
    keys = list(dict.fromkeys(k for r in aged for k in r.age))
    shares = [k for k in keys if k.startswith(AGE_SHARE)]
    rank = {game: i for i, game in enumerate(_ordered_games(r.game or UNKNOWN_GAME for r in aged))}
    column = {setting: i for i, setting in enumerate(dict.fromkeys(r.setting for r in aged))}
    aged.sort(key=lambda r: (rank[r.game or UNKNOWN_GAME], column[r.setting], r.seed is None, r.seed or 0))
    head = ["game", "setting", "seed", *(f"age {k.removeprefix(AGE_SHARE).replace('plus', '+')} %"
                                        for k in shares), "mean age", "mean age, last tenth"]
    cells = []
    for r in aged:
        row = [r.game or UNKNOWN_GAME, r.setting, str(r.seed)]
        row += [f"{100 * r.age[k][0]:.0f}" if k in r.age and math.isfinite(r.age[k][0]) else "-" for k in shares]
        row += [f"{r.age[AGE_MEAN][i]:.2f}" if AGE_MEAN in r.age and math.isfinite(r.age[AGE_MEAN][i]) else "-"
                for i in (0, 1)]
        cells.append(row)
    return ("## Age of the trained data, per run\n\nage k %: the share of the trained steps collected k policy "
            "updates before the update that trained on them; mean age: in updates. Means over the run's iterations "
            "(and over their last tenth). PPO trains on the batch it just collected (age 0); ERE holds unfinished "
            "episodes until they end.\n\n" + markdown_table(require_pandas().DataFrame(cells, columns=head)))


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


def _mean(values) -> float:
    values = [v for v in values if math.isfinite(v)]
    return statistics.fmean(values) if values else math.nan


def _std(values) -> float:
    values = [v for v in values if math.isfinite(v)]
    if not values:
        return math.nan
    return statistics.stdev(values) if len(values) > 1 else 0.0


def spread(columns: Sequence[str] | dict[str, str]) -> dict[str, tuple]:
    """Named aggregations for ``groupby(...).agg(**spread(...))``: ``<name>_mean`` and ``<name>_std`` of each
    column (``{name: column}``, or the columns' own names) over its finite values, std 0 for one value and
    nan for none. Computed by :mod:`statistics`, exactly rounded: pandas' own running sums can differ in the
    last digit, which the CSVs show."""
    named = columns if isinstance(columns, dict) else {column: column for column in columns}
    return {f"{name}_{stat}": (column, how) for name, column in named.items()
            for stat, how in (("mean", _mean), ("std", _std))}


def percent(frame, stat: str) -> list[str]:
    """Each row's ``<stat>_mean`` and ``<stat>_std`` as ``mean +- std`` in percent (``n/a`` without a mean)."""
    return ["n/a" if math.isnan(mean) else f"{100 * mean:.1f} +- {100 * std:.1f}"
            for mean, std in zip(frame[f"{stat}_mean"], frame[f"{stat}_std"])]


def markdown_table(frame) -> str:
    """``frame``'s columns and rows as a markdown table (pandas' own ``to_markdown`` needs ``tabulate``)."""
    lines = ["| " + " | ".join(map(str, frame.columns)) + " |", "|" + " --- |" * len(frame.columns)]
    lines += ["| " + " | ".join(map(str, row)) + " |" for row in frame.itertuples(index=False)]
    return "\n".join(lines) + "\n"


def write_csv(frame, path: Path) -> None:
    """``frame`` as CSV, as the :mod:`csv` module writes it (``nan`` for a missing number, CRLF lines)."""
    frame.to_csv(path, index=False, na_rep="nan", lineterminator="\r\n")


def _ordered_games(games) -> list[str]:
    """The games present: the paper's rows first, in its order, then the others as they come."""
    present = list(dict.fromkeys(games))
    return [g for g in GAME_ORDER if g in present] + [g for g in present if g not in GAME_ORDER]


def evaluation_rows(runs: list[Run]):
    """A DataFrame, one row per (game, setting, opponent, adversary mode): seeds, episodes, the outcome counts
    pooled over seeds with 95% Wilson intervals, mean and std over seeds of each rate, and each seed's win
    rate; empty when no run has an evaluation."""
    pd = require_pandas()
    keys, results = ["game", "setting", "opponent", "adversary"], []
    for run in runs:
        for res in run.evaluations:
            rates = {name: res[f"{name}_rate"] for name in ("win", "tie", "loss")}
            rates["non_loss"] = rates["win"] + rates["tie"]
            results.append({"game": res.get("game") or run.game or UNKNOWN_GAME, "setting": run.setting,
                            "opponent": _opponent(res),
                            "adversary": "deterministic" if res["adversary_deterministic"] else "stochastic",
                            "seed": str(run.seed), "episodes": res["episodes"],
                            **{f"{name}_rate": rate for name, rate in rates.items()},
                            **{OUTCOMES[name]: round(rate * res["episodes"]) for name, rate in rates.items()}})
    if not results:
        return pd.DataFrame()
    rows = pd.DataFrame(results).groupby(keys, sort=False).agg(
        seeds=("seed", "size"), episodes=("episodes", "sum"), seed_list=("seed", list), win_list=("win_rate", list),
        **{counted: (counted, "sum") for counted in OUTCOMES.values()},
        **spread({f"{name}_seed": f"{name}_rate" for name in OUTCOMES}))
    columns = ["seeds", "episodes"]
    for name, counted in OUTCOMES.items():
        rows[f"{name}_rate"] = rows[counted] / rows["episodes"]
        rows[[f"{name}_ci_low", f"{name}_ci_high"]] = [wilson_interval(count, n)
                                                       for count, n in zip(rows[counted], rows["episodes"])]
        columns += [counted, *(f"{name}_{x}" for x in ("rate", "ci_low", "ci_high", "seed_mean", "seed_std"))]
    rows["per_seed_win_rate"] = [dict(zip(seeds, wins)) for seeds, wins in zip(rows.seed_list, rows.win_list)]
    rank = {game: i for i, game in enumerate(_ordered_games(rows.index.get_level_values("game")))}
    return (rows[[*columns, "per_seed_win_rate"]].reset_index()
            .sort_values("game", key=lambda games: games.map(rank), kind="stable", ignore_index=True))


def evaluation_table(runs: list[Run]) -> str:
    """Markdown of :func:`evaluation_rows` (percentages); empty when no run has an evaluation."""
    rows = evaluation_rows(runs)
    if rows.empty:
        return ""

    def pooled(name):
        return [f"{100 * rate:.1f} [{100 * low:.1f}, {100 * high:.1f}]" for rate, low, high in
                zip(rows[f"{name}_rate"], rows[f"{name}_ci_low"], rows[f"{name}_ci_high"])]

    table = rows[["game", "setting", "opponent", "adversary", "seeds", "episodes"]].copy()
    table["win %"], table["win % over seeds"] = pooled("win"), percent(rows, "win_seed")
    table["tie %"], table["non-loss %"] = pooled("tie"), pooled("non_loss")
    table["non-loss % over seeds"] = percent(rows, "non_loss_seed")
    table["win % per seed"] = [", ".join(f"{seed}: {100 * rate:.1f}" for seed, rate in per_seed.items())
                               for per_seed in rows["per_seed_win_rate"]]
    return ("## Final checkpoints evaluated (python -m torchrl_ere.evaluate)\n\n"
            "pooled over seeds: % of all episodes [95% Wilson interval]; spread: mean +- std over seeds\n\n"
            + markdown_table(table))


#: When a study says that a setting beats its baseline on a game (or over games): decided before the runs end.
DECISION_RULE = ("a setting beats the baseline on a game when the 95% stratified-bootstrap interval of the "
                 "probability of improvement P(setting > baseline), over seeds of the final evaluation rate "
                 "(the paper's metric), lies above 0.5; it is beaten when the interval lies below 0.5; otherwise "
                 "the two are not separated. Over games: the same, with each game's seeds resampled within that game. "
                 "No verdict below 5 seeds per method and game: a percentile bootstrap over 3 seeds has at most 10 "
                 "distinct resamples and its intervals are too narrow")
MIN_SEEDS = 5  # per method and game, for a verdict


def final_scores(runs: list[Run]) -> dict[tuple[str, str], dict[int | None, float]]:
    """``(game, setting) -> {seed: rate}``: each run's final evaluation in the paper's metric for its game
    (non-loss rate in SumoAnts, else win rate), its stochastic evaluations pooled by episodes."""
    scores: dict[tuple[str, str], dict] = collections.defaultdict(dict)
    for run in runs:
        results = [r for r in run.evaluations if not r["adversary_deterministic"]]
        if not results:
            continue
        game = results[0].get("game") or run.game or UNKNOWN_GAME
        rate = (lambda r: r["win_rate"] + r["tie_rate"]) if game in NON_LOSS_GAMES else (lambda r: r["win_rate"])
        episodes = sum(r["episodes"] for r in results)
        scores[game, run.setting][run.seed] = sum(rate(r) * r["episodes"] for r in results) / episodes
    return dict(scores)


def interval_estimates(runs: list[Run], baseline: str = "ppo", reps: int = 50_000) -> list[dict]:
    """Per game and over games, every setting against ``baseline`` (a setting, or the one setting of a
    method's runs) on the final evaluation
    (:func:`final_scores`): IQM and mean over seeds with stratified-bootstrap 95% intervals, the probability
    of improvement with its interval, the Welch difference of means (exact df) and the
    :data:`DECISION_RULE`'s verdict. Empty when ``baseline`` has no evaluated runs."""
    from torchrl_ere import statistics as st

    named = {r.setting for r in runs if baseline in (r.setting, r.method) or r.setting == f"method={baseline}"}
    if len(named) != 1:
        return []
    baseline = named.pop()
    scores = final_scores(runs)
    games = _ordered_games({g for g, _ in scores})
    settings = list(dict.fromkeys(s for _, s in scores if s != baseline))
    rows = []
    for setting in settings:
        pairs = [g for g in games if (g, setting) in scores and (g, baseline) in scores]
        for name, chosen in [*((g, [g]) for g in pairs), *([("all games", pairs)] if len(pairs) > 1 else [])]:
            x = [list(scores[g, setting].values()) for g in chosen]
            y = [list(scores[g, baseline].values()) for g in chosen]
            p = st.improvement_interval(x, y, reps=reps)
            row = {"game": name, "setting": setting, "baseline": baseline, "seeds": [len(v) for v in x],
                   "baseline_seeds": [len(v) for v in y], "setting_scores": x, "baseline_scores": y,
                   **{f"{who}_{k}": v for who, data in (("setting", x), ("baseline", y))
                      for k, v in st.aggregate_intervals(data, reps=reps).items()},
                   "probability_of_improvement": p,
                   "verdict": ("has too few seeds for a verdict against" if min(map(len, x + y)) < MIN_SEEDS
                               else "beats" if p["low"] > 0.5 else "is beaten by" if p["high"] < 0.5
                               else "is not separated from")}
            if len(chosen) == 1 and min(len(x[0]), len(y[0])) > 1:
                row["welch_difference"] = st.welch(y[0], x[0])
            rows.append(row)
    return rows


def interval_table(rows: list[dict]) -> str:
    """Markdown of :func:`interval_estimates` (percentages); empty without rows."""
    if not rows:
        return ""

    def ci(d, scale=100.0):
        return f"{scale * d['value']:.1f} [{scale * d['low']:.1f}, {scale * d['high']:.1f}]"

    def ci2(d):
        return f"{d['value']:.2f} [{d['low']:.2f}, {d['high']:.2f}]"

    lines = ["| game | setting vs baseline | seeds | IQM % | baseline IQM % | mean % | baseline mean % | "
             "P(setting > baseline) | mean difference [Welch 95%, df] | verdict |", "|" + " --- |" * 10]
    for r in rows:
        w = r.get("welch_difference")
        welch = (f"{100 * w['difference']:+.1f} [{100 * w['ci'][0]:+.1f}, {100 * w['ci'][1]:+.1f}], df {w['df']:.2f}"
                 if w else "-")
        lines.append(f"| {r['game']} | {r['setting']} vs {r['baseline']} | {sum(r['seeds'])} vs {sum(r['baseline_seeds'])} | "
                     f"{ci(r['setting_iqm'])} | {ci(r['baseline_iqm'])} | {ci(r['setting_mean'])} | {ci(r['baseline_mean'])} | "
                     f"{ci2(r['probability_of_improvement'])} | {welch} | {r['setting']} {r['verdict']} {r['baseline']} |")
    return ("## Interval estimates over seeds (final evaluation, the paper's metric)\n\n"
            "IQM and mean over seeds with 95% stratified-bootstrap intervals (50,000 resamples, Agarwal et al. 2021); "
            "P(setting > baseline): the probability of improvement with its bootstrap interval; the Welch interval "
            "uses the exact Welch-Satterthwaite df.\n\n"
            f"Decision rule (fixed before the runs ended): {DECISION_RULE}.\n\n" + "\n".join(lines) + "\n")


def write_evaluations_csv(rows, path: Path) -> None:
    """:func:`evaluation_rows` as CSV (fractions; the per-seed win rates as ``seed:rate`` pairs)."""
    pairs = [" ".join(f"{k}:{v}" for k, v in per_seed.items()) for per_seed in rows["per_seed_win_rate"]]
    write_csv(rows.assign(per_seed_win_rate=pairs), path)


def run_table(runs: list[Run]):
    """A DataFrame, one row per run: its configuration, game and setting, the frames it reached and its
    best and final win and non-loss rates (:data:`RUN_STATS`)."""
    pd = require_pandas()
    return pd.DataFrame({"config": [r.label for r in runs], "game": [r.game or UNKNOWN_GAME for r in runs],
                         "setting": [r.setting for r in runs], "frames": [r.final(r.frames) for r in runs],
                         **{f"{which}_{metric}": [getattr(r, which)(getattr(r, metric)) for r in runs]
                            for metric in ("win", "non_loss") for which in ("best", "final")}})


def summarise(runs: list[Run]):
    """A DataFrame, one row per configuration (sorted): seeds and mean/std of best and final win and non-loss rates."""
    return run_table(runs).groupby("config").agg(seeds=("game", "size"), **spread(RUN_STATS)).reset_index()


def _fmt_frames(low: float, high: float) -> str:
    """The frames the runs of a cell reached: one number when they agree, else the range."""
    def one(n: float) -> str:
        return f"{n / 1e6:.1f}M" if n >= 1e6 else f"{n / 1e3:.1f}k" if n >= 1e4 else f"{n:.0f}"

    if math.isnan(low):
        return "no frames"
    return one(low) if low == high else f"{one(low)}-{one(high)}"


def layout(runs: list[Run]):
    """``(games, settings, cells)``: the paper's rows and columns, and a DataFrame indexed by (game, setting),
    games first: the seeds, the fewest and most frames its runs reached and mean/std over seeds of the
    best and final win and non-loss rates."""
    pd = require_pandas()
    table = run_table(runs)
    games, settings = _ordered_games(table["game"]), list(dict.fromkeys(table["setting"]))
    table["game"], table["setting"] = pd.Categorical(table["game"], games), pd.Categorical(table["setting"], settings)
    cells = table.groupby(["game", "setting"], observed=True).agg(
        seeds=("config", "size"), frames_min=("frames", "min"), frames_max=("frames", "max"), **spread(RUN_STATS))
    return games, settings, cells


def _headers(settings: list[str]) -> tuple[list[str], str]:
    """Column headers: the values alone when every setting is one ``key=value`` of the same key."""
    keys = {s.partition("=")[0] for s in settings}
    if len(keys) == 1 and all("=" in s and "," not in s for s in settings):
        return [s.partition("=")[2] for s in settings], next(iter(keys))
    return settings, "setting"


def paper_tables(runs: list[Run]) -> str:
    """The paper's tables (rows = games, columns = settings), one per statistic, as markdown."""
    pd = require_pandas()
    games, settings, cells = layout(runs)
    headers, named = _headers(settings)
    frames = [f"[{seeds}, {_fmt_frames(low, high)}]"
              for seeds, low, high in zip(cells["seeds"], cells["frames_min"], cells["frames_max"])]
    out = []
    for title, which, metric in STATISTICS:
        text = {m: percent(cells, f"{which}_{m}") for m in ("win", "non_loss")}
        chosen = [metric or ("non_loss" if game in NON_LOSS_GAMES else "win")
                  for game in cells.index.get_level_values("game")]
        grid = (pd.Series([f"{text[m][i]} {frames[i]}" for i, m in enumerate(chosen)], index=cells.index)
                .unstack("setting").reindex(index=games, columns=settings).fillna("n/a"))
        grid.columns = headers
        out.append(f"### {title}\n\nrows: game; columns: {named}; cells: mean +- std over seeds [seeds, frames per run]"
                   f"\n\n{markdown_table(grid.rename_axis('game').reset_index()).rstrip()}")
    return "\n\n".join(out) + "\n"


def write_cells_csv(runs: list[Run], path: Path) -> None:
    """One row per (game, setting): seeds, frames and mean/std of every statistic (fractions, not %)."""
    write_csv(layout(runs)[2].reset_index(), path)


def to_markdown(summary) -> str:
    """:func:`summarise` as a markdown table (percentages)."""
    table = summary[["config", "seeds"]].copy()
    for stat, title in zip(RUN_STATS, ("best win %", "final win %", "best non-loss %", "final non-loss %")):
        table[title] = percent(summary, stat)
    return markdown_table(table)


def report_markdown(runs: list[Run]) -> str:
    """The paper's tables, then one row per configuration, then the evaluations, their interval estimates
    and the age of each run's trained data (each if any)."""
    evaluations, intervals = evaluation_table(runs), interval_table(interval_estimates(runs))
    ages = age_table(runs)
    return (f"## As the paper lays them out\n\n{paper_tables(runs)}\n"
            f"## Per configuration (all games)\n\n{to_markdown(summarise(runs))}"
            + (f"\n{evaluations}" if evaluations else "") + (f"\n{intervals}" if intervals else "")
            + (f"\n{ages}" if ages else ""))


def curves_figure(runs: list[Run], metric: str = "win"):
    """The rolling win (or non-loss) rate per setting, one panel per game (Figures 2 and 11): mean over
    seeds, shaded mean +- std, the spread named in the legend; each run's curve starts where its rolling
    window of ``experiment.window`` episodes is full (a run that never fills it is drawn whole).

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
        panel = [r for r in runs if (r.game or UNKNOWN_GAME) == game]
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
        for r in group:  # a point once the run's window is full: the first batches' few episodes make spikes
            full = r.full_window if any(r.full_window) else [True] * len(r.frames)
            y = np.asarray([np.nan if v is None or not f else v for v, f in zip(getattr(r, metric), full)], dtype=float)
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


def write_report(root: str | Path | Sequence[str | Path], out_dir: str | Path | None = None,
                 runs: list[Run] | None = None) -> dict[str, Path]:
    """The paper's tables and the per-configuration summary (markdown + CSV) and win / non-loss curves
    (PNG, when matplotlib is installed) for the runs under ``root`` (one folder or several, as
    :func:`find_runs`; ``runs``: what it found already); returns what it wrote."""
    runs = find_runs(root) if runs is None else runs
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
    if not evaluations.empty:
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
