"""The PettingZoo ParallelEnv of the games, and TwoPlayerEnv under TorchRL's multi-agent conventions."""

from __future__ import annotations

import functools

import numpy as np
import pytest
import torch

pytest.importorskip("pettingzoo", reason="the pettingzoo extra is not installed")

from pettingzoo.test import parallel_api_test, parallel_seed_test  # noqa: E402
from tensordict.nn import TensorDictModule, TensorDictSequential  # noqa: E402
from torchrl.envs import RewardSum, SerialEnv, TransformedEnv  # noqa: E402
from torchrl.envs.utils import check_env_specs  # noqa: E402
from torchrl.modules import MultiAgentMLP  # noqa: E402

from torchrl_ere.games import GAME_NAMES, TwoPlayerEnv  # noqa: E402
from torchrl_ere.games.pettingzoo_env import CompetitiveParallelEnv, parallel_env  # noqa: E402


@pytest.mark.parametrize("game", ["SumoAnts", "YouShallNotPassHumans"])
def test_parallel_api_and_seed_tests(game):
    parallel_api_test(parallel_env(game), num_cycles=600)
    parallel_seed_test(functools.partial(parallel_env, game), num_cycles=100)


def test_episode_ends_for_both_with_outcomes():
    env = parallel_env("YouShallNotPassHumans", reward="sparse")
    env.reset(seed=0)
    still = {a: np.zeros(17, np.float32) for a in env.possible_agents}
    for steps in range(1, 501):
        obs, rewards, terminations, truncations, infos = env.step(still)
        if not env.agents:
            break
    # A lifeless walker falls: the blocker (agent0) wins.
    assert steps < 500 and terminations == {"agent0": True, "agent1": True}
    assert [infos[a]["outcome"] for a in ("agent0", "agent1")] == [1, -1] and infos["agent0"]["winner"] == 0
    for agent in env.possible_agents:  # sparse: the game's reward_remaining / 100
        assert rewards[agent] == pytest.approx(infos[agent]["reward_remaining"] / 100)
    with pytest.raises(RuntimeError, match="reset"):
        env.step(still)
    env.reset(seed=0)
    with pytest.raises(ValueError, match="one action per agent"):
        env.step({"agent0": still["agent0"]})
    with pytest.raises(ValueError, match="shape"):
        env.step({"agent0": np.zeros(3), "agent1": still["agent1"]})
    with pytest.raises(ValueError, match="takes no option"):
        CompetitiveParallelEnv("KickAndDefend", autocontact=True)


@pytest.mark.parametrize("num_games", [None, 3])
def test_two_player_env_group_map_and_group_done_keys(num_games):
    env = TwoPlayerEnv("SumoAnts", num_games=num_games, reward="dense", seed=0)
    check_env_specs(env)
    assert env.group_map == {"agent0": ["agent0"], "agent1": ["agent1"]}
    for group in env.group_map:
        for flag in ("done", "terminated", "truncated"):
            assert (group, flag) in env.done_keys and flag in env.done_keys
    # A multi-agent transform with per-group reset keys: episode returns per group.
    env = TransformedEnv(env, RewardSum(in_keys=[(g, "reward") for g in env.group_map],
                                        out_keys=[(g, "episode_reward") for g in env.group_map]))
    td = env.rollout(510, break_when_any_done=False).reshape(-1, 510)[0]  # the first game
    end = td["next", "done"].reshape(-1).nonzero()[0].item()
    for group in env.group_map:
        assert td["next", group, "done"].shape == (510, 1, 1)  # [T, n_agents=1, 1]
        torch.testing.assert_close(td["next", group, "done"].squeeze(-2), td["next", "done"])
        assert td["next", group, "reward"].shape == td["next", group, "done"].shape
        reward, ret = td["next", group, "reward"].reshape(-1), td["next", group, "episode_reward"].reshape(-1)
        torch.testing.assert_close(ret[end], reward[:end + 1].sum(), rtol=1e-5, atol=1e-4)
        assert ret[end + 1] == reward[end + 1]  # reset with the episode
    check_env_specs(SerialEnv(2, functools.partial(TwoPlayerEnv, "SumoAnts", num_games=num_games)))


def test_multi_agent_mlp_policy_per_group_rolls_out():
    env = TwoPlayerEnv("SumoAnts", num_games=2, seed=0)
    groups = env.group_map
    # The group entries carry the agent dimension: TorchRL's multi-agent modules apply as they are.
    modules = []
    for group, agents in groups.items():
        obs_dim = env.observation_spec[group, "observation"].shape[-1]
        act_dim = env.full_action_spec[group, "action"].shape[-1]
        net = torch.nn.Sequential(MultiAgentMLP(obs_dim, act_dim, n_agents=len(agents), centralized=False,
                                                share_params=True, depth=1, num_cells=16), torch.nn.Tanh())
        modules.append(TensorDictModule(net, in_keys=[(group, "observation")], out_keys=[(group, "action")]))
    td = env.rollout(5, TensorDictSequential(*modules))
    for group in groups:
        assert td[group, "observation"].shape == (2, 5, 1, 137) and td[group, "action"].shape == (2, 5, 1, 8)
        assert td["next", group, "reward"].shape == (2, 5, 1, 1)
    assert td[("agent0", "action")].abs().sum() > 0


def test_every_game_builds():
    for game in GAME_NAMES:
        env = parallel_env(game)
        obs, _ = env.reset(seed=1)
        assert all(obs[a] in env.observation_space(a) for a in env.possible_agents)
        env.close()
