"""A study grid's cost: the machine's trained frames/s for PPO and ERE runs in each layout, side by side.

A study is a grid of runs, so what decides its wall time is the frames per second of the whole
machine, not of one run. Every layout below trains the study's own runs (``python -m
torchrl_ere.train``, YouShallNotPassHumans against zoo victim 1, the paper's batch of 16,384 frames
from 128 games x 128 steps, the paper's PPO settings) for ``--frames`` frames per run:

* ``parallel_1t``: the runs at once, one physics and one torch thread each (the study's layout until now);
* ``serial_2t``: one run after another, two physics and two torch threads each (``experiment=paper``'s);
* ``parallel_2t``: the runs at once, two threads each (oversubscribed on two cores).

This script polls every run's ``metrics.jsonl`` and stamps each row with the wall time it appeared.
A run's speed in a layout is its frames per second between its first and its last row inside the window
where every run of that layout was training (a run alone is its own window), so the first iteration
(start-up, the first landing) is never counted, and neither are runs that sped up once a neighbour ended.
The machine's rate for a grid of as many PPO as ERE runs is the sum of the concurrent speeds (parallel
layouts), or ``2 / (1 / ppo + 1 / ere)`` when the runs go one after another (every run trains the same frames).
Beside it are each run's median physics share of an iteration (``time/physics_share``: the in-run CPU time of
``mj_step`` x frame skip + ``mj_rnePostConstraint`` over the physics threads, divided by the iteration's
wall time), its ERE revision time and the age of its trained data.

``--repeats`` runs the whole set that many times, layouts interleaved, so a slow phase of the VM hits
every layout; the table gives medians over repeats. A ``--methods`` entry may carry overrides after ``@``
(``ere@memory.precision=bfloat16``): a variant of a method, measured under that whole string.

Run: ``python benchmarks/bench_grid.py`` (about 20 minutes on 2 cores at the defaults; writes
``benchmarks/results/bench_grid.json``).
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))
from torchrl_ere.provenance import write_result  # noqa: E402

RESULTS = REPO / "benchmarks" / "results" / "bench_grid.json"
#: layout -> (runs at once, threads per run)
LAYOUTS = {"parallel_1t": (True, 1), "serial_2t": (False, 2), "parallel_2t": (True, 2)}


def train_command(args, variant: str, threads: int, run_dir: Path) -> list[str]:
    method, *overrides = variant.split("@")
    return [sys.executable, "-m", "torchrl_ere.train", f"env={args.game}", f"method={method}", *overrides, "seed=0",
            f"victim.spec={args.victim}", f"experiment.total_frames={args.frames}",
            f"experiment.frames_per_batch={args.batch}", f"experiment.games_per_worker={args.games}",
            f"experiment.threads_per_worker={threads}", f"experiment.threads={threads}",
            "experiment.progress_bar=false", f"hydra.run.dir={run_dir}"]


def watch(commands: dict[str, list[str]], dirs: dict[str, Path]) -> dict[str, list[tuple[float, dict]]]:
    """Start ``commands`` at once; each run's metric rows with the wall time (s since start) each appeared."""
    start = time.perf_counter()
    procs = {name: subprocess.Popen(cmd, cwd=REPO, stdout=subprocess.DEVNULL, stderr=open(dirs[name] / "stderr.log", "w"))
             for name, cmd in commands.items()}
    rows: dict[str, list[tuple[float, dict]]] = {name: [] for name in commands}
    while True:
        running = [name for name, p in procs.items() if p.poll() is None]
        now = time.perf_counter() - start
        for name in commands:
            path = dirs[name] / "metrics.jsonl"
            if path.is_file():
                complete = [line for line in path.read_text().split("\n")[:-1] if line.strip()]  # not a partial last line
                rows[name] += [(now, json.loads(line)) for line in complete[len(rows[name]):]]
        if not running:
            break
        time.sleep(0.2)
    for name, p in procs.items():
        if p.returncode != 0:
            raise SystemExit(f"{name} failed ({p.returncode}): {' '.join(commands[name])}; see {dirs[name] / 'stderr.log'}")
    return rows


def speed(stamped: list[tuple[float, dict]], window: tuple[float, float]) -> float | None:
    """Frames per second between the first and the last row that appeared inside ``window``."""
    inside = [(t, r) for t, r in stamped if window[0] <= t <= window[1]]
    if len(inside) < 2:
        return None
    frames = inside[-1][1]["train/frames"] - inside[0][1]["train/frames"]
    return frames / (inside[-1][0] - inside[0][0])


def median_of(stamped: list[tuple[float, dict]], key: str) -> float | None:
    values = [r[key] for _, r in stamped[1:] if r.get(key) is not None]
    return statistics.median(values) if values else None


