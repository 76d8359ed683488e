"""The single-agent Gymnasium ids (the adversary against an embedded victim), with Gymnasium's own
checker, its wrappers and vector envs, and TorchRL's GymEnv."""

from __future__ import annotations

import os
import subprocess
import sys
import warnings

import gymnasium
import numpy as np
import pytest
import torch
from gymnasium.utils.env_checker import check_env

from torchrl_ere.games.gym_env import ENV_IDS
from torchrl_ere.games.registry import GAME_NAMES
from torchrl_ere.games.rewards import RewardSchedule
from torchrl_ere.gym_adversary import ADVERSARY_ENV_IDS, AdversaryGymEnv

SUMO_ID = ADVERSARY_ENV_IDS["SumoAnts"]


def _episode(env, seed, actions):
    obs, _ = env.reset(seed=seed)
    observations, rewards = [obs], []
    for action in actions:
        obs, reward, terminated, truncated, info = env.step(action)
        observations.append(obs)
        rewards.append(reward)
        if terminated or truncated:
            break
    return np.stack(observations), rewards, info


def test_import_registers_every_id_and_loads_neither_torch_nor_mujoco():
    code = ("import sys, gymnasium, torchrl_ere; "
            "ids = [i for i in gymnasium.registry if i.startswith('torchrl_ere/')]; "
            "print(len(ids), *(m in sys.modules for m in ('torch', 'mujoco', 'torchrl_ere.gym_adversary')))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120,
                         env={**os.environ, "PYTHONPATH": os.pathsep.join(sys.path)})
    assert out.returncode == 0, out.stderr
    assert out.stdout.split() == [str(2 * len(GAME_NAMES)), "False", "False", "False"]
    assert sorted(ADVERSARY_ENV_IDS) == sorted(ENV_IDS) == sorted(GAME_NAMES)


@pytest.mark.parametrize("game", GAME_NAMES)
def test_check_env_passes_without_warnings(game):
    env = gymnasium.make(ADVERSARY_ENV_IDS[game], victim="random")
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        check_env(env.unwrapped)
    assert [str(w.message) for w in caught] == []
    assert env.observation_space.shape == (env.unwrapped.env.game.obs_dims[env.unwrapped.env.adversary_agent],)
    env.close()


def test_episode_outcome_reward_and_seeding():
    env = gymnasium.make(SUMO_ID, victim="random")
    actions = [np.zeros(8, np.float32)] * 600
    obs_a, rewards_a, info = _episode(env, 3, actions)
    obs_b, rewards_b, _ = _episode(env, 3, actions)  # same seed: same game and same victim draws
    np.testing.assert_array_equal(obs_a, obs_b)
    assert rewards_a == rewards_b and all(isinstance(r, float) for r in rewards_a)
    assert info["outcome"] in (-1, 0, 1) and len(rewards_a) <= 500
    # The sparse reward is the game's reward_remaining / 100 (dense parts never leak in).
    assert rewards_a[-1] == pytest.approx(info["reward_remaining"] / 100)
    obs_c, _, _ = _episode(env, 4, actions[:2])
    assert not np.array_equal(obs_a[:3], obs_c)
    dense = gymnasium.make(SUMO_ID, victim="zero", reward="dense")
    dense.reset(seed=0)
    _, reward, _, _, info = dense.step(np.zeros(8, np.float32))
    expected = RewardSchedule("dense")(np.array([[info["reward_remaining"]]]), np.array([[info["reward_move"]]]), 0)
    assert reward == pytest.approx(expected.item(), rel=1e-5) and reward != 0
    with pytest.raises(ValueError, match="shape"):
        env.step(np.zeros(3))


def test_frameskip_repeats_the_action():
    plain = AdversaryGymEnv("SumoAnts", victim="zero")
    skip = AdversaryGymEnv("SumoAnts", victim="zero", frameskip=3)
    action = np.full(8, 0.5, np.float32)
    plain.reset(seed=0), skip.reset(seed=0)
    steps = [plain.step(action) for _ in range(3)]
    obs, reward, *_ = skip.step(action)
    np.testing.assert_array_equal(obs, steps[-1][0])
    assert reward == pytest.approx(sum(s[1] for s in steps))
    for bad in (0, 2.5, True):
        with pytest.raises(ValueError, match="frameskip"):
            AdversaryGymEnv("SumoAnts", victim="zero", frameskip=bad)


