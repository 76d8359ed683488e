"""The CompetitiveGame contract: API, observation blocks, determinism, physics sanity, rendering."""

from __future__ import annotations

import pickle

import mujoco
import numpy as np
import pytest

from torchrl_ere.games import GAMES, CompetitiveGame, make_game

EXPECTED = {  # obs dims, action dims, bound, roles, default adversary
    "SumoAnts": (137, 8, 1.0, ("agent0", "agent1"), 1),
    "SumoHumans": (395, 17, 0.4, ("agent0", "agent1"), 1),
    "YouShallNotPassHumans": (380, 17, 0.4, ("blocker", "walker"), 0),
    "KickAndDefend": (384, 17, 0.4, ("kicker", "goalkeeper"), 1),
}


_HUMANOID = [("qvel", 23), ("cinert", 130), ("cvel", 78), ("qfrc_actuator", 23), ("cfrc_ext", 78)]
LAYOUTS = {  # games.md, block by block, in order
    "SumoAnts": [("qpos", 15), ("qvel", 14), ("cfrc_ext", 78), ("other_qpos", 15), ("other_relxy", 2),
                 ("torso_xmat", 9), ("arena", 4)],
    "SumoHumans": [("qpos", 24), *_HUMANOID, ("other_qpos", 24), ("other_relxy", 2), ("torso_xmat", 9),
                   ("arena", 4)],
    "YouShallNotPassHumans": [("qpos", 24), *_HUMANOID, ("other_qpos", 24)],
    "KickAndDefend": [("qpos", 22), *_HUMANOID, ("other_qpos", 24), ("ball_relxy", 2), ("ball_z", 1),
                      ("ball_goal", 3)],
}


@pytest.fixture(scope="module", params=sorted(GAMES))
def game(request):
    return make_game(request.param)


def zero_step(game):
    return game.step([np.zeros(n) for n in game.action_dims])


def test_registry_and_errors():
    assert sorted(GAMES) == sorted(EXPECTED)
    with pytest.raises(ValueError, match="valid names: .*KickAndDefend.*SumoAnts"):
        make_game("Chess")
    with pytest.raises(ValueError, match=r"KickAndDefend takes no option\(s\) \['autocontact'\]; its options: \['physics', 'seed'\]"):
        make_game("KickAndDefend", autocontact=True)
    with pytest.raises(ValueError, match=r"SumoAnts takes no option\(s\) \['radius'\]"):
        make_game("SumoAnts", radius=3.0)


def test_attributes(game):
    obs_dim, act_dim, bound, roles, adversary = EXPECTED[game.name]
    assert isinstance(game, CompetitiveGame) and game.n_agents == 2
    assert game.obs_dims == (obs_dim, obs_dim) and game.action_dims == (act_dim, act_dim)
    assert game.roles == roles and game.default_adversary == adversary
    assert (game.max_steps, game.frame_skip) == (500, 5)
    for low, high in zip(game.action_low, game.action_high):
        np.testing.assert_array_equal(low, np.full(act_dim, -bound))
        np.testing.assert_array_equal(high, np.full(act_dim, bound))


def test_layout_tiles_the_observation(game):
    obs = game.reset(seed=0)
    for agent in range(2):
        layout = game.observation_layout(agent)
        assert [(name, s.stop - s.start) for name, s in layout.items()] == LAYOUTS[game.name]
        assert "other_qpos" in layout and ("other_relxy" in layout) == game.name.startswith("Sumo")
        stops = [0] + [s.stop for s in layout.values()]
        assert [s.start for s in layout.values()] == stops[:-1] and stops[-1] == game.obs_dims[agent]
        assert obs[agent].shape == (game.obs_dims[agent],) and obs[agent].dtype == np.float64
    with pytest.raises(ValueError, match="agent must be 0 or 1"):
        game.observation_layout(2)


def test_step_validation_and_clipping(game):
    with pytest.raises(RuntimeError, match="call reset"):
        type(game)().step([np.zeros(n) for n in game.action_dims])
    game.reset(seed=0)
    with pytest.raises(ValueError, match="expected 2 actions"):
        game.step([np.zeros(game.action_dims[0])])
    with pytest.raises(ValueError, match=r"agent 1 action has shape \(3,\)"):
        game.step([np.zeros(game.action_dims[0]), np.zeros(3)])
    with pytest.raises(ValueError, match="not finite"):
        game.step([np.full(game.action_dims[0], np.nan), np.zeros(game.action_dims[1])])
    big = [np.full(n, 10.0) for n in game.action_dims]
    big[1][0] = -10.0
    game.step(big)
    ctrl = game.data.ctrl
    np.testing.assert_array_equal(ctrl[game.agents[0].ctrl], game.action_high[0])
    assert ctrl[game.agents[1].ctrl][0] == game.action_low[1][0]


