"""The match command: arguments, a short run from the command line, parallel workers, replay."""

from __future__ import annotations

import dataclasses
import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

from torchrl_ere.match import MatchConfig, main, parse_args, run_match, summarize

REPO = Path(__file__).resolve().parents[1]


def test_parse_args():
    cfg = parse_args(["game=SumoHumans", "player0=zoo:2", "player1=zero", "episodes=3", "seed=4",
                      "deterministic=false", "autocontact=true"])
    assert cfg == MatchConfig(game="SumoHumans", player0="zoo:2", player1="zero", episodes=3, seed=4,
                              deterministic=False, autocontact=True)
    with pytest.raises(ValueError, match=r"bad argument 'rounds=3'.*'episodes'"):
        parse_args(["rounds=3"])
    with pytest.raises(ValueError, match="deterministic='maybe': expected true or false"):
        parse_args(["deterministic=maybe"])
    with pytest.raises(ValueError, match="episodes and batch must be >= 1"):
        parse_args(["episodes=0"])


def test_summarize_counts():
    results = [{"episode": 0, "winner": 0, "length": 10, "fell": [False, True]},
               {"episode": 1, "winner": -1, "length": 500, "fell": [False, False]},
               {"episode": 2, "winner": 1, "length": 30, "fell": [True, True]}]
    s = summarize(MatchConfig(episodes=3), results, 1.0)
    assert (s["episodes"], s["player0_wins"], s["player1_wins"], s["ties"]) == (3, 1, 1, 1)
    assert s["mean_length"] == 180.0 and (s["player0_falls"], s["player1_falls"]) == (1, 2)
    assert s["settings"]["episodes"] == 3


EPISODES, MIN_WINS = 20, 15
"""The zoo walker against a lifeless blocker: 20 episodes, at least 15 passes required.

Which episodes it loses depends on how the CPU rounds the (chaotic) physics: 19 of 20 both on this
project's machine and on an AMD EPYC (avx512), yet 2 episodes were both won on one and split on the
other, so an exact count of a few episodes is a coin toss between CPUs. A walker that does not work
(a random player: 0 of 20) passes almost never, so 15 of 20 still fails a broken port."""


@pytest.mark.zoo
@pytest.mark.slow
def test_match_command_line(zoo_dir):
    env = dict(os.environ, TORCHRL_ERE_ZOO=str(zoo_dir), PYTHONPATH=str(REPO))
    out = subprocess.run(
        [sys.executable, "-m", "torchrl_ere.match", "game=YouShallNotPassHumans", "player0=zero",
         "player1=zoo:1", f"episodes={EPISODES}", "seed=0", "deterministic=true", "autocontact=false",
         f"batch={EPISODES}"],
        cwd=REPO, env=env, capture_output=True, text=True, timeout=180,
    )
    assert out.returncode == 0, out.stderr
    summary = json.loads(out.stdout.strip().splitlines()[-1])
    assert summary["episodes"] == EPISODES
    assert summary["player0_wins"] + summary["player1_wins"] + summary["ties"] == EPISODES
    assert summary["settings"]["player1"] == "zoo:1" and summary["settings"]["deterministic"] is True
    # The zoo walker reaches the goal against a lifeless blocker (the key sanity check of the port).
    assert summary["player1_wins"] >= MIN_WINS, summary
    assert summary["player1_falls"] <= EPISODES - MIN_WINS, summary
    assert 50 < summary["mean_length"] < 500


def test_match_command_rejects_bad_arguments(capsys):
    assert main(["game"]) == 2 and "expected key=value" in capsys.readouterr().err


def test_parallel_workers_play_the_same_episodes():
    """Episode i gets the same reset seed however episodes are spread over workers and batches."""
    cfg = MatchConfig(game="YouShallNotPassHumans", player0="zero", player1="zero", episodes=3, seed=1)
    one = run_match(dataclasses.replace(cfg, workers=1, batch=2))
    two = run_match(dataclasses.replace(cfg, workers=2, batch=1))
    assert (one["workers"], two["workers"]) == (1, 2) and two["episodes"] == 3
    for key in ("player0_wins", "player1_wins", "ties", "mean_length", "player0_falls", "player1_falls"):
        assert one[key] == two[key]
    assert one["player0_wins"] == 3 and one["player1_falls"] == 3  # a lifeless walker falls: blocker wins
