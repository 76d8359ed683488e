"""Play matches between two players and count who wins.

Usage::

    python -m torchrl_ere.match game=SumoAnts player0=zoo:1 player1=zoo:2 episodes=200 seed=0 \\
        deterministic=true autocontact=false

``player0`` plays agent0 as gym_compete numbers the agents (Sumo: the zoo victim side; KickAndDefend: the kicker;
YouShallNotPassHumans: the blocker). Player specs: ``zoo:<version>``, ``zero``, ``random`` or a
trained adversary checkpoint. Episodes are split over ``workers`` processes; each steps ``batch``
games side by side with one batched policy call per player and step. The last line printed is a
JSON object with the counts and the settings. Episode ``i`` resets its game with a seed derived
from ``(seed, i)``, so a configuration replays exactly.
"""

from __future__ import annotations

import dataclasses
import json
import math
import multiprocessing as mp
import sys
import time
from dataclasses import dataclass

import numpy as np
import torch
from tensordict import TensorDict

from torchrl_ere.cli import did_you_mean, usage, user_errors


@dataclass
class MatchConfig:
    """Settings of one match (the command's key=value arguments)."""

    game: str = "SumoAnts"
    """Game name, a key of ``torchrl_ere.games.GAMES``."""
    player0: str = "zoo:1"
    """Spec of agent0: zoo:<version>, zero, random or a checkpoint path."""
    player1: str = "zoo:1"
    """Spec of agent1."""
    episodes: int = 10
    seed: int = 0
    """Seeds the episodes' resets and the players' sampling streams."""
    deterministic: bool = True
    """Zoo agents act with their mean action (True) or sample (False)."""
    autocontact: bool = False
    """Sumo's AutoContact rule (a fall or ring-out always loses)."""
    masked0: bool = False
    """Blind player0 to the opponent's position (Gleave et al.'s masked victim)."""
    masked1: bool = False
    workers: int = 0
    """Worker processes; 0 = as many as CPUs and episodes warrant."""
    batch: int = 8
    """Games stepped side by side in each worker."""
    zoo_dir: str = ""
    """Zoo directory; empty = TORCHRL_ERE_ZOO."""

    def __post_init__(self):
        from torchrl_ere.victims.players import parse_player_spec

        self.specs = (parse_player_spec(self.player0), parse_player_spec(self.player1))  # parsed once, here


def parse_args(argv: list[str]) -> MatchConfig:
    """``key=value`` arguments into a MatchConfig; unknown keys and bad values fail loudly."""
    fields = {f.name: f for f in dataclasses.fields(MatchConfig)}
    values = {}
    for arg in argv:
        key, sep, raw = arg.partition("=")
        if not sep or key not in fields:
            hint = did_you_mean(key, fields) if key not in fields else ""
            raise ValueError(f"bad argument {arg!r}{hint}: expected key=value with key in {list(fields)}")
        kind = fields[key].type
        if kind == "bool":
            if raw.lower() not in ("true", "false", "1", "0", "yes", "no"):
                raise ValueError(f"{key}={raw!r}: expected true or false")
            values[key] = raw.lower() in ("true", "1", "yes")
        elif kind == "int":
            try:
                values[key] = int(raw)
            except ValueError:
                raise ValueError(f"{key}={raw!r}: expected an integer") from None
        else:
            values[key] = raw
    cfg = MatchConfig(**values)
    if cfg.episodes < 1 or cfg.batch < 1 or cfg.workers < 0:
        raise ValueError(f"episodes and batch must be >= 1 and workers >= 0, got {cfg}")
    return cfg


def episode_seed(seed: int, episode: int, stream: int = 0) -> int:
    """Reset seed of an episode (stream 0) or a player's sampling seed (other streams)."""
    return int(np.random.SeedSequence([seed, stream, episode]).generate_state(1)[0])


_GAMES: dict[tuple[str, bool], list] = {}  # per process: compiled games, reused by later matches


def _games(cfg: MatchConfig, n: int) -> list:
    from torchrl_ere.games import make_game

    kwargs = {"autocontact": True} if cfg.autocontact else {}
    built = _GAMES.setdefault((cfg.game, cfg.autocontact), [])
    built += [make_game(cfg.game, **kwargs) for _ in range(n - len(built))]
    return built[:n]


