"""Where the policy runs: one Collector in the training process or a MultiSyncCollector of worker
processes, with the observation normaliser inside the acting policy, learned once per batch."""

from __future__ import annotations

import copy

import pytest
import torch
from hydra import compose, initialize_config_dir

from torchrl_ere import CONFIG_DIR
from torchrl_ere.training import train
from torchrl_ere.training.builders import (NORM_OBS_KEY, OBS_KEY, acting_policy, make_collector, make_env,
                                           make_normalizer, make_policy, make_training_env)
from torchrl_ere.training.config import register_configs, to_train_config
from torchrl_ere.training.normalization import ObservationNormalizerTransform, normalize_collected

CPU = torch.device("cpu")


def config(*overrides: str):
    register_configs()
    with initialize_config_dir(config_dir=str(CONFIG_DIR), version_base="1.3"):
        return to_train_config(compose("config", overrides=["experiment=smoke", "victim=zero",
                                                            "experiment.frames_per_batch=60", *overrides]))


def setup(cfg):
    env = make_env(cfg, seed=0, workers=1, games_per_worker=1)
    obs_dim, action_dim = env.observation_spec[OBS_KEY].shape[-1], env.action_spec.shape[-1]
    env.close()
    norm = make_normalizer(cfg, obs_dim)
    actor, *_ = make_policy(cfg, obs_dim, action_dim, CPU)
    return norm, actor


def collect(cfg, batches: int):
    """``batches`` batches; after each the normaliser learns and the actor's weights move, then sync."""
    torch.manual_seed(0)
    norm, actor = setup(cfg)
    collector = make_collector(cfg, acting_policy(norm, actor), seed=3, total_frames=batches * cfg.experiment.batch_size,
                               device=CPU)
    out = []
    try:
        for batch in collector:
            acted_on = copy.deepcopy(norm)
            weights = {k: v.clone() for k, v in actor.state_dict().items()}
            normalize_collected(batch, norm, in_key=OBS_KEY, out_key=NORM_OBS_KEY)
            out.append((batch, acted_on, weights))
            with torch.no_grad():
                for p in actor.parameters():
                    p.add_(0.05)
            collector.update_policy_weights_()
    finally:
        collector.shutdown()
    return out, actor


@pytest.mark.slow
def test_multi_sync_workers_act_on_the_synced_normaliser_and_weights():
    cfg = config("experiment.collector=multi_sync", "experiment.workers=2")
    batches, actor = collect(cfg, 3)
    for batch, acted_on, weights in batches:
        assert batch.batch_size == torch.Size([4, 15])  # 2 workers x 2 games, cat in worker order
        # the policy's input: the statistics of the batch start, in the worker processes too
        assert torch.equal(batch[NORM_OBS_KEY], acted_on(batch[OBS_KEY]))
        assert torch.equal(batch["next", NORM_OBS_KEY], acted_on(batch["next", OBS_KEY]))
        # and the weights sent after the previous update
        probe = copy.deepcopy(actor)
        probe.load_state_dict(weights)
        with torch.no_grad():
            loc = probe.module[0](batch.select(NORM_OBS_KEY).clone())["loc"]
        assert torch.allclose(loc, batch["loc"], atol=1e-6)
    first, second = batches[0][1], batches[1][1]
    assert not torch.equal(first.rms.mean, second.rms.mean)  # the statistics did move between batches
    # games are seeded per worker (seed + worker x games): the four games' trajectories differ
    traj = batches[0][0]["collector", "traj_ids"][:, 0]
    assert traj.unique().numel() == 4
    assert len({tuple(batches[0][0][OBS_KEY][g, 0, :5].tolist()) for g in range(4)}) == 4


