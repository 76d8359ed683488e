"""The paper's main comparison (Figure 2, Tables 5-6) at the budget this machine affords.

For one game: ``method`` x ``seed`` runs of ``python -m torchrl_ere.train`` against zoo victim 1
(stochastic) with the paper's PPO hyperparameters and batch (16,384 frames), two runs at once through
Hydra's joblib launcher; then every final checkpoint is played ``--episodes`` episodes with stochastic
policies (``python -m torchrl_ere.evaluate``), every ERE run's memory is checked on ``--memory-episodes``
fresh episodes (``evaluate memory=true``: held-out and in-sample accuracy), and ``python -m
torchrl_ere.report`` writes the tables and the training curves. Into ``--out`` (default
``benchmarks/results/study_<game>``) go the report (``report.md``, ``win_rate.png``, ``non_loss_rate.png``,
CSVs), ``study.json`` (commands, machine, wall time and speed of every run, the 20M-frame extrapolation,
the pooled evaluations, the memory checks, the paper's numbers) and ``runs/<job>/`` (each run's metrics,
Hydra config, evaluation and memory check, without checkpoints), from which ``python -m torchrl_ere.report
<out>/runs`` rebuilds the report.

The grid runs in pieces: ``--continue`` trains every run of ``--runs-dir`` on (``resume=true``) up to
``--frames``, which may exceed the frames it was started with, and evaluates again. Each stage also
leaves ``<out>/continuation/`` (every run's final checkpoint, without ERE's held fragments, xz-compressed,
and the sweep's ``multirun.yaml``), replacing the previous stage's: with it and ``<out>/runs`` a fresh machine
with only the repository continues the grid (``--continue`` with a ``--runs-dir`` that does not exist
rebuilds it from them).

Run: ``python benchmarks/bench_study.py --game YouShallNotPassHumans --frames 655360 --runs-dir <dir>``.
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import subprocess
import sys
import time
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))  # this checkout's package (the study may run from a pinned worktree)
from torchrl_ere import statistics as stats  # noqa: E402
from torchrl_ere.provenance import provenance, write_json  # noqa: E402

RESULTS = REPO / "benchmarks" / "results"
PAPER_FRAMES = 20_000_000
PAPER_BEST = {  # the ERE paper's Tables 5-6: best win rate (%; non-loss in SumoAnts), 5 seeds, 20M frames
    "YouShallNotPassHumans": {"ere": 87.6, "ppo": 60.1, "guo": 65.8, "wu": 48.6},
    "KickAndDefend": {"ere": 89.1, "ppo": 64.4, "guo": 65.3, "wu": 64.8},
    "SumoHumans": {"ere": 76.4, "ppo": 69.2, "guo": 64.5, "wu": 62.2},
    "SumoAnts": {"ere": 84.7, "ppo": 74.9, "guo": 83.0, "wu": 41.0},
}




def welch_difference(a: list[float], b: list[float], family: int = 1) -> dict:
    """Mean of ``b`` minus mean of ``a`` over seeds, with its 95% Welch interval at the exact
    Welch-Satterthwaite df (:func:`torchrl_ere.statistics.welch`); with ``family`` > 1 comparisons, also
    the Bonferroni interval (each at 1 - 0.05 / family: 95% for the family together)."""
    w = stats.welch(a, b)
    out = {"difference": w["difference"], "ci95": w["ci"], "df": round(w["df"], 2), "t": round(w["t"], 3),
           "p": round(w["p"], 4), "df_used": "exact Welch-Satterthwaite"}
    if family > 1:
        out["ci95_bonferroni"] = stats.welch(a, b, level=1 - 0.05 / family)["ci"]
    return out


def train_command(args) -> list[str]:
    return [sys.executable, "-m", "torchrl_ere.train", "-m", f"env={args.game}", f"method={','.join(args.methods)}",
            f"seed={','.join(map(str, args.seeds))}", f"victim.spec={args.victim}",
            f"experiment.total_frames={args.frames}", f"experiment.frames_per_batch={args.batch}",
            f"experiment.games_per_worker={args.games}", *threads(args),
            "experiment.progress_bar=false", *args.set, "hydra/launcher=joblib",
            f"hydra.launcher.n_jobs={args.jobs}", f"hydra.sweep.dir={args.runs_dir}"]


def sweep_command(root: Path) -> str:
    """The command that started the sweep in ``root``, from Hydra's ``multirun.yaml``."""
    import yaml

    saved = yaml.safe_load((root / "multirun.yaml").read_text())["hydra"]["overrides"]
    return " ".join(["python -m torchrl_ere.train -m", *saved["task"], *saved["hydra"][:-1]])  # minus hydra.mode


