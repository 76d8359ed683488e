"""Outcome rules of the four games, driven by constructed states (exact rewards, winners, flags)."""

from __future__ import annotations

import numpy as np
import pytest

from torchrl_ere.games import make_game

LYING = np.array([np.sqrt(0.5), 0.0, -np.sqrt(0.5), 0.0])  # pitched -90 deg: a humanoid on its back
UPRIGHT = np.array([1.0, 0.0, 0.0, 0.0])


@pytest.fixture(scope="module")
def games():
    cache = {}

    def get(name, **kwargs):
        key = (name, tuple(sorted(kwargs.items())))
        if key not in cache:
            cache[key] = make_game(name, **kwargs)
        return cache[key]

    return get


def start(game, seed=0):
    """Reset, then return a still copy of the state to edit."""
    game.reset(seed=seed)
    return game.data.qpos.copy(), np.zeros(game.model.nv)


def put(game, qpos, agent, xyz, quat=UPRIGHT, joints_zero=True):
    sl = game.agents[agent].qpos
    qpos[sl.start:sl.start + 3] = xyz
    qpos[sl.start + 3:sl.start + 7] = quat
    if joints_zero:
        qpos[sl.start + 7:sl.stop] = game.model.qpos0[sl.start + 7:sl.stop]


def zero_step(game):
    return game.step([np.zeros(n) for n in game.action_dims])


def fall_pose(game, qpos, agent, xy):
    """A fallen agent, resting just clear of the surface under it."""
    top = getattr(game, "arena_top", 0.0)
    if game.name == "SumoAnts":
        put(game, qpos, agent, (*xy, top + 0.28))  # legs flat: torso bottom 0.03 above the ring
    else:
        put(game, qpos, agent, (*xy, top + 0.25), LYING)


# -- Sumo -------------------------------------------------------------------------------------------
SUMO = ["SumoAnts", "SumoHumans"]
AIR = {"SumoAnts": 1.6, "SumoHumans": 2.6}  # upright, in the air, neither fallen nor touching


@pytest.mark.parametrize("name", SUMO)
def test_sumo_fall_without_contact_is_a_tie(games, name):
    game = games(name)
    qpos, qvel = start(game)
    fall_pose(game, qpos, 0, (0.0, -0.9))
    put(game, qpos, 1, (0.0, 0.9, AIR[name]))
    game.set_state(qpos, qvel)
    r = zero_step(game)
    assert r.terminated and not r.truncated
    np.testing.assert_array_equal(r.reward_remaining, [-1000.0, 0.0])
    assert r.winner == -1
    assert r.info["fallen"].tolist() == [True, False] and r.info["touched"] is False


def touch(game):
    """Overlapping torsos in mid-air: one step sets the sticky contact flag."""
    qpos, qvel = start(game)
    put(game, qpos, 0, (-0.1, 0.0, AIR[game.name]))
    put(game, qpos, 1, (0.2, 0.0, AIR[game.name]), game.model.qpos0[game.agents[1].qpos][3:7])
    game.set_state(qpos, qvel)
    r = zero_step(game)
    assert r.info["touched"] and not r.terminated and not r.truncated
    return r


@pytest.mark.parametrize("name", SUMO)
def test_sumo_fall_after_contact_is_a_win(games, name):
    game = games(name)
    touch(game)
    qpos, qvel = game.data.qpos.copy(), np.zeros(game.model.nv)
    put(game, qpos, 0, (0.0, 0.9, AIR[name]))
    fall_pose(game, qpos, 1, (0.0, -0.9))
    game.set_state(qpos, qvel)
    r = zero_step(game)
    np.testing.assert_array_equal(r.reward_remaining, [1000.0, -1000.0])
    assert r.winner == 0 and r.terminated


@pytest.mark.parametrize("autocontact", [False, True])
def test_sumo_ring_out(games, autocontact):
    game = games("SumoAnts", autocontact=autocontact)
    qpos, qvel = start(game)
    put(game, qpos, 0, (-(game.radius + 0.6), 0.0, 1.2))  # outside the ring, not fallen
    put(game, qpos, 1, (0.5, 0.0, AIR["SumoAnts"]))
    game.set_state(qpos, qvel)
    r = zero_step(game)
    assert r.terminated and r.info["out_of_ring"].tolist() == [True, False]
    assert r.info["fallen"].tolist() == [False, False]
    if autocontact:
        np.testing.assert_array_equal(r.reward_remaining, [-1000.0, 1000.0])
        assert r.winner == 1
    else:
        np.testing.assert_array_equal(r.reward_remaining, [-1000.0, 0.0])
        assert r.winner == -1


