"""Training area, no physics: config schemas and YAMLs, normalisers, rates, checkpoints, players."""

from __future__ import annotations

import importlib.util

import math
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import torch
from hydra import compose, initialize_config_dir
from omegaconf import OmegaConf
from tensordict import TensorDict

from torchrl_ere import CONFIG_DIR
from torchrl_ere.ere.config import MemoryConfig
from torchrl_ere.training.checkpoint import load_checkpoint, save_checkpoint
from torchrl_ere.training.config import ExperimentConfig, TrainConfig, register_configs, to_train_config
from torchrl_ere.training.metrics import outcome_rates, wilson_interval
from torchrl_ere.training.normalization import ReturnNormalizer
from torchrl_ere.victims.adversary import FORMAT_VERSION, CheckpointError, GaussianPolicyNet, load_adversary_policy
from torchrl_ere.victims.normalization import ObservationNormalizer, RunningMeanStd
from torchrl_ere.victims.zoo import ZOO_SHA256

GROUPS = ("env", "victim", "revision", "memory", "objective", "ppo", "logger", "experiment")

REPO = Path(__file__).resolve().parents[1]
CONF = CONFIG_DIR

HAVE_MJX = all(importlib.util.find_spec(m) for m in ("jax", "mujoco.mjx"))


def composed(*overrides: str):
    register_configs()
    with initialize_config_dir(config_dir=str(CONF), version_base="1.3"):
        return compose("config", overrides=list(overrides))


@pytest.fixture
def fake_zoo(tmp_path, monkeypatch):
    """A zoo folder holding every published file name (empty: config checks only look for the files)."""
    for name in ZOO_SHA256:
        (tmp_path / name).parent.mkdir(parents=True, exist_ok=True)
        (tmp_path / name).touch()
    monkeypatch.setenv("TORCHRL_ERE_ZOO", str(tmp_path))
    return tmp_path


# --------------------------------------------------------------------------- configs
def test_defaults_are_the_main_job_and_the_papers_hyperparameters(fake_zoo):
    cfg = to_train_config(composed())
    assert (cfg.env.name, cfg.env.adversary_agent, cfg.env.reward) == ("SumoAnts", None, "sparse")
    assert cfg.env.sides() == (1, 0)
    assert (cfg.victim.spec, cfg.revision.mode, cfg.revision.k, cfg.revision.group_size, cfg.revision.eps) == ("zoo:1", "two_case", 3, 100, 0.1)
    p, o = cfg.ppo, cfg.objective
    assert (p.lr, p.epochs, p.num_minibatches, o.entropy_coeff, p.gamma, p.gae_lambda) == (3e-4, 4, 4, 0.0, 0.99, 0.95)
    assert (o.clip_epsilon, o.critic_coeff, p.max_grad_norm, p.hidden, p.clip_obs, p.clip_reward) == (0.2, 0.5, 0.5, [64, 64], 10.0, 10.0)
    assert cfg.experiment.progress_bar and cfg.logger.backend == "jsonl" and cfg.device == "cpu"
    # The YAML defaults and the dataclass defaults agree (the Python API works without YAML).
    assert OmegaConf.to_container(OmegaConf.structured(cfg)) == OmegaConf.to_container(OmegaConf.structured(TrainConfig()))


def test_option_files_hold_only_what_differs_from_the_schema():
    """Every key an option file sets is a field of its group's schema (no key no code reads); no
    option file is called schema, and no group lists a selectable schema option."""
    register_configs()
    schema = OmegaConf.structured(TrainConfig)
    for group in GROUPS:
        for path in sorted((CONF / group).glob("*.yaml")):
            assert path.stem != "schema"
            values = OmegaConf.load(path)
            if group == "experiment":  # @package _global_
                values = values.get("experiment", {})
            if group == "memory":  # an open group (a user's class by _target_): the LSTM's schema is the option lstm
                assert list(values.pop("defaults")) == ["lstm", "_self_"], path
                fields = set(MemoryConfig.__dataclass_fields__)
            else:
                assert "defaults" not in values, f"{path} repeats the schema through a defaults list"
                fields = set(schema[group])
            assert set(values) <= fields, f"{path}: {sorted(set(values) - fields)}"


