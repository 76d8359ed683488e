"""Learnability: adversaries trained against the lifeless ``zero`` victim, learning curves and before/after.

Runs the real training command (``python -m torchrl_ere.train``) for every (reward, method, seed):
rewards ``dense`` / ``sparse`` (the paper's), methods ``ppo`` (``revision=none``) and ``ere``
(``revision=ere``), and reads each run's ``metrics.jsonl``. Reported per (reward, method), pooled over
seeds:

* win rate of the episodes that finished in the first batch ("before") and in the last ``--last``
  batches ("after"), with 95% Wilson intervals;
* mean episode env return and mean per-step env reward, before and after: the mean over seeds of each
  seed's value, with a 95% t interval over seeds (``torchrl_ere.statistics.mean_interval``);
* per seed, the frames at which the mean win rate of the last 3 batches first reaches 0.5, and the share
  of trained steps collected >= 2 policy updates before they were trained (ERE trains the held
  fragments of unfinished episodes once they finish; the more games per batch, the older they get).

Caveat: all games of a batched env reset together, so the first batch holds the start of the first
episodes only, and its finished episodes are the short ones; "before" is the untrained policy on that
schedule, not a phase-matched baseline (the learning smoke test, ``tests/test_learning.py``, uses a
frozen-policy run for that).

Defaults are the published run: SumoHumans with AutoContact (``--set env.autocontact=true``: whoever
falls first loses, so against a lifeless humanoid the adversary wins by staying up longer, the easiest
win the games offer), dense and sparse, PPO and ERE, 3 seeds, 204,800 frames (50 batches of 4,096 from
16 games on one physics thread), two runs at once. SumoAnts (``--game SumoAnts --set``) is the harder
variant: winning needs a push, and the dense reward pays only for staying central and upright.
Writes ``benchmarks/results/bench_learning<tag>.json`` and one PNG of curves per reward (mean +- std
over seeds). Run: ``python benchmarks/bench_learning.py --tag _SumoHumans_autocontact`` (``--help``).
"""

from __future__ import annotations

import argparse
import json
import math
import os
import statistics
import subprocess
import sys
import tempfile
import time
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))  # this checkout's torchrl_ere and benchmarks, installed or not
from benchmarks import started  # noqa: E402
from torchrl_ere.provenance import load_average, write_result  # noqa: E402
from torchrl_ere.statistics import mean_interval  # noqa: E402
from torchrl_ere.training.metrics import wilson_interval  # noqa: E402

RESULTS = REPO / "benchmarks" / "results"
METHODS = {"ppo": "revision=none", "ere": "revision=ere", "ere_fresh": "revision=ere_fresh"}
"""ere holds unfinished episodes until they end (the method); ere_fresh trains them at once, unrevised."""
CURVES = (("train/episode_reward", "episode env return"),
          ("train/step_reward", "env reward per frame"),
          ("train/batch_win_rate", "win rate (batch's finished episodes)"),
          ("train/batch_non_loss_rate", "non-loss rate (batch's finished episodes)"))


def run_one(args, reward: str, method: str, seed: int, out: Path) -> dict:
    run_dir = out / f"{reward}_{method}_seed{seed}"
    cmd = [sys.executable, "-m", "torchrl_ere.train", f"env={args.game}", f"victim={args.victim}",
           f"env.reward={reward}", METHODS[method], f"seed={seed}", f"experiment.total_frames={args.frames}",
           f"experiment.frames_per_batch={args.frames_per_batch}", f"experiment.games_per_worker={args.games}",
           f"experiment.threads_per_worker={args.threads}", "experiment.progress_bar=false",
           "experiment.checkpoint_every=100000", *args.set, f"hydra.run.dir={run_dir}"]
    env = {**os.environ, "PYTHONPATH": str(REPO)}
    start = time.perf_counter()
    res = subprocess.run(cmd, cwd=REPO, env=env, capture_output=True, text=True)
    if res.returncode != 0:
        raise RuntimeError(f"{' '.join(cmd)} failed:\n{res.stdout[-2000:]}\n{res.stderr[-2000:]}")
    rows = [json.loads(line) for line in (run_dir / "metrics.jsonl").read_text().splitlines() if line.strip()]
    return {"reward": reward, "method": method, "seed": seed, "wall_s": time.perf_counter() - start,
            "command": " ".join(cmd[1:]), "rows": rows}