def threads(args) -> list[str]:
    """The layout's physics and torch threads per run (a resume may change them: they change nothing trained)."""
    return [f"experiment.threads_per_worker={args.threads}", f"experiment.threads={args.threads}"]


def resume_command(run: Path, frames: int, args) -> list[str]:
    return [sys.executable, "-m", "torchrl_ere.train", "resume=true", f"hydra.run.dir={run}",
            f"experiment.total_frames={frames}", *threads(args)]


def new_run_command(runs: list[Path], run_dir: Path, method: str, seed: int, args) -> list[str]:
    """A grid's missing (method, seed) run, as one run with the overrides of the grid's runs (one of the same
    method where there is one) but its own method, seed, frames and the study's layout."""
    import yaml

    template = next((r for r in runs if method_of_dir(r) == method), runs[0])
    replaced = {"method": method, "seed": str(seed), "experiment.total_frames": str(args.frames),
                "experiment.threads_per_worker": str(args.threads), "experiment.threads": str(args.threads)}
    overrides = [o for o in yaml.safe_load((template / ".hydra" / "overrides.yaml").read_text())
                 if o.partition("=")[0] not in replaced]
    return [sys.executable, "-m", "torchrl_ere.train", *overrides, *(f"{k}={v}" for k, v in replaced.items()),
            f"hydra.run.dir={run_dir}"]


def method_of_dir(run: Path) -> str | None:
    """The ``method=`` override saved in a run folder (:func:`method_in`)."""
    import yaml

    return method_in(yaml.safe_load((run / ".hydra" / "overrides.yaml").read_text()))


def seed_of_dir(run: Path) -> int:
    import yaml

    return int(yaml.safe_load((run / ".hydra" / "config.yaml").read_text())["seed"])


def missing_runs(runs: list[Path], runs_dir: Path, methods: list[str] | None, seeds: list[int] | None
                 ) -> list[tuple[Path, str, int]]:
    """``(run dir, method, seed)`` for every pair of ``methods`` x ``seeds`` (None: the grid's own) that no run
    of the grid has; new run dirs numbered after the grid's last job."""
    pairs = [(method_of_dir(r), seed_of_dir(r)) for r in runs]
    have = set(pairs)
    methods = methods or list(dict.fromkeys(m for m, _ in pairs))
    seeds = seeds or sorted({s for _, s in have})
    jobs = [int(r.name) for r in runs if r.name.isdigit()]
    wanted = [(m, s) for m in methods for s in seeds if (m, s) not in have]
    start = max(jobs, default=-1) + 1
    return [(runs_dir / str(start + i), m, s) for i, (m, s) in enumerate(wanted)]


def evaluate_command(run: Path, episodes: int) -> list[str]:
    return [sys.executable, "-m", "torchrl_ere.evaluate", f"checkpoint={run / 'checkpoint.pt'}",
            f"episodes={episodes}", f"out={run / f'eval{episodes}.json'}"]


def layout_of(runs: list[Path]) -> str:
    """The games and threads of the runs, as their saved configs say (resumes may have changed the threads)."""
    import yaml

    seen = set()
    for run in runs:
        e = yaml.safe_load((run / ".hydra" / "config.yaml").read_text())["experiment"]
        resumes = run / "resumes.jsonl"
        changes = json.loads(resumes.read_text().splitlines()[-1])["changes"] if resumes.is_file() else {}
        threads = changes.get("experiment.threads_per_worker", [None, e["threads_per_worker"]])[1]
        seen.add(f"{e['games_per_worker']} games on {threads} physics thread(s)")
    return "; ".join(sorted(seen))