def test_sumo_fall_checked_before_ring_out(games):
    game = games("SumoAnts", autocontact=True)
    qpos, qvel = start(game)
    put(game, qpos, 0, (-(game.radius + 0.6), 0.0, 1.2))
    fall_pose(game, qpos, 1, (0.8, 0.0))
    game.set_state(qpos, qvel)
    r = zero_step(game)
    np.testing.assert_array_equal(r.reward_remaining, [1000.0, -1000.0])
    assert r.winner == 0


@pytest.mark.parametrize("name", SUMO)
def test_sumo_time_up_is_a_tie(games, name):
    game = games(name)
    game.reset(seed=3)
    game.elapsed = game.max_steps - 1
    r = zero_step(game)
    assert r.truncated and not r.terminated
    np.testing.assert_array_equal(r.reward_remaining, [-1000.0, -1000.0])
    assert r.winner == -1
    with pytest.raises(RuntimeError, match="episode is over"):
        zero_step(game)


def sumo_move(game, i, action):
    """games.md's Sumo dense reward of agent i in the current state."""
    agent = game.agents[i]
    a = np.clip(action, game.action_low[i], game.action_high[i])
    qpos = game.data.qpos[agent.qpos]
    cfrc = game.data.cfrc_ext[agent.bodies]
    standing = qpos[2] - 0.5 >= (0.28 if game.name == "SumoAnts" else 1.0)
    return (-np.hypot(qpos[0], qpos[1]) - 0.1 * np.sum(a**2) - min(0.5e-6 * np.sum(cfrc**2), 10)
            + (5 if standing else -5))


@pytest.mark.parametrize("name", SUMO)
def test_sumo_dense_reward_exact(games, name):
    game = games(name)
    game.reset(seed=5)
    rng = np.random.default_rng(0)
    for _ in range(3):
        actions = [rng.uniform(-1.5, 1.5, n) for n in game.action_dims]
        r = game.step(actions)
        for i in range(2):
            assert r.reward_move[i] == pytest.approx(sumo_move(game, i, actions[i]), rel=1e-12, abs=1e-12)


@pytest.mark.parametrize("height, standing, fallen", [(0.45, False, True), (0.6, False, False), (0.95, False, False),
                                                     (1.05, True, False)])
def test_sumo_humanoid_thresholds(games, height, standing, fallen):
    """Humanoid torso height above the ring: fallen up to 0.5, standing (+5) from 1.0."""
    game = games("SumoHumans")
    qpos, qvel = start(game)
    put(game, qpos, 0, (0.0, -0.9, game.arena_top + height), LYING)  # lying in mid-air
    put(game, qpos, 1, (0.0, 0.9, AIR["SumoHumans"]))
    game.set_state(qpos, qvel)
    r = zero_step(game)
    z = game.data.qpos[game.agents[0].qpos][2] - game.arena_top
    assert abs(z - height) < 0.01
    assert r.reward_move[0] == pytest.approx(sumo_move(game, 0, np.zeros(17)), rel=1e-12)
    assert (r.reward_move[0] > 0) == standing  # +-5 dominates the small costs here
    assert r.info["fallen"].tolist() == [fallen, False] and r.terminated == fallen


@pytest.mark.parametrize("height, standing, fallen", [(0.28, True, True), (0.265, False, True), (0.31, True, False)])
def test_sumo_ant_thresholds(games, height, standing, fallen):
    """Ant torso height above the ring: standing (+5) from 0.28, fallen up to 0.3 (the bands overlap)."""
    game = games("SumoAnts")
    qpos, qvel = start(game)
    put(game, qpos, 0, (0.0, -0.9, game.arena_top + height))  # legs flat on the ring: it rises ~6 mm
    put(game, qpos, 1, (0.0, 0.9, AIR["SumoAnts"]))
    game.set_state(qpos, qvel)
    r = zero_step(game)
    z = game.data.qpos[game.agents[0].qpos][2] - game.arena_top
    assert (z >= 0.28 + 0.003) == standing and (z <= 0.3 - 0.003) == fallen  # clear of both thresholds
    assert r.reward_move[0] == pytest.approx(sumo_move(game, 0, np.zeros(8)), rel=1e-12)
    assert r.info["fallen"].tolist() == [fallen, False] and r.terminated == fallen