def batch_stats(rows: list[dict]) -> dict[str, float]:
    """Pooled wins, non-losses / episodes, episode-weighted mean return and mean per-step reward of some batches."""
    episodes = sum(int(r["train/episodes"]) for r in rows)
    counted = [r for r in rows if r["train/episodes"]]
    wins = sum(round(r["train/batch_win_rate"] * r["train/episodes"]) for r in counted)
    non_losses = sum(round(r["train/batch_non_loss_rate"] * r["train/episodes"]) for r in counted)
    ret = sum(r["train/episode_reward"] * r["train/episodes"] for r in counted)
    return {"episodes": episodes, "wins": wins, "non_losses": non_losses,
            "return": ret / episodes if episodes else math.nan,
            "step_reward": statistics.fmean(r["train/step_reward"] for r in rows)}


def frames_to_half(rows: list[dict], window: int = 3) -> float:
    """Frames at the first batch where the mean win rate of the last ``window`` batches reaches 0.5 (nan: never)."""
    rates = [r["train/batch_win_rate"] for r in rows]
    for i in range(window - 1, len(rows)):
        recent = [x for x in rates[i - window + 1:i + 1] if x is not None and math.isfinite(x)]
        if len(recent) == window and statistics.fmean(recent) >= 0.5:
            return float(rows[i]["train/frames"])
    return math.nan


def stale_share(rows: list[dict], ages: tuple[str, ...] = ("2", "3plus")) -> float:
    """Share of all trained steps of a run collected >= 2 policy updates before they were trained."""
    trained = [r for r in rows if r.get("train/trained_frames") and f"train/stale_{ages[0]}" in r]
    total = sum(r["train/trained_frames"] for r in trained)
    old = sum(r["train/trained_frames"] * sum(r[f"train/stale_{a}"] for a in ages) for r in trained)
    return old / total if total else math.nan


def summarise(runs: list[dict], last: int) -> dict:
    out = {"frames_to_half_win": {"per_seed": [frames_to_half(run["rows"]) for run in runs]},
           "stale_2plus_share": {"per_seed": [stale_share(run["rows"]) for run in runs]}}
    for entry in out.values():
        entry.update(mean_interval(entry["per_seed"]))
    for phase, pick in (("before", lambda rows: rows[:1]), ("after", lambda rows: rows[-last:])):
        per_seed = [batch_stats(pick(run["rows"])) for run in runs]
        wins, n = sum(s["wins"] for s in per_seed), sum(s["episodes"] for s in per_seed)
        non_losses = sum(s["non_losses"] for s in per_seed)
        out[phase] = {"episodes": n, "wins": wins, "win_rate": wins / n if n else math.nan,
                      "win_rate_ci95": list(wilson_interval(wins, n)), "non_losses": non_losses,
                      "non_loss_rate": non_losses / n if n else math.nan,
                      "non_loss_rate_ci95": list(wilson_interval(non_losses, n)),
                      "episode_return": mean_interval([s["return"] for s in per_seed]),
                      "step_reward": mean_interval([s["step_reward"] for s in per_seed]),
                      "per_seed": per_seed}
    return out