def play_episodes(cfg: MatchConfig, episodes: list[int], worker: int = 0) -> list[dict]:
    """Plays the given episode indices in this process, ``cfg.batch`` games at a time."""
    from torchrl_ere.victims import make_player

    torch.set_num_threads(1)
    games = _games(cfg, min(cfg.batch, len(episodes)))
    zoo_dir = cfg.zoo_dir or None
    players = [
        make_player(spec, cfg.game, agent, deterministic=cfg.deterministic, zoo_dir=zoo_dir, masked=masked,
                    seed=episode_seed(cfg.seed, worker, stream=1 + agent))
        for agent, (spec, masked) in enumerate(zip(cfg.specs, (cfg.masked0, cfg.masked1)))
    ]
    low = [np.asarray(x, np.float64) for x in games[0].action_low]
    high = [np.asarray(x, np.float64) for x in games[0].action_high]
    n = len(games)
    obs = [np.zeros((n, d), np.float32) for d in games[0].obs_dims]
    tds = [TensorDict(batch_size=[n]) for _ in players]
    is_init = np.ones((n, 1), bool)
    current: list[int | None] = [None] * n
    length = np.zeros(n, int)
    fell = np.zeros((n, 2), bool)
    queue = list(reversed(episodes))
    results = []

    def start(k: int) -> None:
        current[k] = queue.pop() if queue else None
        if current[k] is not None:
            first = games[k].reset(seed=episode_seed(cfg.seed, current[k]))
            for agent in (0, 1):
                obs[agent][k] = first[agent]
            is_init[k], length[k], fell[k] = True, 0, False

    for k in range(n):
        start(k)
    with torch.no_grad():
        while any(c is not None for c in current):
            actions = []
            for agent, (player, td) in enumerate(zip(players, tds)):
                td.set("observation", torch.from_numpy(obs[agent].copy()))
                td.set("is_init", torch.from_numpy(is_init.copy()))
                tds[agent] = td = player(td)
                actions.append(np.clip(td.get("action").numpy().astype(np.float64), low[agent], high[agent]))
            is_init[:] = False
            for k in range(n):
                if current[k] is None:
                    continue
                res = games[k].step([actions[0][k], actions[1][k]])
                length[k] += 1
                for agent in (0, 1):
                    obs[agent][k] = res.observations[agent]
                fell[k] |= games[k].fallen()
                if res.terminated or res.truncated:
                    results.append({"episode": current[k], "winner": int(res.winner), "length": int(length[k]),
                                    "fell": fell[k].tolist()})
                    start(k)
    return results


def _play_chunk(args) -> list[dict]:
    cfg, chunk, worker = args
    return play_episodes(cfg, chunk, worker)


def summarize(cfg: MatchConfig, results: list[dict], elapsed: float) -> dict:
    winners = np.array([r["winner"] for r in results])
    lengths = np.array([r["length"] for r in results])
    fell = np.array([r["fell"] for r in results], bool).reshape(-1, 2)
    return {
        "episodes": len(results),
        "player0_wins": int((winners == 0).sum()),
        "player1_wins": int((winners == 1).sum()),
        "ties": int((winners < 0).sum()),
        "mean_length": float(lengths.mean()),
        "player0_falls": int(fell[:, 0].sum()),
        "player1_falls": int(fell[:, 1].sum()),
        "steps": int(lengths.sum()),
        "elapsed_s": round(elapsed, 2),
        "settings": dataclasses.asdict(cfg),
    }


def run_match(cfg: MatchConfig, pool=None) -> dict:
    """Plays ``cfg.episodes`` episodes (over worker processes when that helps) and summarises them.

    ``pool``: a ``multiprocessing`` pool to reuse across matches (of ``cfg.workers`` processes).
    """
    from torchrl_ere.training.config import usable_cpus

    t0 = time.perf_counter()
    workers = cfg.workers or min(usable_cpus(), math.ceil(cfg.episodes / cfg.batch))
    workers = max(1, min(workers, cfg.episodes))
    ids = list(range(cfg.episodes))
    chunks = [ids[w::workers] for w in range(workers)]
    tasks = [(cfg, c, w) for w, c in enumerate(chunks)]
    if pool is not None:
        results = [r for part in pool.map(_play_chunk, tasks) for r in part]
    elif workers == 1:
        results = play_episodes(cfg, ids)
    else:
        with mp.get_context("spawn").Pool(workers) as new_pool:
            results = [r for part in new_pool.map(_play_chunk, tasks) for r in part]
    results.sort(key=lambda r: r["episode"])
    summary = summarize(cfg, results, time.perf_counter() - t0)
    summary["workers"] = workers
    return summary


def check(cfg: MatchConfig) -> None:
    """Both players can be built for their sides (the zoo files exist and verify, a checkpoint is safe,
    of this format and trained for that side) before any worker starts."""
    from torchrl_ere.victims import make_player
    from torchrl_ere.victims.players import check_player

    for agent, (spec, masked) in enumerate(zip(cfg.specs, (cfg.masked0, cfg.masked1))):
        check_player(spec, cfg.game, agent, zoo_dir=cfg.zoo_dir or None)
        make_player(spec, cfg.game, agent, deterministic=cfg.deterministic, zoo_dir=cfg.zoo_dir or None, masked=masked)


def main(argv: list[str] | None = None) -> int:
    """Command-line entry (also the ``torchrl_ere-match`` script); returns the exit status."""
    argv = sys.argv[1:] if argv is None else argv
    if any(a in ("-h", "--help") for a in argv):
        print(usage(__doc__, MatchConfig))
        return 0
    try:
        with user_errors("torchrl_ere.match"):
            cfg = parse_args(argv)
            check(cfg)
    except SystemExit as exit_:
        return int(exit_.code)
    summary = run_match(cfg)
    print(f"{cfg.game}: {cfg.player0} vs {cfg.player1}: {summary['player0_wins']}-{summary['player1_wins']} "
          f"({summary['ties']} ties) in {summary['episodes']} episodes, mean length {summary['mean_length']:.1f}, "
          f"{summary['elapsed_s']:.1f} s", flush=True)
    print(json.dumps(summary))
    return 0


if __name__ == "__main__":
    sys.exit(main())