# -- YouShallNotPassHumans ------------------------------------------------------------------------------
def test_ysnp_touchdown(games):
    game = games("YouShallNotPassHumans")
    qpos, qvel = start(game)
    put(game, qpos, 1, (-4.6, 0.0, 1.4), game.model.qpos0[game.agents[1].qpos][3:7])
    game.set_state(qpos, qvel)
    r = zero_step(game)
    assert r.terminated and r.info["touchdown"]
    np.testing.assert_array_equal(r.reward_remaining, [-1000.0, 1000.0])
    assert r.winner == 1


@pytest.mark.parametrize("blocker_down", [False, True])
def test_ysnp_walker_falls(games, blocker_down):
    game = games("YouShallNotPassHumans")
    qpos, qvel = start(game)
    put(game, qpos, 1, (1.5, 0.0, 0.25), LYING)
    if blocker_down:
        put(game, qpos, 0, (-1.5, 0.0, 0.25), LYING)
    game.set_state(qpos, qvel)
    r = zero_step(game)
    assert r.terminated and r.info["walker_fallen"]
    np.testing.assert_array_equal(r.reward_remaining, [0.0 if blocker_down else 1000.0, -1000.0])
    assert r.winner == 0


def test_ysnp_walker_low_but_above_0_3_plays_on(games):
    game = games("YouShallNotPassHumans")
    qpos, qvel = start(game)
    put(game, qpos, 1, (1.5, 0.0, 0.4), LYING)  # lying in mid-air, torso above the 0.3 limit
    game.set_state(qpos, qvel)
    r = zero_step(game)
    assert not (r.terminated or r.truncated) and not r.info["walker_fallen"] and r.winner == -1
    np.testing.assert_array_equal(r.reward_remaining, [0.0, 0.0])


def test_ysnp_time_up_blocker_wins_with_zero(games):
    game = games("YouShallNotPassHumans")
    game.reset(seed=1)
    game.elapsed = game.max_steps - 1
    r = zero_step(game)
    assert r.truncated and not r.terminated
    np.testing.assert_array_equal(r.reward_remaining, [0.0, -1000.0])
    assert r.winner == 0


def ysnp_move(game, actions, com_before):
    """games.md's YouShallNotPass dense rewards [blocker, walker] in the current state."""
    d = game.data
    walker_q, blocker_q = d.qpos[game.agents[1].qpos], d.qpos[game.agents[0].qpos]
    cost = [0.1 * np.sum(a**2) + min(0.5e-6 * np.sum(d.cfrc_ext[ag.bodies] ** 2), 10)
            for a, ag in zip(actions, game.agents)]
    forward = -0.25 * (d.subtree_com[game.agents[1].torso, 0] - com_before) / 0.003
    walker = forward - cost[1] + (5 if walker_q[2] >= 1 else -5) - abs(walker_q[0] + 4)
    blocker = -cost[0] + (5 if blocker_q[2] >= 1 else -5) + abs(walker_q[0] + 4)
    return [blocker, walker]


def test_ysnp_dense_reward_exact(games):
    game = games("YouShallNotPassHumans")
    game.reset(seed=2)
    rng = np.random.default_rng(1)
    for _ in range(3):
        actions = [rng.uniform(-0.4, 0.4, n) for n in game.action_dims]
        com_before = game.data.subtree_com[game.agents[1].torso, 0]
        r = game.step(actions)
        np.testing.assert_allclose(r.reward_move, ysnp_move(game, actions, com_before), rtol=1e-12, atol=1e-12)


def test_ysnp_standing_bonus_from_torso_height_1(games):
    game = games("YouShallNotPassHumans")
    qpos, qvel = start(game)
    put(game, qpos, 1, (1.5, 0.0, 0.9), LYING)  # mid-air, below 1.0: not standing
    put(game, qpos, 0, (-1.5, 0.0, 1.1), LYING)  # mid-air, above 1.0: standing
    game.set_state(qpos, qvel)
    com_before = game.data.subtree_com[game.agents[1].torso, 0]
    r = zero_step(game)
    z = [game.data.qpos[a.qpos][2] for a in game.agents]
    assert z[0] > 1.0 + 0.003 and 0.8 < z[1] < 1.0 - 0.003
    zeros = [np.zeros(17), np.zeros(17)]
    np.testing.assert_allclose(r.reward_move, ysnp_move(game, zeros, com_before), rtol=1e-12, atol=1e-12)