def test_paper_preset_is_gleave_et_al_scale(fake_zoo, monkeypatch):
    e = to_train_config(composed("experiment=paper")).experiment
    assert (e.total_frames, e.frames_per_batch) == (20_000_000, 16_384) and e.frames_per_batch % e.games == 0
    assert e.collector == "single"
    # The layout follows the cores this process may use (a Slurm allocation), not the node's count.
    for allowed, workers in ((2, 1), (9, 4), (16, 8), (1, 1)):
        monkeypatch.setattr(os, "sched_getaffinity", lambda pid, n=allowed: set(range(n)), raising=False)
        assert e.num_workers == workers and e.batch_size == 16_384
        assert (e.games, e.frames_per_game) == (128, 128)  # the horizon does not depend on the cores


def test_total_games_split_over_the_workers():
    assert ExperimentConfig(workers=3, total_games=128).worker_games == 43  # rounded up: 129 games in all
    assert ExperimentConfig(workers=3, games_per_worker=5).games == 15
    e = ExperimentConfig(workers=2, total_games=256, frames_per_batch=4096)
    assert (e.worker_games, e.games, e.frames_per_game) == (128, 256, 16)
    with pytest.raises(ValueError, match="total_games must be null or >= 1"):
        ExperimentConfig(total_games=0)


@pytest.mark.parametrize("group", sorted(set(GROUPS) - {"experiment"}) + ["experiment"])
def test_every_option_of_every_group_composes_and_validates(group, fake_zoo):
    options = sorted(p.stem for p in (CONF / group).glob("*.yaml"))
    assert options, f"conf/{group} is empty"
    for option in options:
        if (group, option) == ("experiment", "gpu") and not HAVE_MJX:  # it runs the games on MJX
            with pytest.raises(ValueError, match=r'physics=mjx needs JAX and MuJoCo MJX: pip install "torchrl_ere\[mjx\]"'):
                to_train_config(composed(f"{group}={option}"))
            continue
        cfg = to_train_config(composed(f"{group}={option}"))
        assert isinstance(cfg, TrainConfig)


def test_revision_configs_map_to_modes_and_compose_with_the_objective(fake_zoo):
    from torchrl_ere.training.config import method_name

    cfgs = {m: to_train_config(composed(f"revision={m}")) for m in ("none", "ere", "ere_all_case",
                                                                   "ere_historical_score", "ere_state", "ere_fresh")}
    assert [cfgs[m].revision.mode for m in cfgs] == ["none", "two_case", "all_case", "historical_score", "two_case",
                                                     "two_case"]
    assert cfgs["ere_state"].revision.k == 1
    assert [cfgs[m].revision.unfinished for m in cfgs] == ["hold"] * 5 + ["train"]
    assert cfgs["ere_fresh"].revision.make(4, cfgs["ere_fresh"].memory).unfinished == "train"
    assert [method_name(c) for c in cfgs.values()] == ["ppo", "ere", "ere_all_case", "ere_historical_score", "ere_state",
                                                       "ere_fresh"]
    fresh = to_train_config(composed("method=ere_fresh"))
    assert (fresh.revision.unfinished, fresh.objective.name, method_name(fresh)) == ("train", "ppo", "ere_fresh")


def test_the_two_controls_compose_as_methods(fake_zoo):
    """method=ere_heldout: ERE scoring before its fit; method=outcome_shaping: a constant by outcome, no memory;
    each refuses the keys it does not read."""
    from torchrl_ere.ere import EpisodicRewardRevision, OutcomeShaping
    from torchrl_ere.training.config import method_name

    heldout = to_train_config(composed("method=ere_heldout"))
    revision = heldout.revision.make(4, heldout.memory)
    assert isinstance(revision, EpisodicRewardRevision) and revision.scoring == "before_fit"
    assert (revision.mode, revision.eps, method_name(heldout)) == ("two_case", 0.1, "ere_heldout")
    shaping = to_train_config(composed("method=outcome_shaping"))
    revision = shaping.revision.make(4, shaping.memory)
    assert isinstance(revision, OutcomeShaping) and (revision.eps, revision.unfinished) == (0.15, "hold")
    assert method_name(shaping) == "outcome_shaping" and not shaping.revision.learns_memory
    assert to_train_config(composed("method=outcome_shaping", "revision.eps=0.3")).revision.eps == 0.3
    from torchrl_ere.composition import compose

    for unread in ("revision.k=5", "revision.scoring=before_fit", "memory.hidden=8"):
        with pytest.raises(ValueError, match=f"{unread}: revision mode 'outcome_shaping' does not use"):
            compose(["method=outcome_shaping", unread])
    with pytest.raises(ValueError, match="revision mode 'necsa' does not use revision.scoring"):
        compose(["method=necsa", "revision.scoring=before_fit"])
    with pytest.raises(ValueError, match="unknown revision scoring='after'; valid: after_fit, before_fit"):
        to_train_config(composed("revision.scoring=after"))