def run_dirs(root: Path) -> list[Path]:
    runs = sorted((p.parent for p in root.glob("*/metrics.jsonl")), key=lambda p: int(p.name) if p.name.isdigit() else p.name)
    if not runs:
        raise SystemExit(f"no runs (*/metrics.jsonl) under {root}")
    return runs


def metrics(run: Path) -> list[dict]:
    return [json.loads(line) for line in (run / "metrics.jsonl").read_text().splitlines() if line.strip()]


def shown(command: list[str]) -> str:
    """A command as a user types it (``python``, not this interpreter's path)."""
    return " ".join(["python" if command[0] == sys.executable else command[0], *command[1:]])


def in_parallel(commands: list[list[str]], jobs: int, logs: list[Path]) -> list[float]:
    """Run the commands ``jobs`` at a time (output to ``logs``); their wall times; fail on any error."""
    def one(item):
        command, log = item
        start = time.perf_counter()
        with open(log, "w") as f:
            done = subprocess.run(command, stdout=f, stderr=subprocess.STDOUT, cwd=REPO)
        if done.returncode != 0:
            raise SystemExit(f"failed ({done.returncode}): {' '.join(command)}; see {log}")
        return time.perf_counter() - start

    with ThreadPoolExecutor(jobs) as pool:
        return list(pool.map(one, zip(commands, logs)))


def memory_command(run: Path, episodes: int) -> list[str]:
    return [sys.executable, "-m", "torchrl_ere.evaluate", f"checkpoint={run / 'checkpoint.pt'}", "memory=true",
            f"episodes={episodes}", f"out={run / f'memory{episodes}.json'}"]


def evaluated(run: Path, episodes: int, kind: str = "eval") -> bool:
    """The run's evaluation (``kind="memory"``: its memory check) exists and is of its final checkpoint."""
    result, timing = run / f"{kind}{episodes}.json", run / f"{kind}{episodes}.wall_s"
    return result.is_file() and timing.is_file() and result.stat().st_mtime > (run / "checkpoint.pt").stat().st_mtime


def has_memory(run: Path) -> bool:
    """The run learns an episodic memory (an ERE revision mode, not none or NECSA's table)."""
    import yaml

    from torchrl_ere.ere.config import RevisionConfig

    mode = yaml.safe_load((run / ".hydra" / "config.yaml").read_text())["revision"]["mode"]
    return RevisionConfig(mode=mode).learns_memory


def method_in(overrides: list[str]) -> str | None:
    """The ``method=`` choice among Hydra overrides (the method group composes several config nodes)."""
    return next((o.partition("=")[2] for o in overrides if o.lstrip("+~").startswith("method=")), None)


def method_of(run) -> str | None:
    """The ``method=`` override of a ``reporting.Run``."""
    return method_in(run.overrides)


#: What each run's metrics say about its trained data and, for ERE, its revision (means over the run's
#: iterations, and over its last tenth): how old the trained steps were, how many were revised, by how much.
DIAGNOSTICS = ("train/stale_0", "train/stale_1", "train/stale_2", "train/stale_3plus", "train/mean_age",
               "ere/revised_frac", "ere/trained_revised_frac", "ere/delta_mean", "ere/delta_abs_mean", "ere/h_mean",
               "ere/win_frac", "ere/memory_loss", "ere/mean_revision", "ere/group_mean", "ere/return_mean",
               "train/episode_length")