def describe(stamped: list[tuple[float, dict]], window: tuple[float, float]) -> dict:
    rows = [r for _, r in stamped[1:]]
    return {"frames_per_s": speed(stamped, window), "iterations": len(stamped),
            "median_fps_after_first": median_of(stamped, "time/fps"),
            "physics_share": median_of(stamped, "time/physics_share"),
            "physics_s_per_iteration": median_of(stamped, "time/physics"),
            "iteration_s": median_of(stamped, "time/iteration"), "revise_s": median_of(stamped, "time/revise"),
            "ppo_s": median_of(stamped, "time/ppo"), "collect_s": median_of(stamped, "time/collect"),
            "mean_age": statistics.fmean(r["train/mean_age"] for r in rows) if rows else None}


def measure(args, layout: str, work: Path) -> dict:
    together, threads = LAYOUTS[layout]
    dirs = {m: work / f"{layout}_{i}_{m.split('@')[0]}" for i, m in enumerate(args.methods)}  # no '=' in a run dir
    for d in dirs.values():
        d.mkdir(parents=True)
    commands = {m: train_command(args, m, threads, dirs[m]) for m in args.methods}
    if together:
        stamped = watch(commands, dirs)
        window = (max(s[0][0] for s in stamped.values()), min(s[-1][0] for s in stamped.values()))
        runs = {m: describe(stamped[m], window) for m in args.methods}
        machine = sum(r["frames_per_s"] for r in runs.values()) if all(r["frames_per_s"] for r in runs.values()) else None
    else:
        runs = {}
        for m in args.methods:
            stamped = watch({m: commands[m]}, {m: dirs[m]})[m]
            runs[m] = describe(stamped, (stamped[0][0], stamped[-1][0]))
        machine = len(runs) / sum(1 / r["frames_per_s"] for r in runs.values())
    return {"layout": layout, "runs_at_once": len(args.methods) if together else 1, "threads_per_run": threads,
            "machine_frames_per_s": machine, "runs": runs}


def main(argv: list[str] | None = None) -> dict:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--layouts", nargs="+", default=list(LAYOUTS), choices=list(LAYOUTS))
    parser.add_argument("--methods", nargs="+", default=["ppo", "ere"])
    parser.add_argument("--game", default="YouShallNotPassHumans")
    parser.add_argument("--victim", default="zoo:1")
    parser.add_argument("--batch", type=int, default=16_384)
    parser.add_argument("--games", type=int, default=128)
    parser.add_argument("--frames", type=int, default=8 * 16_384, help="frames per run")
    parser.add_argument("--repeats", type=int, default=2)
    parser.add_argument("--out", type=Path, default=RESULTS)
    args = parser.parse_args(argv)
    os.environ.setdefault("MUJOCO_GL", "egl")

    measured = []
    with tempfile.TemporaryDirectory() as tmp:
        for repeat in range(args.repeats):
            order = args.layouts if repeat % 2 == 0 else args.layouts[::-1]
            for layout in order:
                result = measure(args, layout, Path(tmp) / str(repeat))
                measured.append({"repeat": repeat, **result})
                cells = ", ".join(f"{m} {r['frames_per_s'] or float('nan'):.0f}/s physics {r['physics_share'] or float('nan'):.2f}"
                                  for m, r in result["runs"].items())
                print(f"[{repeat}] {layout:12s} machine {result['machine_frames_per_s'] or float('nan'):6.0f} frames/s ({cells})",
                      flush=True)

    summary = {}
    for layout in args.layouts:
        rows = [r for r in measured if r["layout"] == layout]
        summary[layout] = {
            "machine_frames_per_s": statistics.median(r["machine_frames_per_s"] for r in rows if r["machine_frames_per_s"]),
            **{m: {key: statistics.median(v) if (v := [r["runs"][m][key] for r in rows if r["runs"][m][key] is not None]) else None
                   for key in ("frames_per_s", "physics_share", "iteration_s", "revise_s", "ppo_s", "mean_age")}
               for m in args.methods}}
    best = max(summary, key=lambda k: summary[k]["machine_frames_per_s"])
    ratios = {k: summary[k]["machine_frames_per_s"] / summary["parallel_1t"]["machine_frames_per_s"]
              for k in summary} if "parallel_1t" in summary else {}
    print(f"\n{'layout':12s} {'machine frames/s':>16s} {'vs parallel_1t':>14s}  per run: frames/s, physics share, mean age")
    for layout, s in summary.items():
        per = "; ".join(f"{m} {s[m]['frames_per_s']:.0f}, {s[m]['physics_share']:.2f}, {s[m]['mean_age']:.2f}" for m in args.methods)
        print(f"{layout:12s} {s['machine_frames_per_s']:16.0f} {ratios.get(layout, float('nan')):14.2f}  {per}")
    print(f"winner: {best}")
    result = {"what": f"machine trained frames/s of a {'/'.join(args.methods)} grid on {args.game} vs {args.victim}, "
                      f"{args.batch} frames per batch from {args.games} games, {args.frames} frames per run, "
                      f"medians over {args.repeats} repeats (layouts interleaved)",
              "summary": summary, "ratio_to_parallel_1t": ratios, "winner": best, "measured": measured}
    write_result(args.out, result, [sys.argv[0], *(argv if argv is not None else sys.argv[1:])])
    print(f"wrote {args.out}")
    return result


if __name__ == "__main__":
    main()