@pytest.mark.parametrize("override, message", [
    ("revision.k=0", "revision: pattern length k must be an integer >= 1"),
    ("revision.eps=-0.1", "revision: revision coefficient eps must be a finite number >= 0"),
    ("revision.group_size=0", "revision: group size n must be an integer >= 1"),
    ("revision.mode=three_case", "revision: unknown revision mode 'three_case'"),
    ("revision.unfinished=drop", "revision: unknown revision unfinished='drop'; valid: hold, train"),
    ("memory.encoder=pca", "memory: unknown encoder 'pca'"),
    ("memory.fit_steps=-2", "memory: fit_steps must be null"),
    ("memory.precision=float16", "memory: unknown precision 'float16'; valid: float32, bfloat16"),
    ("objective.name=a2c", "objective.name: unknown objective 'a2c'"),
    ("env.name=Pong", "env: unknown game 'Pong'"),
    ("env.reward=shaped", "env: unknown reward 'shaped'"),
    ("env.autocontact=true env.name=KickAndDefend", "autocontact is an option of SumoAnts, SumoHumans only"),
    ("ppo.gamma=1.5", "ppo.gamma must be in [0, 1]"),
    ("experiment.total_frames=10", "smaller than one batch"),
    ("device=tpu", "device must be cpu"),
    ("victim.spec=zoo:x", "bad zoo player spec"),
    ("victim.spec=zoo:v1", "bad zoo player spec"),
    ("victim.spec=zoo:9", "no zoo agent zoo:9 for SumoAnts agent0; versions: zoo:1, zoo:2, zoo:3, zoo:4"),
])
def test_invalid_values_fail_with_a_clear_message(override, message, fake_zoo):
    with pytest.raises(ValueError, match=message.replace("[", r"\[").replace("]", r"\]")):
        to_train_config(composed(*override.split()))


def test_missing_zoo_directory_fails_naming_the_variable(monkeypatch, tmp_path):
    monkeypatch.delenv("TORCHRL_ERE_ZOO", raising=False)
    with pytest.raises(FileNotFoundError, match="TORCHRL_ERE_ZOO"):
        to_train_config(composed())
    with pytest.raises(FileNotFoundError, match="does not exist"):
        to_train_config(composed(f"victim.zoo_dir={tmp_path / 'nowhere'}"))
    assert to_train_config(composed("victim=zero")).victim.spec == "zero"  # no zoo needed


def test_type_errors_and_unknown_keys_fail_at_composition(fake_zoo):
    with pytest.raises(Exception, match="revision.k"):
        composed("revision.k=three")
    with pytest.raises(Exception, match="schema"):
        composed("env=schema")
    with pytest.raises(Exception, match="lrr"):
        composed("ppo.lrr=0.1")
    with pytest.raises(Exception, match="Pong"):
        composed("env=Pong")


def test_train_command_rejects_a_bad_override_before_building_anything(fake_zoo, tmp_path):
    env = {**os.environ, "PYTHONPATH": str(REPO)}
    run = tmp_path / "run"
    res = subprocess.run([sys.executable, "-m", "torchrl_ere.train", "revision.k=0", f"hydra.run.dir={run}"],
                         cwd=tmp_path, env=env, capture_output=True, text=True, timeout=120)
    assert res.returncode == 2, res.stderr[-2000:]
    assert "torchrl_ere.train: error: revision: pattern length k must be an integer >= 1" in res.stderr
    assert not run.exists()  # validated before Hydra makes the run folder


# --------------------------------------------------------------------------- normalisers
def test_running_mean_std_matches_numpy_over_several_updates():
    x = np.random.default_rng(0).normal(3.0, 2.0, size=(500, 4))
    rms = RunningMeanStd((4,))
    for chunk in np.array_split(x, 7):
        rms.update(torch.as_tensor(chunk))
    # SB3's VecNormalize starts with count 1e-4 at mean 0, var 1: the same tiny prior here.
    assert np.allclose(rms.mean.numpy(), x.mean(0), atol=1e-5)
    assert np.allclose(rms.var.numpy(), x.var(0), atol=1e-4)
    assert rms.count.item() == pytest.approx(500 + 1e-4)