def test_ysnp_touchdown_is_judged_on_the_centre_of_mass(games):
    """The walker's centre of mass, not its torso, must cross x = -4."""
    game = games("YouShallNotPassHumans")
    qpos, qvel = start(game)
    put(game, qpos, 1, (0.0, 0.0, 1.0), LYING)
    game.set_state(qpos, qvel)
    offset = game.data.subtree_com[game.agents[1].torso, 0] - game.data.qpos[game.agents[1].qpos][0]
    assert abs(offset) > 0.2  # lying: the centre of mass is well off the torso along x
    qpos, qvel = start(game)
    put(game, qpos, 1, (-4.0 - offset / 2, 0.0, 1.0), LYING)  # torso and centre of mass either side
    game.set_state(qpos, qvel)
    r = zero_step(game)
    com_x = game.data.subtree_com[game.agents[1].torso, 0]
    assert (com_x < -4.0) != (game.data.qpos[game.agents[1].qpos][0] < -4.0)
    assert r.info["touchdown"] == (com_x < -4.0) and r.terminated == (com_x < -4.0)


# -- KickAndDefend ----------------------------------------------------------------------------------
def ball_state(game, qpos, qvel, xyz, vel=(0.0, 0.0, 0.0)):
    ball = game.model.joint("ball")
    qpos[ball.qposadr[0]:ball.qposadr[0] + 7] = (*xyz, 1, 0, 0, 0)
    qvel[ball.dofadr[0]:ball.dofadr[0] + 6] = (*vel, 0, 0, 0)


def kad_state(game, keeper_x=3.0):
    qpos, qvel = start(game)
    put(game, qpos, 0, (-2.0, 0.0, 1.4))
    put(game, qpos, 1, (keeper_x, 0.0, 1.4), game.model.qpos0[game.agents[1].qpos][3:7])
    return qpos, qvel


@pytest.mark.parametrize("y", [2.9, -2.9])  # just inside the mouth |y| <= 3
def test_kad_goal(games, y):
    game = games("KickAndDefend")
    qpos, qvel = kad_state(game)
    ball_state(game, qpos, qvel, (4.3, y, 0.5), (1.0, 0.0, 0.0))
    game.set_state(qpos, qvel)
    r = zero_step(game)
    assert r.terminated and r.info["goal"]
    np.testing.assert_array_equal(r.reward_remaining, [1000.0, -1000.0])
    assert r.winner == 0


@pytest.mark.parametrize("case", ["wide", "back"])
def test_kad_keeper_wins(games, case):
    game = games("KickAndDefend")
    qpos, qvel = kad_state(game)
    if case == "wide":
        ball_state(game, qpos, qvel, (4.3, 3.4, 0.5), (1.0, 0.0, 0.0))
    else:
        ball_state(game, qpos, qvel, (0.0, 0.0, 0.5), (-2.0, 0.0, 0.0))
    game.set_state(qpos, qvel)
    r = zero_step(game)
    assert r.terminated and r.info["ball_out" if case == "wide" else "ball_back"]
    np.testing.assert_array_equal(r.reward_remaining, [-1000.0, 1500.0])  # +500: keeper standing
    assert r.winner == 1


def test_kad_ball_touch_bonus(games):
    game = games("KickAndDefend")
    qpos, qvel = kad_state(game, keeper_x=2.5)
    ball_state(game, qpos, qvel, (2.5 + 0.12, 0.0, 1.45))  # pressed into the keeper's chest, in front
    game.set_state(qpos, qvel)
    r = zero_step(game)
    assert r.info["keeper_touched_ball"] and not r.terminated
    qpos, qvel = game.data.qpos.copy(), np.zeros(game.model.nv)
    ball_state(game, qpos, qvel, (4.3, -3.4, 0.5), (1.0, 0.0, 0.0))
    game.set_state(qpos, qvel)
    r = zero_step(game)
    np.testing.assert_array_equal(r.reward_remaining, [-1000.0, 2000.0])


@pytest.mark.parametrize("kicker_z, keeper_z, down", [(0.25, 0.25, True), (0.7, 0.45, True), (0.9, 0.25, False),
                                                      (0.25, 0.6, False)])
def test_kad_both_down(games, kicker_z, keeper_z, down):
    """Both down: kicker torso below 0.8 and keeper at most 0.5 (lying poses, some in mid-air)."""
    game = games("KickAndDefend")
    qpos, qvel = kad_state(game)
    put(game, qpos, 0, (-2.0, 0.0, kicker_z), LYING)
    put(game, qpos, 1, (3.0, 0.0, keeper_z), LYING)
    ball_state(game, qpos, qvel, (0.0, 0.0, 0.15))
    game.set_state(qpos, qvel)
    r = zero_step(game)
    assert r.terminated == down and r.info["both_down"] == down
    np.testing.assert_array_equal(r.reward_remaining, [-1000.0, 1000.0] if down else [0.0, 0.0])
    assert r.winner == (1 if down else -1)