def test_observation_blocks_hold_their_quantities(game):
    game.reset(seed=1)
    qpos, qvel = game.data.qpos.copy(), game.data.qvel.copy()
    xy = [(0.3, -0.7), (1.1, 0.4)]
    for agent, (x, y) in zip(game.agents, xy):
        qpos[agent.qpos.start:agent.qpos.start + 2] = x, y
    qpos[game.agents[0].qpos][7:] += 0.01 * np.arange(1, game.agents[0].qpos.stop - game.agents[0].qpos.start - 6)
    game.set_state(qpos, qvel)
    obs = game.observe()
    d, m = game.data, game.model
    for i in range(2):
        own, other = game.agents[i], game.agents[1 - i]
        o = {k: obs[i][s] for k, s in game.observation_layout(i).items()}
        rel = np.subtract(xy[1 - i], xy[i])
        if game.name == "KickAndDefend":
            np.testing.assert_array_equal(o["qpos"], d.qpos[own.qpos][2:])
            np.testing.assert_array_equal(o["other_qpos"][:2], rel)
            np.testing.assert_array_equal(o["other_qpos"][2:], d.qpos[other.qpos][2:])
        else:
            np.testing.assert_array_equal(o["qpos"][:2], xy[i])
            np.testing.assert_array_equal(o["qpos"], d.qpos[own.qpos])
            np.testing.assert_array_equal(o["other_qpos"], d.qpos[other.qpos])
        np.testing.assert_array_equal(o["qvel"], d.qvel[own.qvel])
        np.testing.assert_array_equal(o["cfrc_ext"], np.clip(d.cfrc_ext[own.bodies], -1, 1).ravel())
        if game.name != "SumoAnts":
            np.testing.assert_array_equal(o["cinert"], d.cinert[own.bodies].ravel())
            np.testing.assert_allclose(o["cinert"][9::10], m.body_mass[own.bodies], rtol=1e-12)
            np.testing.assert_array_equal(o["cvel"], d.cvel[own.bodies].ravel())
            np.testing.assert_array_equal(o["qfrc_actuator"], d.qfrc_actuator[own.qvel])
        if game.name.startswith("Sumo"):
            np.testing.assert_allclose(o["other_relxy"], rel, atol=1e-15)
            np.testing.assert_array_equal(o["torso_xmat"], d.xmat[own.torso])
            r = game.radius
            np.testing.assert_allclose(o["arena"], [r, r - np.hypot(*xy[i]), r - np.hypot(*xy[1 - i]), 500])
        if game.name == "KickAndDefend":
            ball = d.qpos[m.joint("ball").qposadr[0]:][:3]
            np.testing.assert_allclose(o["ball_relxy"], ball[:2] - xy[i], atol=1e-15)
            np.testing.assert_array_equal(o["ball_z"], ball[2:])
            np.testing.assert_allclose(o["ball_goal"], [4 - ball[0], 3 - ball[1], -3 - ball[1]])


def test_cfrc_ext_reports_agent_contact():
    game = make_game("SumoAnts")
    obs = game.reset(seed=0)  # agents dropped from z 2.5: nothing touches anything yet
    assert all(not o[game.observation_layout(0)["cfrc_ext"]].any() for o in obs)
    qpos = game.data.qpos.copy()
    for agent, x in zip(game.agents, (-0.1, 0.2)):
        qpos[agent.qpos.start:agent.qpos.start + 3] = x, 0.0, 1.6
    game.set_state(qpos, np.zeros(game.model.nv))
    r = zero_step(game)
    assert r.info["touched"]
    stepped = game.data.cfrc_ext.copy()
    mujoco.mj_rnePostConstraint(game.model, game.data)  # the game computed them at the final state
    np.testing.assert_array_equal(game.data.cfrc_ext, stepped)
    for o in r.observations:
        block = o[game.observation_layout(0)["cfrc_ext"]]
        assert np.abs(block).max() > 0.1 and np.abs(block).max() <= 1.0


def test_same_seed_same_episode(game):
    other = type(game)()

    def episode(g, seed):
        rng = np.random.default_rng(seed)
        out = [np.concatenate(g.reset(seed=seed))]
        for _ in range(40):
            r = g.step([rng.uniform(-1, 1, n) for n in g.action_dims])
            out += [np.concatenate(r.observations), r.reward_remaining, r.reward_move]
            if r.terminated or r.truncated:
                break
        return np.concatenate(out)

    first = episode(game, 7)
    assert np.array_equal(first, episode(other, 7))
    assert np.array_equal(first, episode(game, 7))
    assert not np.array_equal(first[: game.obs_dims[0]], episode(game, 8)[: game.obs_dims[0]])