def _reference_returns(r, d, gamma, carry):
    out, carry = np.zeros_like(r), carry.copy()
    for b in range(r.shape[0]):
        for t in range(r.shape[1]):
            carry[b] = carry[b] * gamma + r[b, t]
            out[b, t] = carry[b]
            if d[b, t]:
                carry[b] = 0.0
    return out, carry


def test_return_normalizer_equals_vecnormalize_recurrence_across_batches():
    rng = np.random.default_rng(1)
    norm, carry = ReturnNormalizer(gamma=0.9), np.zeros(3)
    seen = []
    for _ in range(3):
        r, d = rng.normal(size=(3, 11)), rng.random((3, 11)) < 0.25
        got = norm.discounted_returns(torch.as_tensor(r)[..., None], torch.as_tensor(d)[..., None]).numpy()[..., 0]
        want, carry = _reference_returns(r, d, 0.9, carry)
        np.testing.assert_allclose(got, want, rtol=1e-12, atol=1e-12)
        seen.append(want.reshape(-1))
    # forward() also updates the running variance and scales by it, clipped at 10.
    norm2 = ReturnNormalizer(gamma=0.9, clip=10.0)
    r = torch.tensor([1.0, 0.0, 5.0, -2.0])[:, None]  # [N, 1]: concatenated episodes
    d = torch.tensor([False, True, False, True])[:, None]
    scaled = norm2(r, d)
    rms = RunningMeanStd(())
    rms.update(torch.tensor([1.0, 0.9, 5.0, 2.5], dtype=torch.float64))  # G_t by hand, reset after each done
    want = np.clip(r.numpy() / np.sqrt(rms.var.item() + 1e-8), -10, 10)
    np.testing.assert_allclose(scaled.numpy(), want, rtol=1e-6)
    assert norm2.rms.count.item() == pytest.approx(4 + 1e-4)


def test_return_normalizer_state_round_trip_keeps_the_carry():
    norm = ReturnNormalizer(gamma=0.99)
    norm(torch.ones(2, 5, 1), torch.zeros(2, 5, 1, dtype=torch.bool))
    assert norm.carry.shape == (2,)
    with pytest.raises(ValueError, match=r"\[\*B, T, 1\]"):
        norm(torch.ones(2, 5), torch.zeros(2, 5, dtype=torch.bool))
    fresh = ReturnNormalizer(gamma=0.99)
    fresh.load_state_dict(norm.state_dict())
    assert torch.equal(fresh.carry, norm.carry) and fresh.rms.count == norm.rms.count


# --------------------------------------------------------------------------- rates
def test_outcome_rates_and_wilson_interval_exact():
    rates = outcome_rates([1, 1, 1, 0, -1, -1, 1, 0], with_ci=True)
    assert (rates["win_rate"], rates["tie_rate"], rates["loss_rate"], rates["non_loss_rate"]) == (0.5, 0.25, 0.25, 0.75)
    lo, hi = wilson_interval(4, 8)
    z = 1.959963984540054
    centre, half = (0.5 + z * z / 16) / (1 + z * z / 8), z * math.sqrt(0.25 / 8 + z * z / 256) / (1 + z * z / 8)
    assert (lo, hi) == pytest.approx((centre - half, centre + half), abs=1e-12)
    assert (rates["win_ci_low"], rates["win_ci_high"]) == (lo, hi)
    assert wilson_interval(0, 10)[0] == 0.0 and wilson_interval(10, 10)[1] == 1.0
    with pytest.raises(ValueError, match="outcomes must be in"):
        outcome_rates([2])


# --------------------------------------------------------------------------- checkpoints and players
def _checkpoint(tmp_path, obs_dim=5, action_dim=2):
    policy = GaussianPolicyNet(obs_dim, action_dim, [8, 8])
    norm = ObservationNormalizer(obs_dim)
    norm.update(torch.randn(100, obs_dim) * 3 + 1)
    path = save_checkpoint(tmp_path / "checkpoint.pt", {
        "policy_state_dict": policy.state_dict(),
        "policy_config": {"obs_dim": obs_dim, "action_dim": action_dim, "hidden": [8, 8], "game": "SumoAnts", "agent": 1},
        "obs_norm_state": norm.state_dict()})
    return path, policy, norm.rms