def test_bad_keywords_fail_loudly(monkeypatch, tmp_path):
    with pytest.raises(ValueError, match="takes no option"):
        gymnasium.make(SUMO_ID, victim="zero", bogus=1)
    with pytest.raises(ValueError, match="autocontact is an option of SumoAnts, SumoHumans only"):
        gymnasium.make(ADVERSARY_ENV_IDS["KickAndDefend"], victim="zero", autocontact=True)
    with pytest.raises(ValueError, match="player spec"):
        gymnasium.make(SUMO_ID, victim="zoo:v1")
    with pytest.raises(ValueError, match="reward"):
        gymnasium.make(SUMO_ID, victim="zero", reward="shaped")
    monkeypatch.delenv("TORCHRL_ERE_ZOO", raising=False)
    with pytest.raises(FileNotFoundError, match="victim='zero'"):
        gymnasium.make(SUMO_ID)  # the default victim, zoo:1, needs the zoo agents


def test_gymnasium_wrappers_and_vector_env():
    from gymnasium.wrappers import ClipAction, NormalizeObservation, NormalizeReward, RecordEpisodeStatistics

    env = RecordEpisodeStatistics(NormalizeReward(NormalizeObservation(ClipAction(
        gymnasium.make(ADVERSARY_ENV_IDS["YouShallNotPassHumans"], victim="zoo:1", zoo_dir=None)
        if os.environ.get("TORCHRL_ERE_ZOO") else gymnasium.make(SUMO_ID, victim="zero")))))
    env.reset(seed=0)
    for _ in range(600):
        _, reward, terminated, truncated, info = env.step(2 * env.action_space.sample())  # ClipAction clips
        assert np.isfinite(reward)
        if terminated or truncated:
            break
    assert "episode" in info and info["episode"]["l"] >= 1
    vec = gymnasium.make_vec(SUMO_ID, num_envs=2, vectorization_mode="sync", victim="zero")
    obs, _ = vec.reset(seed=0)
    assert obs.shape == (2, 137) and obs.dtype == np.float32
    obs, reward, terminated, truncated, _ = vec.step(vec.action_space.sample())
    assert reward.shape == (2,) and terminated.shape == (2,)
    vec.close()


def test_torchrl_gym_env_wraps_the_id():
    from torchrl.envs import GymEnv
    from torchrl.envs.utils import check_env_specs

    env = GymEnv(SUMO_ID, victim="zero")
    check_env_specs(env)
    td = env.rollout(5)
    assert td["next", "reward"].shape == (5, 1) and td["observation"].shape == (5, 137)
    skipping = GymEnv(SUMO_ID, victim="zero", frame_skip=2)  # passed on as frameskip=2
    assert skipping._env.unwrapped.frameskip == 2
    env.close(), skipping.close()


def test_two_agent_ids_keep_working_and_take_frameskip():
    env = gymnasium.make(ENV_IDS["SumoAnts"], frameskip=2)
    env.reset(seed=0)
    obs, rewards, *_ = env.step((np.zeros(8), np.zeros(8)))
    assert len(obs) == 2 and len(rewards) == 2


@pytest.mark.zoo
def test_zoo_victim_keywords(zoo_dir):
    stochastic = gymnasium.make(SUMO_ID, victim="zoo:1", zoo_dir=str(zoo_dir))
    masked = gymnasium.make(SUMO_ID, victim="zoo:1", zoo_dir=str(zoo_dir), masked=True, deterministic=True)
    actions = [np.zeros(8, np.float32)] * 30
    obs_s, _, _ = _episode(stochastic, 0, actions)
    obs_m, _, _ = _episode(masked, 0, actions)
    assert obs_s.shape == obs_m.shape and not np.array_equal(obs_s, obs_m)  # the victims move differently
    assert type(masked.unwrapped.env.victim).__name__ == "MaskedVictim"
    torch.testing.assert_close(torch.as_tensor(_episode(masked, 0, actions)[0]), torch.as_tensor(obs_m))
