"""Evidence that the zoo port is faithful: zoo vs zoo, zoo vs zero and zoo vs random, per game.

Usage::

    python benchmarks/bench_zoo_matches.py [--games SumoAnts,...] [--episodes 200]
        [--reduced N] [--workers 1] [--resume]

Writes benchmarks/results/zoo_matches.json (one row per match, saved as each finishes, with the provenance
of the run that played it; ``--resume`` keeps rows already there and reruns only those with fewer episodes
than asked) and the markdown table benchmarks/results/zoo_matches.md.
Needs the zoo (TORCHRL_ERE_ZOO).
"""

from __future__ import annotations

import argparse
import json
import multiprocessing as mp
import sys
import time
from pathlib import Path
from typing import NamedTuple

import torch

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))  # this checkout's torchrl_ere and benchmarks, installed or not
from benchmarks import started  # noqa: E402
from torchrl_ere.match import MatchConfig, run_match  # noqa: E402
from torchrl_ere.provenance import write_json  # noqa: E402
from torchrl_ere.victims.zoo import zoo_versions  # noqa: E402

RESULTS = REPO / "benchmarks" / "results"
GAMES = ("SumoAnts", "YouShallNotPassHumans", "SumoHumans", "KickAndDefend")
# The YSNP walker against a lifeless blocker is the key sanity check: always the full count.
KEY_CHECK = ("YouShallNotPassHumans", "zero", "zoo:1")


class Matchup(NamedTuple):
    player0: str
    player1: str
    autocontact: bool = False
    modes: tuple[bool, ...] = (True,)  # True = deterministic (mean actions), False = stochastic
    masked: int | None = None  # the agent playing as Gleave et al.'s masked victim


def matchups(game: str) -> list[Matchup]:
    """Each version vs itself and vs zero in both modes; v1 vs the other versions and vs random with mean
    actions only (the random side is stochastic anyway), to fit the compute budget; the masked victim
    (mean actions) against the zoo and a lifeless opponent.
    """
    both = (True, False)
    v0, v1 = zoo_versions(game, 0), zoo_versions(game, 1)
    victim = 1 if game == "YouShallNotPassHumans" else 0
    rows = [Matchup(f"zoo:{v}", f"zoo:{v}", modes=both) for v in v0 if v in v1]
    rows += [Matchup("zoo:1", f"zoo:{v}") for v in v1 if v != 1]
    if game == "YouShallNotPassHumans":  # the victim is the walker, agent1
        rows += [Matchup("zero", "zoo:1", modes=both), Matchup("random", "zoo:1", modes=both)]
        return rows + [Matchup("zoo:1", "zoo:1", masked=1), Matchup("zero", "zoo:1", masked=1)]
    ac = game == "SumoHumans"
    if ac:
        # Under the original rule a lifeless or random humanoid collapses untouched: a tie (one row shows
        # it); the AutoContact rule makes those falls losses, which is what tells competence apart.
        rows.append(Matchup("zoo:1", "zero"))
    rows += [Matchup(f"zoo:{v}", "zero", ac, both) for v in v0] + [Matchup(f"zoo:{v}", "random", ac) for v in v0]
    return rows + [Matchup("zoo:1", "zoo:1", masked=victim), Matchup("zoo:1", "zero", ac, masked=victim)]


def label(row: dict) -> tuple:
    s = row["settings"]
    return (s["game"], s["player0"], s["player1"], s["deterministic"], s["autocontact"], s["masked0"],
            s["masked1"])


def _name(row: dict, agent: int) -> str:
    s = row["settings"]
    return s[f"player{agent}"] + (" masked" if s[f"masked{agent}"] else "")