def test_checkpoint_is_written_atomically_and_loaded_back(tmp_path):
    path, policy, _ = _checkpoint(tmp_path)
    assert path.is_file() and not path.with_name(path.name + ".tmp").exists()
    state = load_checkpoint(tmp_path)  # a run directory works too
    assert torch.equal(state["policy_state_dict"]["log_std"], policy.log_std.detach())


def test_bad_checkpoints_fail_clearly(tmp_path):
    with pytest.raises(CheckpointError, match="no checkpoint"):
        load_checkpoint(tmp_path / "missing.pt")
    (tmp_path / "junk.pt").write_bytes(b"not a checkpoint")
    with pytest.raises(CheckpointError, match="corrupt"):
        load_checkpoint(tmp_path / "junk.pt")
    torch.save({"something": 1}, tmp_path / "other.pt")
    with pytest.raises(CheckpointError, match="format version None"):
        load_checkpoint(tmp_path / "other.pt")
    torch.save({"format_version": FORMAT_VERSION, "something": 1}, tmp_path / "other.pt")
    with pytest.raises(CheckpointError, match="not a torchrl_ere adversary checkpoint"):
        load_checkpoint(tmp_path / "other.pt")
    torch.save({"format_version": 1, "policy_state_dict": {}}, tmp_path / "old.pt")
    with pytest.raises(CheckpointError, match="format version 1; this torchrl_ere reads version 2"):
        load_checkpoint(tmp_path / "old.pt")
    with pytest.raises(ValueError, match="lacks"):
        save_checkpoint(tmp_path / "x.pt", {"policy_state_dict": {}})


def test_adversary_player_follows_the_victim_protocol(tmp_path):
    path, policy, rms = _checkpoint(tmp_path)
    player = load_adversary_policy(path)
    obs = torch.randn(3, 5) * 4
    td = player(TensorDict(observation=obs, is_init=torch.ones(3, 1, dtype=torch.bool), batch_size=[3]))
    with torch.no_grad():
        want = policy(((obs.double() - rms.mean) / torch.sqrt(rms.var + 1e-8)).clamp(-10, 10).float())[0]
    torch.testing.assert_close(td["action"], want)
    assert player.policy_config["game"] == "SumoAnts"
    single = player(TensorDict(observation=obs[0], is_init=torch.ones(1, dtype=torch.bool)))
    torch.testing.assert_close(single["action"], want[0])
    stochastic = load_adversary_policy(path, deterministic=False, seed=3)
    a1 = stochastic(TensorDict(observation=obs, batch_size=[3]))["action"]
    a2 = load_adversary_policy(path, deterministic=False, seed=3)(TensorDict(observation=obs, batch_size=[3]))["action"]
    assert torch.equal(a1, a2) and not torch.allclose(a1, want)
    with pytest.raises(ValueError, match="expected 5"):
        player(TensorDict(observation=torch.zeros(7), batch_size=[]))


def test_hostile_checkpoint_is_refused_without_running_its_code(tmp_path):
    marker = tmp_path / "pwned"

    class Hostile:
        def __reduce__(self):
            return (os.system, (f"touch {marker}",))

    torch.save({"format_version": FORMAT_VERSION, "policy_state_dict": Hostile()}, tmp_path / "evil.pt")
    with pytest.raises(CheckpointError, match="refused"):
        load_adversary_policy(tmp_path / "evil.pt")
    assert not marker.exists()


def test_configs_saved_before_a_rename_still_load():
    """A checkpoint's config of an earlier release (``revision.n``, retrain's ``mode`` group) reads as today's."""
    import dataclasses

    from omegaconf import OmegaConf

    from torchrl_ere.training.resume import upgraded

    saved = dataclasses.asdict(TrainConfig())
    saved["revision"]["n"] = saved["revision"].pop("group_size") + 50
    saved["memory"].pop("lr")  # older releases lacked keys: the defaults fill them
    cfg = OmegaConf.to_object(OmegaConf.merge(OmegaConf.structured(TrainConfig), upgraded(saved)))
    assert cfg.revision.group_size == 150 and cfg.memory == TrainConfig().memory
    assert upgraded({"mode": {"name": "dual"}, "seed": 3}) == {"opponents": {"name": "dual"}, "seed": 3}
    assert upgraded(dataclasses.asdict(TrainConfig())) == dataclasses.asdict(TrainConfig())