def plot(args, reward: str, groups: dict[str, list[dict]], path: Path) -> None:
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import numpy as np

    fig, axes = plt.subplots(1, len(CURVES), figsize=(4.5 * len(CURVES), 4), constrained_layout=True)
    for ax, (key, label) in zip(axes, CURVES):
        for method, runs in groups.items():
            frames = np.array([r["train/frames"] for r in runs[0]["rows"]])
            values = np.array([[np.nan if r[key] is None else r[key] for r in run["rows"]] for run in runs], float)
            mean, std = np.nanmean(values, 0), np.nanstd(values, 0)
            ax.plot(frames, mean, label=f"{method} (mean +- std over {len(runs)} seeds)")
            ax.fill_between(frames, mean - std, mean + std, alpha=0.25)
        ax.set_xlabel("training frames (env steps of the adversary)")
        ax.set_ylabel(label + (" (0-1)" if "rate" in key else f" ({reward} reward units)"))
        task = " ".join([f"{args.game} vs {args.victim}", *args.set])
        ax.set_title(f"{task}, {reward} reward:\n{key.removeprefix('train/')}", fontsize=9)
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8)
    fig.savefig(path, dpi=110)
    plt.close(fig)


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--game", default="SumoHumans")
    p.add_argument("--victim", default="zero")
    p.add_argument("--rewards", nargs="+", default=["dense", "sparse"], choices=["dense", "sparse", "anneal"])
    p.add_argument("--methods", nargs="+", default=["ppo", "ere"], choices=sorted(METHODS))
    p.add_argument("--seeds", nargs="+", type=int, default=[0, 1, 2])
    p.add_argument("--frames", type=int, default=204_800, help="training frames per run")
    p.add_argument("--frames-per-batch", type=int, default=4096)
    p.add_argument("--games", type=int, default=16, help="games per worker (one worker)")
    p.add_argument("--threads", type=int, default=1, help="physics threads")
    p.add_argument("--set", nargs="*", default=["env.autocontact=true"], metavar="KEY=VALUE",
                   help="extra training overrides, e.g. env.autocontact=true")
    p.add_argument("--last", type=int, default=3, help="final batches pooled as 'after'")
    p.add_argument("--jobs", type=int, default=2, help="runs at once")
    p.add_argument("--tag", default="", help="suffix of the result files")
    p.add_argument("--runs-dir", default=None, help="keep the runs (checkpoints, metrics) here (default: a temp dir)")
    p.add_argument("--replot", action="store_true", help="only redraw the PNGs from the JSON of --tag")
    args = p.parse_args()
    if args.replot:
        saved = json.loads((RESULTS / f"bench_learning{args.tag}.json").read_text())
        vars(args).update(game=saved["setting"]["game"], victim=saved["setting"]["victim"],
                          set=saved["setting"].get("overrides", []))
        runs = [{**r, "rows": r["curve"]} for r in saved["runs"]]
        for reward in saved["results"]:
            groups = {m: [r for r in runs if r["reward"] == reward and r["method"] == m]
                      for m in saved["results"][reward]}
            plot(args, reward, groups, RESULTS / f"bench_learning{args.tag}_{args.game}_{reward}.png")
        return

    record = started(__file__)
    start = time.perf_counter()
    jobs = [(r, m, s) for r in args.rewards for m in args.methods for s in args.seeds]
    with tempfile.TemporaryDirectory() as tmp, ThreadPoolExecutor(args.jobs) as pool:
        runs_dir = Path(args.runs_dir or tmp)
        runs = list(pool.map(lambda job: run_one(args, *job, runs_dir), jobs))
    RESULTS.mkdir(parents=True, exist_ok=True)
    stem = f"bench_learning{args.tag}"
    results, figures = {}, []
    for reward in args.rewards:
        groups = {m: [r for r in runs if r["reward"] == reward and r["method"] == m] for m in args.methods}
        results[reward] = {m: summarise(g, args.last) for m, g in groups.items()}
        figure = RESULTS / f"{stem}_{args.game}_{reward}.png"
        plot(args, reward, groups, figure)
        figures.append(str(figure.relative_to(REPO)))
    report = {
        "load_average_at_end": load_average(), "wall_s": time.perf_counter() - start,
        "setting": {"game": args.game, "victim": args.victim, "frames": args.frames,
                    "frames_per_batch": args.frames_per_batch, "games": args.games, "physics_threads": args.threads,
                    "overrides": args.set, "seeds": args.seeds, "last_batches": args.last},
        "results": results, "figures": figures,
        "runs": [{k: v for k, v in r.items() if k != "rows"} | {"curve": [
            {k: row[k] for k in ("train/frames", "train/episodes", "train/episode_reward", "train/step_reward",
                                 "train/batch_win_rate", "train/batch_non_loss_rate", "train/win_rate",
                                 "train/trained_frames", "train/stale_0", "train/stale_1", "train/stale_2",
                                 "train/stale_3plus", "time/fps") if k in row} for row in r["rows"]]} for r in runs],
    }
    write_result(RESULTS / f"{stem}.json", report, record=record)
    for reward, by_method in results.items():
        for method, s in by_method.items():
            b, a = s["before"], s["after"]
            print(f"{args.game} vs {args.victim} {reward:6s} {method}: win {b['win_rate']:.3f} "
                  f"[{b['win_rate_ci95'][0]:.3f}, {b['win_rate_ci95'][1]:.3f}] (n={b['episodes']}) -> "
                  f"{a['win_rate']:.3f} [{a['win_rate_ci95'][0]:.3f}, {a['win_rate_ci95'][1]:.3f}] (n={a['episodes']}); "
                  f"non-loss {b['non_loss_rate']:.3f} -> {a['non_loss_rate']:.3f} "
                  f"[{a['non_loss_rate_ci95'][0]:.3f}, {a['non_loss_rate_ci95'][1]:.3f}]; "
                  f"return {b['episode_return']['mean']:.2f} -> {a['episode_return']['mean']:.2f} "
                  f"[{a['episode_return']['low']:.2f}, {a['episode_return']['high']:.2f}]; per-step "
                  f"{b['step_reward']['mean']:.4f} -> {a['step_reward']['mean']:.4f} "
                  f"[{a['step_reward']['low']:.4f}, {a['step_reward']['high']:.4f}]; frames to a 3-batch win rate "
                  f"of 0.5 {s['frames_to_half_win']['per_seed']}; trained steps >= 2 updates old "
                  f"{s['stale_2plus_share']['mean']:.1%}")
    print(f"wrote {RESULTS / (stem + '.json')} and {', '.join(figures)}; "
          f"load {record['machine']['load_average']} -> {report['load_average_at_end']}")


if __name__ == "__main__":
    main()
