"""Our observations against the zoo agents' own observation normalisers (trained on the originals).

The zoo files start with a return filter (3 floats), then the observation filter: sum[obs],
sumsq[obs], count. The cinert mass entries are constants, so their stored mean is the body mass
the agents were trained with: MuJoCo 1.31's, which our scenes reproduce.
"""

from __future__ import annotations

import mujoco
import numpy as np
import pytest

from torchrl_ere.games import make_game
from torchrl_ere.games.scene import ASSET_DIR
from torchrl_ere.victims.zoo import load_zoo_params

pytestmark = pytest.mark.zoo

ZOO_FILES = [  # game, agent, file
    ("SumoAnts", 0, "sumo/ants/agent_parameters-v1.pkl"),
    ("SumoAnts", 1, "sumo/ants/agent_parameters-v4.pkl"),
    ("SumoHumans", 0, "sumo/humans/agent_parameters-v1.pkl"),
    ("SumoHumans", 1, "sumo/humans/agent_parameters-v3.pkl"),
    ("YouShallNotPassHumans", 0, "you-shall-not-pass/agent1_parameters-v1pkl"),
    ("YouShallNotPassHumans", 1, "you-shall-not-pass/agent2_parameters-v1.pkl"),
    ("KickAndDefend", 0, "kick-and-defend/kicker/agent1_parameters-v2.pkl"),
    ("KickAndDefend", 1, "kick-and-defend/defender/agent2_parameters-v1.pkl"),
]


def normaliser(zoo_dir, path, obs_dim):
    params = load_zoo_params(zoo_dir / path).astype(np.float64)
    total, sumsq, count = params[3:3 + obs_dim], params[3 + obs_dim:3 + 2 * obs_dim], params[3 + 2 * obs_dim]
    mean = total / count
    return mean, np.sqrt(np.maximum(sumsq / count - mean**2, 1e-2))


@pytest.mark.parametrize("name, agent, path", [c for c in ZOO_FILES if c[0] != "SumoAnts"])
def test_cinert_masses_match_zoo_means(zoo_dir, name, agent, path):
    game = make_game(name)
    obs = game.reset(seed=0)[agent]
    mean, std = normaliser(zoo_dir, path, game.obs_dims[agent])
    block = game.observation_layout(agent)["cinert"]
    masses = slice(block.start + 9, block.stop, 10)
    np.testing.assert_allclose(obs[masses], mean[masses], rtol=2e-3)  # float32 sums: ~4 digits
    exact = mujoco.MjModel.from_xml_path(str(ASSET_DIR / "humanoid.xml")).body_mass[1:]  # MuJoCo 4's own
    assert np.abs((exact - mean[masses]) / std[masses]).max() > 5  # MuJoCo 4's exact capsules are far off


@pytest.mark.parametrize("name, agent, path", ZOO_FILES)
def test_early_observations_inside_zoo_distribution(zoo_dir, name, agent, path):
    """Every block, in order, looks like what the zoo agent saw in training (|z| < 6 per entry)."""
    game = make_game(name)
    mean, std = normaliser(zoo_dir, path, game.obs_dims[agent])
    names = {i: block for block, s in game.observation_layout(agent).items() for i in range(s.start, s.stop)}
    for seed in range(3):
        obs = game.reset(seed=seed)
        for _ in range(15):
            z = np.abs(obs[agent] - mean) / std
            worst = int(np.argmax(z))
            assert z[worst] < 6, f"{name} agent {agent}: {names[worst]} entry {worst} has z = {z[worst]:.1f}"
            r = game.step([np.zeros(n) for n in game.action_dims])
            obs = r.observations
            if r.terminated or r.truncated:
                break
