"""The run's logs: summary lines in train.log naming the run, victim settings in run names and
folders (a retraining run's game and victim in its folder), the logger backends (metrics.jsonl alone by
default), TensorBoard event files."""

from __future__ import annotations

import pytest
from hydra import compose, initialize_config_dir

from torchrl_ere import CONFIG_DIR
from torchrl_ere.training.config import register_configs, to_train_config, victim_name
from torchrl_ere.training.loop import train
from torchrl_ere.training.sweeps import run_label


def composed(*overrides, hydra=False):
    register_configs()
    with initialize_config_dir(config_dir=str(CONFIG_DIR), version_base="1.3"):
        return compose("config", overrides=list(overrides), return_hydra_config=hydra)


def test_run_names_and_folders_carry_the_victim_settings():
    cfg = to_train_config(composed("victim=zero", "victim.masked=true", "victim.deterministic=true"))
    assert victim_name(cfg) == "zero-masked-det"
    assert run_label(cfg) == "SumoAnts__ere__zero-masked-det__seed0"
    assert run_label(to_train_config(composed("victim=zero", "revision=none", "seed=3"))) == "SumoAnts__ppo__zero__seed3"
    run_dir = composed("victim=zero", "victim.masked=true", hydra=True).hydra.run.dir
    assert run_dir.startswith("outputs/SumoAnts/ere/zero-masked/seed0/")
    assert composed("victim=zero", hydra=True).hydra.run.dir.startswith("outputs/SumoAnts/ere/zero/seed0/")


def test_summary_lines_go_to_train_log_and_tensorboard_logs(tmp_path, capsys):
    pytest.importorskip("tensorboard")
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    cfg = to_train_config(composed("experiment=smoke", "victim=zero", "logger=tensorboard",
                                   "experiment.total_frames=200", "experiment.frames_per_batch=100"))
    train(cfg, tmp_path)
    printed = [line for line in capsys.readouterr().out.splitlines() if line.startswith("[")]
    logged = (tmp_path / "train.log").read_text().splitlines()
    name = "SumoAnts__ere__zero__seed0"
    assert printed and all(line.startswith(f"[{name}] ") for line in printed)
    assert [line.split("] ", 1)[1] for line in logged] == printed  # "[time] " + the printed line
    assert "final rates over the last" in logged[-1]
    events = list((tmp_path / "logs").rglob("events.out.tfevents.*"))
    assert events, sorted(str(p) for p in tmp_path.rglob("*"))
    acc = EventAccumulator(str(events[0].parent))
    acc.Reload()
    assert {"train/trained_frames", "train/frames", "time/fps"} <= set(acc.Tags()["scalars"])
    assert [e.step for e in acc.Scalars("train/frames")] == [100, 200]


def test_default_logger_is_metrics_jsonl_alone_and_the_others_are_opt_in(tmp_path):
    from torchrl.record.loggers import CSVLogger

    from torchrl_ere.training.builders import make_logger

    cfg = to_train_config(composed("victim=zero"))
    assert cfg.logger.backend == "jsonl" and make_logger(cfg, tmp_path, run_label(cfg)) is None
    assert list(tmp_path.iterdir()) == []  # nothing written beside what MetricSink writes
    csv = make_logger(to_train_config(composed("victim=zero", "logger=csv")), tmp_path, "name")
    assert isinstance(csv, CSVLogger)


def test_retrain_run_folders_carry_the_game_and_the_victim(tmp_path):
    import dataclasses

    from torchrl_ere.defense.config import register_configs as register_retrain
    from torchrl_ere.games.config import EnvConfig
    from torchrl_ere.composition import compose
    from torchrl_ere.hydra_cli import run_dir_of
    from torchrl_ere.training.checkpoint import save_checkpoint
    from torchrl_ere.training.config import TrainConfig
    from torchrl_ere.victims.config import VictimConfig

    register_retrain()
    cfg = dataclasses.asdict(TrainConfig(env=EnvConfig(name="KickAndDefend"), victim=VictimConfig(spec="zoo:3")))
    adversary = save_checkpoint(tmp_path / "adv" / "checkpoint.pt", {"config": cfg, "policy_state_dict": {},
                                                                     "policy_config": {}, "obs_norm_state": {}})
    for overrides, folder in ([[f"adversary={adversary}"], "outputs/retrain/KickAndDefend/zoo3/single/seed0/"],
                              [[f"adversary={adversary.parent}", "victim_version=1", "opponents=dual", "seed=2"],
                               "outputs/retrain/KickAndDefend/zoo1/dual/seed2/"]):
        assert str(run_dir_of(overrides, compose(overrides, "retrain"), job="retrain")).startswith(folder)


def test_staleness_shares_of_the_trained_steps():
    """Ages in policy updates: 0, 0, 1, 2, 4, 5 after 5 updates -> shares 2/6, 1/6, 1/6, 2/6; mean age 2."""
    import math

    import torch
    from tensordict import TensorDict

    from torchrl_ere.ere.collector import POLICY_VERSION_KEY
    from torchrl_ere.training.loop import staleness

    data = TensorDict({POLICY_VERSION_KEY: torch.tensor([5, 5, 4, 3, 1, 0])}, batch_size=[6])
    out = staleness(data, 5)
    assert out == {"train/stale_0": 2 / 6, "train/stale_1": 1 / 6, "train/stale_2": 1 / 6,
                   "train/stale_3plus": 2 / 6, "train/mean_age": 2.0}
    empty = staleness(data[:0], 5)
    assert set(empty) == set(out) and all(math.isnan(v) for v in empty.values())


def test_collection_runs_on_one_torch_thread():
    """The collector's batches are collected on one torch thread, everything between them on ``threads``."""
    import torch

    from torchrl_ere.training.harness import collected

    before = torch.get_num_threads()
    seen = []
    try:
        for threads_while_collecting in collected((torch.get_num_threads() for _ in range(3)), threads=2):
            seen.append((threads_while_collecting, torch.get_num_threads()))
    finally:
        torch.set_num_threads(before)
    assert seen == [(1, 2)] * 3
