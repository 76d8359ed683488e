"""End-to-end training on the real SumoAnts game: smoke runs (ERE, PPO), resume, determinism."""

from __future__ import annotations

import math
import os
import subprocess
import sys
from pathlib import Path

import pytest
import torch
from hydra import compose, initialize_config_dir

from torchrl_ere import CONFIG_DIR
from torchrl_ere.training import train
from torchrl_ere.training.checkpoint import load_checkpoint
from torchrl_ere.training.config import register_configs, to_train_config
from torchrl_ere.training.metrics import read_metrics

pytestmark = pytest.mark.slow

REPO = Path(__file__).resolve().parents[1]

TINY = ["experiment=smoke", "experiment.total_frames=1000", "experiment.frames_per_batch=500"]  # 2 batches of 500


def config(*overrides: str):
    register_configs()
    with initialize_config_dir(config_dir=str(CONFIG_DIR), version_base="1.3"):
        return to_train_config(compose("config", overrides=list(overrides)))


def without_timings(rows):
    return [{k: v for k, v in row.items() if not k.startswith("time/")} for row in rows]


@pytest.mark.zoo
def test_smoke_ere_command_against_a_zoo_victim(zoo_dir, tmp_path):
    env = {**os.environ, "PYTHONPATH": str(REPO), "TORCHRL_ERE_ZOO": str(zoo_dir), "MUJOCO_GL": "egl"}
    res = subprocess.run([sys.executable, "-m", "torchrl_ere.train", "experiment=smoke", f"hydra.run.dir={tmp_path}"],
                         cwd=tmp_path, env=env, capture_output=True, text=True, timeout=240)
    assert res.returncode == 0, res.stdout[-3000:] + res.stderr[-3000:]
    assert "final rates over the last" in res.stdout.splitlines()[-1] and "non-loss" in res.stdout.splitlines()[-1]
    rows = read_metrics(tmp_path / "metrics.jsonl")
    assert [r["train/frames"] for r in rows] == [1000.0, 2000.0]
    for key in ("train/win_rate", "train/tie_rate", "train/non_loss_rate", "ere/memory_loss", "ere/revised_frac",
                "ere/delta_mean", "loss/objective", "loss/critic", "time/collect", "time/revise", "time/gae",
                "time/ppo", "time/fps", "victim/deterministic"):
        assert key in rows[-1], key
    assert not (tmp_path / "logs").exists()  # logger=jsonl, the default: metrics.jsonl and no torchrl logger
    state = load_checkpoint(tmp_path)
    assert state["frames"] == 2000 and state["config"]["victim"]["spec"] == "zoo:1"
    assert state["revision_state"]["group.episodes"].item() == sum(r["ere/episodes"] for r in rows)
    # Unfinished episodes' fragments stay out of the checkpoint: a resumed run could never finish them
    # (whether this run ended with some held depends on its episodes; test_ere_revision holds some for sure).
    assert state["revision_state"]["assembler._extra_state"] == {"held": None}
    assert set(state["rng"]) == {"python", "numpy", "torch"}


@pytest.mark.zoo
def test_smoke_ppo_has_no_revision(zoo_dir, tmp_path):
    final = train(config(*TINY, "revision=none", f"victim.zoo_dir={zoo_dir}"), tmp_path)
    assert final["frames"] == 1000
    rows = read_metrics(tmp_path / "metrics.jsonl")
    assert not any(k.startswith("ere/") for k in rows[-1])
    assert all(r["train/trained_frames"] == 500 for r in rows)  # PPO trains on the batch as collected
    state = load_checkpoint(tmp_path)
    assert state["revision_state"] is None and state["reward_norm_state"]["carry"].shape == (2,)


@pytest.mark.zoo
def test_same_seed_same_frames_identical_metrics(zoo_dir, tmp_path):
    overrides = (*TINY, f"victim.zoo_dir={zoo_dir}", "seed=3")
    train(config(*overrides), tmp_path / "a")
    train(config(*overrides), tmp_path / "b")
    a, b = (without_timings(read_metrics(tmp_path / x / "metrics.jsonl")) for x in "ab")
    assert len(a) == 2 and a == b
    wa, wb = (load_checkpoint(tmp_path / x)["policy_state_dict"] for x in "ab")
    assert all(torch.equal(wa[k], wb[k]) for k in wa)


