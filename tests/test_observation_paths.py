"""A trained policy sees the same observation in training as in evaluate / match (one normaliser)."""

from __future__ import annotations

from pathlib import Path

import pytest
import torch
from hydra import compose, initialize_config_dir

from torchrl_ere import CONFIG_DIR
from torchrl_ere.training import train
from torchrl_ere.training.builders import NORM_OBS_KEY, make_env, make_training_env
from torchrl_ere.training.config import register_configs, to_train_config
from torchrl_ere.victims.adversary import load_adversary_policy
from torchrl_ere.victims.normalization import ObservationNormalizer

REPO = Path(__file__).resolve().parents[1]


def config(*overrides: str):
    register_configs()
    with initialize_config_dir(config_dir=str(CONFIG_DIR), version_base="1.3"):
        return to_train_config(compose("config", overrides=["experiment=smoke", "experiment.total_frames=1000",
                                                            "experiment.frames_per_batch=500", "victim=zero",
                                                            *overrides]))


@pytest.mark.slow
@pytest.mark.parametrize("norm_obs", [True, False])
def test_policy_input_is_bit_identical_in_training_and_as_a_player(norm_obs, tmp_path):
    cfg = config(f"ppo.norm_obs={str(norm_obs).lower()}")
    train(cfg, tmp_path)
    player = load_adversary_policy(tmp_path, deterministic=True)
    # The training pipeline with the trained normaliser frozen: what the actor reads at observation_norm.
    env = make_training_env(make_env(cfg, seed=5), player.normalizer).eval()
    rollout = env.rollout(60, break_when_any_done=False)
    env.close()
    raw, seen_in_training = rollout["observation"], rollout[NORM_OBS_KEY]
    seen_as_player = player.normalizer(raw)
    assert torch.equal(seen_in_training, seen_as_player)
    if norm_obs:
        assert seen_as_player.abs().max() <= 10.0 and not torch.equal(seen_as_player, raw)
    else:  # raw: Sumo's time-left entry reaches the policy as itself (up to 500), in both paths
        assert torch.equal(seen_as_player, raw) and raw[..., -1].max() > 400
    # and the player acts on exactly that input
    with torch.no_grad():
        want = player.policy(seen_in_training)[0]
    got = player(rollout.select("observation").clone())["action"]
    assert torch.equal(got, want)


def test_disabled_normaliser_is_the_identity_and_round_trips():
    norm = ObservationNormalizer(3, clip=5.0, enabled=False)
    norm.update(torch.randn(10, 3))
    x = torch.tensor([[100.0, -100.0, 0.5]])
    assert torch.equal(norm(x), x) and norm.rms.count.item() == pytest.approx(1e-4)
    on = ObservationNormalizer(3)
    on.load_state_dict(norm.state_dict())
    assert not bool(on.enabled) and float(on.clip) == 5.0 and torch.equal(on(x), x)