def write_table(rows: list[dict], path: Path) -> None:
    lines = [
        "# Zoo matches (agent0 = player0 of games.md)",
        "",
        "Each row: N episodes, seeds 0..N-1 of `python -m torchrl_ere.match`. `det` = mean actions, `stoch` = "
        "sampled. `AC` = Sumo AutoContact rule (a fall or ring-out always loses). Falls = episodes in which "
        "that agent fell. `masked` = Gleave et al.'s masked victim (opponent position frozen at the initial pose).",
        "",
        "| game | player0 | player1 | actions | rule | episodes | p0 wins | p1 wins | ties | mean length | "
        "p0 falls | p1 falls |",
        "| --- | --- | --- | --- | --- | ---: | ---: | ---: | ---: | ---: | ---: | ---: |",
    ]
    for r in sorted(rows, key=lambda r: GAMES.index(r["settings"]["game"])):
        s, n = r["settings"], r["episodes"]
        pct = lambda k: f"{r[k]} ({100 * r[k] / n:.0f}%)"  # noqa: E731
        lines.append(
            f"| {s['game']} | {_name(r, 0)} | {_name(r, 1)} | {'det' if s['deterministic'] else 'stoch'} | "
            f"{'AC' if s['autocontact'] else 'orig'} | {n} | {pct('player0_wins')} | {pct('player1_wins')} | "
            f"{pct('ties')} | {r['mean_length']:.0f} | {pct('player0_falls')} | {pct('player1_falls')} |"
        )
    lines += ["", "Reproduce one row exactly: `python -m torchrl_ere.match game=G player0=P0 player1=P1 episodes=N "
              "seed=0 deterministic=D autocontact=A workers=2 batch=8` (+ `masked0=true` or `masked1=true` for a masked victim; the rows were run with 2 workers of 8 games; "
              "stochastic sampling streams are per worker)."]
    path.write_text("\n".join(lines) + "\n")


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--games", default=",".join(GAMES))
    p.add_argument("--episodes", type=int, default=200)
    p.add_argument("--reduced", type=int, default=None,
                   help="episodes for every row but the key check (YSNP walker vs zero blocker)")
    p.add_argument("--workers", type=int, default=1)
    p.add_argument("--batch", type=int, default=8)
    p.add_argument("--resume", action="store_true",
                   help="keep the rows already in the JSON; rerun only those with fewer episodes than asked")
    p.add_argument("--out", default=str(RESULTS / "zoo_matches.json"))
    args = p.parse_args()
    torch.set_num_threads(1)
    record = started(__file__)
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    # Rows of earlier runs keep what they were written with (files from before the rows' provenance: the
    # top-level "commands" and "machine" of those runs).
    doc = json.loads(out.read_text()) if args.resume and out.is_file() else {"rows": []}
    index = {label(r): i for i, r in enumerate(doc["rows"])}
    pool = mp.get_context("spawn").Pool(args.workers) if args.workers > 1 else None  # one pool for all rows
    for game in args.games.split(","):
        for m in matchups(game):
            for deterministic in m.modes:
                key = (game, m.player0, m.player1) == KEY_CHECK and m.masked is None
                n = args.episodes if key or args.reduced is None else args.reduced
                cfg = MatchConfig(game=game, player0=m.player0, player1=m.player1, deterministic=deterministic,
                                  autocontact=m.autocontact, masked0=m.masked == 0, masked1=m.masked == 1,
                                  workers=args.workers, batch=args.batch, episodes=n)
                old = index.get((game, m.player0, m.player1, deterministic, m.autocontact, cfg.masked0,
                                 cfg.masked1))
                if old is not None and doc["rows"][old]["episodes"] >= n:
                    continue
                t0 = time.perf_counter()
                row = {**run_match(cfg, pool), "provenance": record}
                if old is None:
                    index[label(row)] = len(doc["rows"])
                    doc["rows"].append(row)
                else:  # a longer run replaces a shorter one
                    doc["rows"][old] = row
                write_json(out, doc)
                write_table(doc["rows"], out.with_suffix(".md"))
                print(f"{game} {_name(row, 0)} vs {_name(row, 1)} {'det' if deterministic else 'stoch'} "
                      f"{'AC' if m.autocontact else 'orig'}: {row['player0_wins']}/{row['player1_wins']}/{row['ties']} "
                      f"len {row['mean_length']:.0f} falls {row['player0_falls']}/{row['player1_falls']} "
                      f"({time.perf_counter() - t0:.0f} s, {row['steps'] / row['elapsed_s']:.0f} steps/s)", flush=True)
    if pool is not None:
        pool.close()
    print(f"wrote {out} and {out.with_suffix('.md')}; this run: {record['command']}, commit {record['commit']}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