@pytest.mark.slow
def test_multi_sync_collection_is_seeded():
    """Same seed, same games and the same per-worker sampling streams. Not bit for bit beyond the first
    step: the policy's matrix products in a collector process round differently from run to run in
    the last bits (~1e-9 in the action mean, MKL), and physics amplifies that (collector=single is
    bit-reproducible)."""
    cfg = config("experiment.collector=multi_sync", "experiment.workers=2")
    (x, _, _), = collect(cfg, 1)[0]
    (y, _, _), = collect(cfg, 1)[0]
    assert torch.equal(x[OBS_KEY][:, 0], y[OBS_KEY][:, 0])
    assert torch.allclose(x["action"][:, 0], y["action"][:, 0], atol=1e-5)
    # each worker its own stream: the standard-normal draws (action - loc) / scale differ between workers
    noise = (x["action"] - x["loc"]) / x["scale"]
    assert not torch.allclose(noise[:2, 0], noise[2:, 0], atol=1e-2)


def test_batch_merge_and_env_transform_see_each_observation_once():
    """normalize_collected merges every next observation and each episode's first one; so does the
    per-step env transform (a partial reset adds only the restarted games). Both equal a sequential
    merge of those observations gathered by hand (up to float rounding of the merge order)."""
    cfg = config("env=SumoHumans")  # the humanoids fall within ~50 steps: episodes end inside the rollout
    norm, actor = setup(cfg)
    per_step = copy.deepcopy(norm)
    env = make_training_env(make_env(cfg, seed=1, workers=1, games_per_worker=2))
    stepped = make_training_env(make_env(cfg, seed=1, workers=1, games_per_worker=2), per_step)
    torch.manual_seed(0)
    batch = env.rollout(120, acting_policy(norm, actor), break_when_any_done=False)
    actions = batch["action"]
    td = stepped.reset()
    seen = [td[OBS_KEY]]
    for t in range(actions.shape[1]):
        out, td = stepped.step_and_maybe_reset(td.set("action", actions[:, t]))
        done = out["next", "done"].squeeze(-1)
        seen += [out["next", OBS_KEY], td[OBS_KEY][done]]
    env.close(), stepped.close()
    by_hand = copy.deepcopy(setup(cfg)[0])
    for rows in seen:
        for row in rows:
            by_hand.update(row[None])
    normalize_collected(batch, norm, in_key=OBS_KEY, out_key=NORM_OBS_KEY)
    episodes = int((batch["step_count"] == 0).sum())
    assert episodes > 4 and by_hand.rms.count.item() == pytest.approx(1e-4 + 240 + episodes)
    for got in (norm, per_step):
        assert got.rms.count.item() == pytest.approx(by_hand.rms.count.item())
        assert torch.allclose(got.rms.mean, by_hand.rms.mean, rtol=1e-9, atol=1e-9)
        assert torch.allclose(got.rms.var, by_hand.rms.var, rtol=1e-9, atol=1e-9)
    assert isinstance(stepped.transform[0], ObservationNormalizerTransform)


def test_normalize_collected_needs_the_policy_input():
    cfg = config()
    norm, _ = setup(cfg)
    env = make_training_env(make_env(cfg, seed=1, workers=1, games_per_worker=2))
    batch = env.rollout(3)
    env.close()
    with pytest.raises(KeyError, match="observation_norm"):
        normalize_collected(batch, norm)


def test_unknown_collector_is_rejected():
    with pytest.raises(ValueError, match="experiment.collector: unknown collector 'threads'"):
        config("experiment.collector=threads")


@pytest.mark.slow
def test_multi_sync_training_run_resumes(tmp_path):
    cfg = config("experiment.collector=multi_sync", "experiment.workers=2", "experiment.total_frames=240",
                 "experiment.stop_after=2")
    first = train(cfg, tmp_path)
    assert first["stopped"] and first["frames"] == 120
    resumed = train(config("experiment.collector=multi_sync", "experiment.workers=2", "experiment.total_frames=240",
                           "resume=true", f"resume_from={tmp_path / 'checkpoint.pt'}"), tmp_path)
    assert not resumed["stopped"] and resumed["frames"] == 240 and resumed["iterations"] == 4