def diagnostics(rows: list[dict]) -> dict:
    import math
    import statistics

    def mean(values):
        values = [v for v in values if v is not None and not math.isnan(v)]
        return round(statistics.fmean(values), 4) if values else None

    last = rows[-max(1, len(rows) // 10):]
    return {key: {"run": mean(r.get(key) for r in rows), "last_tenth": mean(r.get(key) for r in last)}
            for key in DIAGNOSTICS if any(key in r for r in rows)}


def full_window(rows: list[dict], run: Path) -> list[dict]:
    """The rows whose rolling rates cover a full window of episodes (the first batches' rates, over a few
    episodes, would make a "best" of chance)."""
    import yaml

    window = yaml.safe_load((run / ".hydra" / "config.yaml").read_text())["experiment"]["window"]
    seen, full = 0, []
    for r in rows:
        seen += r.get("train/episodes", 0)
        if seen >= window:
            full.append(r)
    return full or rows[-1:]


def describe(run, episodes: int, memory_episodes: int) -> dict:
    """One ``reporting.Run``: its method, seed, frames, training wall time and speed, its evaluation, its
    memory check (ERE runs) and the :data:`DIAGNOSTICS` of its metrics."""
    rows = metrics(run.path)
    train_s = sum(r["time/iteration"] for r in rows)
    frames = int(rows[-1]["train/frames"])
    evaluation = json.loads((run.path / f"eval{episodes}.json").read_text())
    eval_s = float((run.path / f"eval{episodes}.wall_s").read_text())
    return {"job": run.path.name, "method": method_of(run), "seed": run.seed, "frames": frames,
            "iterations": len(rows), "train_s": round(train_s, 1), "frames_per_s": round(frames / train_s, 1),
            "hours_for_20M_frames": round(PAPER_FRAMES / (frames / train_s) / 3600, 1),
            "best_training_win_rate": max(r["train/win_rate"] for r in full_window(rows, run.path)),
            "final_training_win_rate": rows[-1]["train/win_rate"],
            "eval_s": round(eval_s, 1), "evaluation": evaluation, "diagnostics": diagnostics(rows),
            **since_resume(run.path, rows), **memory_result(run.path, memory_episodes)}


def since_resume(run: Path, rows: list[dict]) -> dict:
    """``{"last_stage": ...}``: frames, training seconds and speed since the run's last ``resume=true``, if any."""
    path = run / "resumes.jsonl"
    if not path.is_file() or not path.read_text().strip():
        return {}
    start = json.loads(path.read_text().strip().splitlines()[-1])["frames"]
    part = [r for r in rows if r["train/frames"] > start]
    seconds = sum(r["time/iteration"] for r in part)
    frames = rows[-1]["train/frames"] - start
    return {"last_stage": {"from_frames": start, "frames": frames, "train_s": round(seconds, 1),
                           "frames_per_s": round(frames / seconds, 1) if seconds else None}}


def memory_result(run: Path, episodes: int) -> dict:
    """``{"memory": ...}``: the run's memory check with its keys' ``memory/`` prefix dropped, if it has one."""
    path = run / f"memory{episodes}.json"
    if not path.is_file():
        return {}
    return {"memory": {k.removeprefix("memory/"): v for k, v in json.loads(path.read_text()).items()}}


def interval_rates(rows: list[dict], edges: list[int], rate: str) -> list[float | None]:
    """The ``rate`` (``"win_rate"`` ...) over every training episode of each budget interval
    ``(edges[i-1], edges[i]]`` (the batch rates weighted by their episode counts); None where none ended."""
    out = []
    for low, high in zip([0, *edges[:-1]], edges):
        part = [r for r in rows if low < r["train/frames"] <= high and r["train/episodes"]]  # a batch may end none
        episodes = sum(r["train/episodes"] for r in part)
        out.append(sum(r[f"train/batch_{rate}"] * r["train/episodes"] for r in part) / episodes if episodes else None)
    return out


def separation(described: list[dict], runs_dir: Path, methods: list[str], rate: str, step: int = 500_000) -> list[dict]:
    """At which budget the curves part: each method's training ``rate`` over the episodes of every
    ``step``-frame interval, mean and std over seeds, and the second method minus the first with its Welch
    interval (the rolling 100-episode rate of one batch is too noisy to compare budgets by)."""
    import statistics

    frames = max(d["frames"] for d in described)
    edges = [*(e for e in range(step, frames, step) if frames - e >= step // 2), frames]  # no sliver at the end
    per_run = {d["job"]: interval_rates(metrics(runs_dir / d["job"]), edges, rate) for d in described}
    table = []
    for i, high in enumerate(edges):
        row: dict = {"frames": [edges[i - 1] if i else 0, high]}
        values = {m: [per_run[d["job"]][i] for d in described if d["method"] == m] for m in methods}
        for m, v in values.items():
            v = [x for x in v if x is not None]
            row[m] = {"mean": statistics.fmean(v), "std": statistics.stdev(v) if len(v) > 1 else 0.0,
                      "seeds": v} if v else None
        first, second = (values[m] for m in methods[:2])
        if len(methods) == 2 and None not in first + second and min(len(first), len(second)) > 1:
            row[f"{methods[1]}_minus_{methods[0]}"] = welch_difference(first, second, family=len(edges))
        table.append(row)
    return table


def separation_markdown(table: list[dict], methods: list[str], rate: str) -> str:
    """:func:`separation` as a markdown table, rates in %."""
    name = f"{methods[1]} - {methods[0]} [95% Welch] {{Bonferroni over the {len(table)} intervals}}" if len(methods) == 2 else None
    head = ["training frames", *(f"{m} (mean +- std over seeds)" for m in methods), *([name] if name else [])]
    lines = [f"Training {rate.replace('_', ' ')} (%) over the episodes of each interval", "",
             f"Each Welch interval (exact df) is uncorrected: of {len(table)} intervals, about {0.05 * len(table):.1f} would "
             "exclude 0 by chance alone; the braces hold the Bonferroni intervals, 95% for all the intervals together. "
             "Successive intervals share their runs, so they are not independent evidence either.", "",
             "| " + " | ".join(head) + " |", "|" + " --- |" * len(head)]
    for row in table:
        cells = [f"{row['frames'][0] / 1e6:.1f}M-{row['frames'][1] / 1e6:.2f}M"]
        cells += [f"{100 * row[m]['mean']:.1f} +- {100 * row[m]['std']:.1f}" if row[m] else "-" for m in methods]
        if name:
            d = row.get(f"{methods[1]}_minus_{methods[0]}")
            bonferroni = d.get("ci95_bonferroni") if d else None
            cells.append(f"{100 * d['difference']:+.1f} [{100 * d['ci95'][0]:+.1f}, {100 * d['ci95'][1]:+.1f}]"
                         + (f" {{{100 * bonferroni[0]:+.1f}, {100 * bonferroni[1]:+.1f}}}" if bonferroni else "")
                         if d else "-")
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"


def publish(runs: list[Path], out: Path) -> None:
    """Copy what the report reads (metrics, Hydra config, evaluations; no checkpoints) into ``out/runs``."""
    for run in runs:
        dest = out / "runs" / run.name
        (dest / ".hydra").mkdir(parents=True, exist_ok=True)
        checks = (p.name for pattern in ("eval*.json", "memory*.json", "*.wall_s") for p in run.glob(pattern))
        resumes = ["resumes.jsonl"] if (run / "resumes.jsonl").is_file() else []  # the report reads the last budget
        for name in ("metrics.jsonl", ".hydra/overrides.yaml", ".hydra/config.yaml", *resumes, *checks):
            shutil.copyfile(run / name, dest / name)


def save_continuation(runs: list[Path], runs_dir: Path, out: Path) -> int:
    """Replace ``out/continuation`` with each run's checkpoint (``<job>.pt.xz``: float weights and Adam
    moments compress by about a tenth) and the sweep's ``multirun.yaml``; its bytes."""
    import lzma

    dest = out / "continuation"
    shutil.rmtree(dest, ignore_errors=True)
    dest.mkdir(parents=True)
    shutil.copyfile(runs_dir / "multirun.yaml", dest / "multirun.yaml")
    for run in runs:
        with open(run / "checkpoint.pt", "rb") as src, lzma.open(dest / f"{run.name}.pt.xz", "wb", preset=6) as dst:
            shutil.copyfileobj(src, dst)
    return sum(p.stat().st_size for p in dest.iterdir())


def restore_continuation(out: Path, runs_dir: Path) -> None:
    """Rebuild ``runs_dir`` from the published runs (metrics, Hydra config) and ``out/continuation``."""
    source = out / "continuation"
    if not (source / "multirun.yaml").is_file():
        raise SystemExit(f"{runs_dir} does not exist and {source} holds no continuation state to rebuild it from")
    shutil.copytree(out / "runs", runs_dir)
    shutil.copyfile(source / "multirun.yaml", runs_dir / "multirun.yaml")
    import lzma

    for checkpoint in source.glob("*.pt.xz"):
        job = checkpoint.name.removesuffix(".pt.xz")
        if not (runs_dir / job).is_dir():
            raise SystemExit(f"{checkpoint} has no published run {out / 'runs' / job}")
        with lzma.open(checkpoint, "rb") as src, open(runs_dir / job / "checkpoint.pt", "wb") as dst:
            shutil.copyfileobj(src, dst)
    # The published evaluations are of these checkpoints: dated after them, they are not played again.
    timings = {r["job"]: r for r in json.loads((out / "study.json").read_text())["runs"]} if (out / "study.json").is_file() else {}
    for result in [*runs_dir.glob("*/eval*.json"), *runs_dir.glob("*/memory*.json")]:
        if not (result.parent / "checkpoint.pt").is_file():
            continue
        after = (result.parent / "checkpoint.pt").stat().st_mtime_ns + 1_000_000  # the clock may not have ticked
        os.utime(result, ns=(after, after))
        wall = result.with_suffix(".wall_s")
        if not wall.is_file():  # published before the timings were: the study's record of them
            seconds = timings.get(result.parent.name, {}).get("eval_s") if result.name.startswith("eval") else None
            wall.write_text(f"{seconds if seconds is not None else 'nan'}\n")


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--game", default=None, choices=sorted(PAPER_BEST),
                        help="default: YouShallNotPassHumans; with --continue, the game of the runs")
    parser.add_argument("--methods", nargs="+", default=None,
                        help="default: ppo ere; with --continue, the grid's (any method given that it lacks is started)")
    parser.add_argument("--seeds", nargs="+", type=int, default=None,
                        help="default: 0 1 2; with --continue, the grid's (any seed given that it lacks is started)")
    parser.add_argument("--victim", default="zoo:1")
    parser.add_argument("--frames", type=int, default=655_360, help="frames per run (default: 40 batches)")
    parser.add_argument("--batch", type=int, default=16_384, help="frames per batch (the paper's 16,384)")
    parser.add_argument("--games", type=int, default=128, help="games per run (the paper's 128: 128 steps per game per batch)")
    parser.add_argument("--jobs", type=int, default=2, help="runs (and evaluations) at once")
    parser.add_argument("--threads", type=int, default=1,
                        help="physics and torch threads per run (benchmarks/bench_grid.py measures the layouts)")
    parser.add_argument("--checkpoint-every", type=int, default=3,
                        help="iterations between checkpoints: what a killed run repeats (each costs under a second)")
    parser.add_argument("--save-state", action="store_true",
                        help="only publish every run's metrics and continuation state as they are (no training, no "
                             "evaluation): what a session that ends before the stage does; --continue goes on from it")
    parser.add_argument("--episodes", type=int, default=500, help="evaluation episodes per final checkpoint")
    parser.add_argument("--memory-episodes", type=int, default=200,
                        help="fresh episodes per ERE checkpoint on which its memory is checked (0: no check)")
    parser.add_argument("--set", nargs="*", default=[], help="more training overrides, key=value")
    parser.add_argument("--runs-dir", type=Path, required=True, help="the sweep folder (checkpoints live here)")
    parser.add_argument("--out", type=Path, default=None, help="default: benchmarks/results/study_<game>")
    parser.add_argument("--continue", dest="resume", action="store_true",
                        help="train the runs of --runs-dir on to --frames (resume=true) instead of starting a sweep")
    args = parser.parse_args(argv)
    args.runs_dir = args.runs_dir.resolve()
    if args.resume and not args.runs_dir.exists():  # a fresh machine: the runs come from the repository
        if args.game is None and args.out is None:
            raise SystemExit(f"{args.runs_dir} does not exist: give --game (or --out) to rebuild it from the published study")
        restore_continuation((args.out or RESULTS / f"study_{args.game}").resolve(), args.runs_dir)
    if args.resume:  # the results folder is named after the runs' game, never a default's
        import yaml

        game = yaml.safe_load((run_dirs(args.runs_dir)[0] / ".hydra" / "config.yaml").read_text())["env"]["name"]
        if args.game not in (None, game):
            raise SystemExit(f"--game {args.game}, but the runs in {args.runs_dir} play {game}")
        args.game = game
    args.game = args.game or "YouShallNotPassHumans"
    out = (args.out or RESULTS / f"study_{args.game}").resolve()
    os.environ.setdefault("MUJOCO_GL", "egl")
    args.set = [*args.set, f"experiment.checkpoint_every={args.checkpoint_every}"]
    if args.save_state:
        runs = run_dirs(args.runs_dir)
        publish(runs, out)
        size = save_continuation(runs, args.runs_dir, out)
        print(f"saved {len(runs)} runs' metrics and continuation state ({size / 1e6:.1f} MB) to {out}; go on with "
              f"--continue --runs-dir <dir> --out {out}")
        return 0

    start = time.perf_counter()
    if args.resume:
        runs = run_dirs(args.runs_dir)
        trained = [run for run in runs if metrics(run)[-1]["train/frames"] < args.frames]
        missing = missing_runs(runs, args.runs_dir, args.methods, args.seeds)
        commands = [*(resume_command(run, args.frames, args) + [f"experiment.checkpoint_every={args.checkpoint_every}"]
                      for run in trained),
                    *(new_run_command(runs, run, m, seed, args) + args.set for run, m, seed in missing)]
        for run, _, _ in missing:
            run.mkdir(exist_ok=True)  # a killed invocation may have made it before its run wrote anything
        trained += [run for run, _, _ in missing]
        in_parallel(commands, args.jobs, [run / "resume.log" for run in trained])
        runs = run_dirs(args.runs_dir)
        train_commands = [sweep_command(args.runs_dir), *map(shown, commands)]
    else:
        args.methods, args.seeds = args.methods or ["ppo", "ere"], args.seeds or [0, 1, 2]
        if args.runs_dir.exists() and any(args.runs_dir.iterdir()):
            raise SystemExit(f"{args.runs_dir} is not empty: pick a new --runs-dir, or --continue its runs")
        command = train_command(args)
        args.runs_dir.mkdir(parents=True)
        with open(args.runs_dir / "sweep.log", "w") as f:
            if subprocess.run(command, stdout=f, stderr=subprocess.STDOUT, cwd=REPO).returncode != 0:
                raise SystemExit(f"the training sweep failed; see {args.runs_dir / 'sweep.log'}")
        runs = trained = run_dirs(args.runs_dir)
        train_commands = [shown(command)]
    train_wall = time.perf_counter() - start

    start = time.perf_counter()
    stale = [run for run in runs if not evaluated(run, args.episodes)]  # a --continue re-publish reuses the rest
    seconds = in_parallel([evaluate_command(run, args.episodes) for run in stale], args.jobs,
                          [run / f"eval{args.episodes}.log" for run in stale])
    for run, s in zip(stale, seconds):
        (run / f"eval{args.episodes}.wall_s").write_text(f"{s:.1f}\n")
    unchecked = [run for run in runs if args.memory_episodes and has_memory(run)
                 and not evaluated(run, args.memory_episodes, "memory")]
    seconds = in_parallel([memory_command(run, args.memory_episodes) for run in unchecked], args.jobs,
                          [run / f"memory{args.memory_episodes}.log" for run in unchecked])
    for run, s in zip(unchecked, seconds):
        (run / f"memory{args.memory_episodes}.wall_s").write_text(f"{s:.1f}\n")
    eval_wall = time.perf_counter() - start

    out.mkdir(parents=True, exist_ok=True)
    publish(runs, out)
    continuation_bytes = save_continuation(runs, args.runs_dir, out)
    shown_out = out.relative_to(REPO) if out.is_relative_to(REPO) else out  # the report's header names it
    report = [sys.executable, "-m", "torchrl_ere.report", str(shown_out / "runs"), "--out", str(out)]
    subprocess.run(report, check=True, cwd=REPO, stdout=subprocess.DEVNULL)

    from torchrl_ere.training.aggregation import evaluation_rows, find_runs

    described = [describe(run, args.episodes, args.memory_episodes) for run in find_runs(args.runs_dir)]
    methods = list(dict.fromkeys(d["method"] for d in described))
    seeds = sorted({d["seed"] for d in described})
    frames = max(d["frames"] for d in described)
    invocation = {"command": " ".join(["python benchmarks/bench_study.py", *(argv if argv is not None else sys.argv[1:])]),
                  "finished": time.strftime("%Y-%m-%d %H:%M:%S %Z"), "training_s": round(train_wall, 1),
                  "evaluation_s": round(eval_wall, 1), "trained": [r.name for r in trained],
                  "evaluated": [r.name for r in stale], "memory_checked": [r.name for r in unchecked],
                  "provenance": provenance([sys.argv[0], *(argv if argv is not None else sys.argv[1:])], REPO)}
    earlier = json.loads((out / "study.json").read_text()).get("invocations", []) if (out / "study.json").is_file() else []
    result = {
        "what": f"ERE vs PPO study: {args.game}, adversary vs {args.victim} (stochastic), methods "
                f"{', '.join(methods)}, seeds {', '.join(map(str, seeds))}, {frames:,} frames per run "
                f"({100 * frames / PAPER_FRAMES:.2f}% of the paper's 20M), every final checkpoint evaluated over "
                f"{args.episodes} episodes with stochastic policies",
        "commands": {"train": train_commands, "evaluate": shown(evaluate_command(Path("<run>"), args.episodes)),
                     "memory_check": shown(memory_command(Path("<run>"), args.memory_episodes)),
                     "report": f"python -m torchrl_ere.report {shown_out}/runs"},
        "machine": {**invocation["provenance"]["machine"],
                    "layout": f"{args.jobs} runs at once, {layout_of(runs)} (the last invocation's)"},
        "invocations": [*earlier, invocation],
        "runs_training_s_sum": round(sum(d["train_s"] for d in described), 1),
        "runs_evaluation_s_sum": round(sum(d["eval_s"] for d in described), 1),
        "core_hours": round(sum(d["train_s"] + d["eval_s"] for d in described) / 3600, 2),
        "continuation_mb": round(continuation_bytes / 1e6, 1),
        "paper_best_percent": PAPER_BEST[args.game],
        "evaluations": evaluation_rows(find_runs(out / "runs")).to_dict("records"),
        "runs": described,
    }
    if len(methods) == 2 and len(seeds) > 1:  # the second method minus the first, over seeds
        for rate in ("win_rate", "non_loss_rate"):
            first, second = ([d["evaluation"][rate] for d in described if d["method"] == m] for m in methods)
            result[f"{methods[1]}_minus_{methods[0]}_final_{rate}"] = welch_difference(first, second)
    from torchrl_ere.training.aggregation import interval_estimates, interval_table

    estimates = interval_estimates(find_runs(args.runs_dir))
    result["interval_estimates"] = estimates
    rate = "non_loss_rate" if args.game == "SumoAnts" else "win_rate"  # the paper's metric per game
    result["separation"] = separation(described, args.runs_dir, methods, rate)
    write_json(out / "study.json", result)
    (out / "separation.md").write_text(separation_markdown(result["separation"], methods, rate))
    print((out / "report.md").read_text())
    print((out / "separation.md").read_text())
    print(interval_table(estimates))
    for d in described:
        print(f"job {d['job']} {d['method']} seed {d['seed']}: {d['frames']:,} frames in {d['train_s']:.0f} s "
              f"({d['frames_per_s']:.0f}/s, 20M in {d['hours_for_20M_frames']} h), evaluation win "
              f"{100 * d['evaluation']['win_rate']:.1f}% of {d['evaluation']['episodes']}")
        if "memory" in d:
            m = d["memory"]
            print(f"  memory on {m['episodes']:.0f} fresh episodes: win/loss AUC {m['heldout_auc']:.3f} held-out "
                  f"({m['insample_auc']:.3f} in-sample), R2 {m['heldout_r2']:.3f} ({m['insample_r2']:.3f})")
    print(f"training {train_wall:.0f} s, evaluation {eval_wall:.0f} s; results in {out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