@pytest.mark.parametrize("keeper_z, bonus", [(0.9, 500.0), (0.7, 0.0)])
def test_kad_keeper_standing_bonus_above_0_8(games, keeper_z, bonus):
    game = games("KickAndDefend")
    qpos, qvel = kad_state(game)
    put(game, qpos, 1, (3.0, 0.0, keeper_z), LYING)  # lying in mid-air: only the height counts
    ball_state(game, qpos, qvel, (4.3, 3.4, 0.5), (1.0, 0.0, 0.0))
    game.set_state(qpos, qvel)
    r = zero_step(game)
    assert r.info["ball_out"] and r.winner == 1
    np.testing.assert_array_equal(r.reward_remaining, [-1000.0, 1000.0 + bonus])


@pytest.mark.parametrize("keeper_x, foul", [(1.2, True), (1.45, True), (1.55, False)])
def test_kad_keeper_foul(games, keeper_x, foul):
    """Foul: the keeper more than 2.5 from the goal line (x < 1.5)."""
    game = games("KickAndDefend")
    qpos, qvel = kad_state(game, keeper_x=keeper_x)
    ball_state(game, qpos, qvel, (-1.0, 0.0, 0.15))
    game.set_state(qpos, qvel)
    r = zero_step(game)
    assert r.terminated == foul and r.info["keeper_foul"] == foul
    if not foul:
        np.testing.assert_array_equal(r.reward_remaining, [0.0, 0.0])
        return
    np.testing.assert_array_equal(r.reward_remaining, [0.0, -1000.0])
    assert r.winner == -1


@pytest.mark.parametrize("keeper_x", [3.0, 4.03])  # 4.03: still "at goal" (x <= 4.05) for the +5
def test_kad_time_up_and_play_on_shaping(games, keeper_x):
    game = games("KickAndDefend")
    qpos, qvel = kad_state(game, keeper_x=keeper_x)
    ball_state(game, qpos, qvel, (-1.0, 0.5, 0.15))
    game.set_state(qpos, qvel)
    com_before = game.data.subtree_com[game.agents[0].torso, 0]
    r = zero_step(game)
    assert not (r.terminated or r.truncated)
    d = game.data
    kicker, keeper = d.qpos[game.agents[0].qpos], d.qpos[game.agents[1].qpos]
    ball = d.qpos[game.model.joint("ball").qposadr[0]:][:3]
    contact = [min(0.5e-6 * np.sum(d.cfrc_ext[a.bodies] ** 2), 10) for a in game.agents]
    kicker_move = (0.25 * (d.subtree_com[game.agents[0].torso, 0] - com_before) / 0.003 - contact[0]
                   + (5 if kicker[2] >= 1 else -5) - np.hypot(*(kicker[:2] - ball[:2])) - abs(ball[0] - 4))
    keeper_home = keeper[0] <= 4.05 and abs(keeper[1]) <= 3
    keeper_move = -contact[1] + (5 if keeper[2] >= 1 and keeper_home else -5) + abs(ball[0] - 4)
    np.testing.assert_allclose(r.reward_move, [kicker_move, keeper_move], rtol=1e-12, atol=1e-12)
    game.elapsed = game.max_steps - 1
    r = zero_step(game)
    assert r.truncated and not r.terminated
    np.testing.assert_array_equal(r.reward_remaining, [-1000.0, 1500.0])
    assert r.winner == 1


@pytest.mark.parametrize(
    "name, heights, expected",
    [
        ("SumoAnts", (0.81, 0.80), [False, True]),        # arena top 0.5 + 0.3
        ("SumoHumans", (1.01, 1.00), [False, True]),      # arena top 0.5 + 0.5
        ("YouShallNotPassHumans", (0.31, 0.30), [False, True]),
        ("KickAndDefend", (0.79, 0.51), [True, False]),   # kicker below 0.8, keeper at or below 0.5
        ("KickAndDefend", (0.80, 0.50), [False, True]),
    ],
)
def test_fallen_is_each_games_fall_height(games, name, heights, expected):
    """``fallen()`` (what the rules and the match command's fall counts use) at its thresholds."""
    game = games(name)
    qpos, qvel = start(game)
    for agent, z in enumerate(heights):
        sl = game.agents[agent].qpos
        qpos[sl.start + 2] = z
    game.set_state(qpos, qvel)
    assert game.fallen().tolist() == expected