@pytest.mark.zoo
def test_resume_continues_to_the_same_frame_count_with_the_revision_state(zoo_dir, tmp_path):
    overrides = ("experiment=smoke", "experiment.total_frames=1500", "experiment.frames_per_batch=500",
                 f"victim.zoo_dir={zoo_dir}", "experiment.checkpoint_every=100")
    first = train(config(*overrides, "experiment.stop_after=1"), tmp_path)
    assert first["stopped"] and first["frames"] == 500
    part1 = load_checkpoint(tmp_path)
    memory1 = {k: v.clone() for k, v in part1["revision_state"].items() if k.startswith("memory.") and torch.is_tensor(v)}
    episodes1 = part1["revision_state"]["group.episodes"].item()

    final = train(config(*overrides, "resume=true"), tmp_path)
    assert final["frames"] == 1500 and not final["stopped"]
    rows = read_metrics(tmp_path / "metrics.jsonl")
    assert [r["train/frames"] for r in rows] == [500.0, 1000.0, 1500.0]
    assert [r["train/iteration"] for r in rows] == [1.0, 2.0, 3.0]
    end = load_checkpoint(tmp_path)["revision_state"]
    # Group statistics continue: every episode revised in either process is counted once.
    assert end["group.episodes"].item() == episodes1 + sum(r["ere/episodes"] for r in rows[1:])
    assert end["group.episodes"].item() == sum(r["ere/episodes"] for r in rows)
    # The memory continues from its checkpoint: its running statistics keep counting.
    stats = [k for k in memory1 if k.endswith("count")]
    assert stats and all(end[k].sum() > memory1[k].sum() for k in stats)
    assert not torch.equal(end["memory.head.0.weight"], memory1["memory.head.0.weight"])
    # Nothing left over from the killed run's unfinished episodes.
    held = end["assembler._extra_state"]["held"]
    assert held is None or held["batch_size"] <= 2 * 500

    # A finished run resumed again has nothing left to do.
    again = train(config(*overrides, "resume=true"), tmp_path)
    assert again["frames"] == 1500 and len(read_metrics(tmp_path / "metrics.jsonl")) == 3


@pytest.mark.zoo
def test_the_two_controls_train_against_a_zoo_victim(zoo_dir, tmp_path):
    """method=outcome_shaping: every trained step of a finished episode moved by +-eps with its outcome, no memory
    in the checkpoint; method=ere_heldout: ERE's outputs, the memory fitted."""
    train(config(*TINY, "method=outcome_shaping", "revision.eps=0.5", f"victim.zoo_dir={zoo_dir}"), tmp_path / "shaping")
    rows = read_metrics(tmp_path / "shaping" / "metrics.jsonl")
    shaped = [r for r in rows if r["ere/episodes"] > 0]  # 2 games x 500 steps: the first batch may finish none
    assert len(rows) == 2 and shaped and not any("ere/memory_loss" in r for r in rows)
    for r in shaped:
        assert r["ere/eps_residual_max"] <= 1e-6 and r["ere/unrevised_change_absmax"] in (None, 0)  # None: no tie
        assert r["ere/revised_frac"] == pytest.approx(1 - r["ere/tie_steps"] / r["train/trained_frames"])
    state = load_checkpoint(tmp_path / "shaping")
    assert not any(key.startswith("memory.") for key in state["revision_state"])
    train(config(*TINY, "method=ere_heldout", f"victim.zoo_dir={zoo_dir}"), tmp_path / "heldout")
    rows = read_metrics(tmp_path / "heldout" / "metrics.jsonl")
    assert len(rows) == 2 and math.isfinite(rows[-1]["ere/memory_loss"]) and "ere/delta_abs_mean" in rows[-1]
    assert load_checkpoint(tmp_path / "heldout")["config"]["revision"]["scoring"] == "before_fit"