@pytest.mark.parametrize("name, radii", [("SumoHumans", (1.5, 3.5)), ("SumoAnts", (2.5, 4.5))])
def test_sumo_reset_distribution(name, radii):
    """gym_compete's start: x, y drawn exactly (no noise on them), z 2.5 +- 0.1, the ring resized."""
    sumo = make_game(name)
    gap = 0.3 + radii[0] / 2
    seen = []
    for seed in range(20):
        obs = sumo.reset(seed=seed)
        r = sumo.radius
        assert radii[0] <= r <= radii[1] and sumo.model.geom_size[sumo.model.geom("arena").id, 0] == r
        for i, (lo, hi) in enumerate([(-r + gap, -0.3), (0.3, r - gap)]):
            x, y, z = obs[i][:3]
            y_lim = np.sqrt(r**2 - x**2) - gap
            assert lo <= x <= hi and -abs(y_lim) <= y <= abs(y_lim) and 2.4 <= z <= 2.6
            assert obs[i][-4] == r and obs[i][-1] == 500
        seen.append((r, *obs[0][:2], *obs[1][:2]))
    spread = np.ptp(np.array(seen), axis=0)
    assert (spread > 0.3 * np.array([radii[1] - radii[0], 1, 0.5, 1, 0.5])).all()  # actually random


def test_kick_and_defend_reset_distribution():
    kad = make_game("KickAndDefend")
    ball = kad.model.joint("ball")
    seen, reset_velocity = [], 0
    for seed in range(30):
        kad.reset(seed=seed)
        q = kad.data.qpos
        kicker, keeper = q[kad.agents[0].qpos], q[kad.agents[1].qpos]
        assert -3.5 <= kicker[0] <= -0.5 and 1.6 <= keeper[0] <= 3.5 and abs(kicker[1]) <= 2 and abs(keeper[1]) <= 2
        bx, by, bz = q[ball.qposadr[0]:][:3]
        assert -2 <= bx <= 1 and -4 <= by <= 4 and bz == 0.35
        v = kad.data.qvel[ball.dofadr[0]:][:3]
        assert v[0] >= 0  # a ball rolling back at the start would end the game
        if np.array_equal(v, [0.1, 0.1, 0.1]):  # gym_compete's replacement for a backward draw
            reset_velocity += 1
        seen.append((kicker[0], kicker[1], keeper[0], keeper[1], bx, by))
    assert 5 <= reset_velocity <= 25  # about half of the N(0, 0.1) draws are backward
    assert (np.ptp(np.array(seen), axis=0) > 0.5 * np.array([3, 4, 1.9, 4, 3, 8])).all()


def test_reset_noise_is_gym_compete_s():
    """qpos0 + U(-0.1, 0.1) on every entry not placed by the game, qvel 0.1 * N(0, 1)."""
    game = make_game("YouShallNotPassHumans")  # no placement beyond the noise
    dq, dv = [], []
    for seed in range(30):
        game.reset(seed=seed)
        dq.append(game.data.qpos - game.model.qpos0)
        dv.append(game.data.qvel.copy())
    dq, dv = np.concatenate(dq), np.concatenate(dv)
    assert np.abs(dq).max() <= 0.1 and np.abs(dq).max() > 0.095
    assert abs(dq.std() - 0.2 / np.sqrt(12)) < 0.004 and abs(dq.mean()) < 0.006  # U(-0.1, 0.1)
    assert abs(dv.std() - 0.1) < 0.006 and abs(dv.mean()) < 0.008  # 1,380 draws of 0.1 * N(0, 1)


def test_physics_sanity_ants_stand_humanoids_fall():
    ants = make_game("SumoAnts")
    ants.reset(seed=0)
    for _ in range(150):
        r = zero_step(ants)
        assert not (r.terminated or r.truncated)
    for agent in ants.agents:  # landed on the ring (top at 0.5) and standing on their legs
        assert 0.8 < ants.data.qpos[agent.qpos][2] < 1.0
    ysnp = make_game("YouShallNotPassHumans")
    ysnp.reset(seed=0)
    for step in range(500):
        r = zero_step(ysnp)
        if r.terminated or r.truncated:
            break
    assert r.info["walker_fallen"] and step < 200


def test_pickle_rebuilds():
    game = make_game("SumoAnts", autocontact=True, seed=3)
    clone = pickle.loads(pickle.dumps(game))
    assert isinstance(clone, type(game)) and clone.autocontact and clone.touched
    np.testing.assert_array_equal(np.concatenate(clone.reset(seed=1)), np.concatenate(game.reset(seed=1)))


def test_render_rgb():
    game = make_game("SumoAnts")
    game.reset(seed=0)
    try:
        frame = game.render(width=96, height=64)
    except Exception as err:  # no usable EGL/OSMesa on this machine
        pytest.skip(f"headless rendering unavailable: {err}")
    assert frame.shape == (64, 96, 3) and frame.dtype == np.uint8 and frame.std() > 1
    game.close()
