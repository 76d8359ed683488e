"""TorchRL and Gymnasium envs of the games: specs, victim protocol, rewards, outcomes, seeding, video."""

from __future__ import annotations

import functools
import os

os.environ.setdefault("MUJOCO_GL", "egl")

import gymnasium  # noqa: E402
import numpy as np  # noqa: E402
import pytest  # noqa: E402
import torch  # noqa: E402
from tensordict import TensorDict  # noqa: E402
from tensordict.nn import TensorDictModule, TensorDictModuleBase, TensorDictSequential  # noqa: E402
from torchrl.envs import ParallelEnv, SerialEnv  # noqa: E402
from torchrl.envs.utils import check_env_specs  # noqa: E402

from torchrl_ere.games import GAMES, make_game  # noqa: E402
from torchrl_ere.games.gym_env import ENV_IDS  # noqa: E402
from torchrl_ere.games.torchrl_env import AdversaryEnv, TwoPlayerEnv  # noqa: E402

SUMO = "SumoAnts"


class Zeros:
    """A lifeless victim (picklable, for ParallelEnv workers)."""

    def __init__(self, dim: int):
        self.dim = dim

    def __call__(self, obs: torch.Tensor) -> torch.Tensor:
        return torch.zeros(self.dim)


@functools.lru_cache(maxsize=None)
def action_dims(name: str) -> tuple[int, int]:
    return tuple(make_game(name).action_dims)


class StepCounter(TensorDictModuleBase):
    """A stateful victim: its state "count" restarts at is_init; it records every call it sees."""

    in_keys = ["observation", "is_init", "count"]
    out_keys = ["action", "count"]

    def __init__(self, dim: int, scale: float = 0.0):
        super().__init__()
        self.dim, self.scale, self.seen = dim, scale, []

    def forward(self, td):
        is_init = bool(td.get("is_init"))
        count = torch.zeros(1, dtype=torch.int64) if is_init else td.get("count") + 1
        self.seen.append((is_init, int(count)))
        td.set("count", count)
        return td.set("action", torch.full((self.dim,), self.scale * float(count)))


class NextStateVictim(TensorDictModuleBase):
    """Writes its new state under ("next", "h") as torchrl's recurrent modules do."""

    in_keys = ["observation", "is_init", "h"]
    out_keys = ["action", ("next", "h")]

    def __init__(self, dim: int):
        super().__init__()
        self.dim, self.seen = dim, []

    def forward(self, td):
        h = torch.zeros(1) if bool(td.get("is_init")) else td.get("h")
        self.seen.append(float(h))
        td.set(("next", "h"), h + 1)
        return td.set("action", torch.zeros(self.dim))


class Recorder:
    """A game proxy that records every StepResult (to compare env outputs with the game's)."""

    def __init__(self, game):
        self._game = game
        self.results = []
        self.actions = []

    def __getattr__(self, name):
        return getattr(self._game, name)

    def step_games(self, actions):  # what the envs call (a one-game batch here)
        self.actions.append([np.array(a[0], copy=True) for a in actions])
        res = self._game.step_games(actions)
        self.results.append(res.game(0))
        return res


# -- specs ------------------------------------------------------------------------------------------


@pytest.mark.parametrize("name", sorted(GAMES))
def test_check_env_specs_both_views(name):
    adv = make_game(name).default_adversary
    check_env_specs(TwoPlayerEnv(name, seed=0))
    env = AdversaryEnv(name, Zeros(action_dims(name)[1 - adv]), seed=0, expose_victim=True)
    check_env_specs(env)
    assert env.action_spec.shape == (action_dims(name)[adv],)
    assert env.observation_spec["observation"].dtype == torch.float32


def test_check_env_specs_serial_and_parallel():
    make_adv = functools.partial(AdversaryEnv, SUMO, Zeros(action_dims(SUMO)[0]))
    make_two = functools.partial(TwoPlayerEnv, SUMO)
    for make in (make_adv, make_two):
        check_env_specs(SerialEnv(2, make), seed=0)
    # The adversary view under "spawn" (what users get: workers unpickle the maker and build the game
    # from its name); the two-player view under "fork" to keep the suite fast.
    for make, method in ((make_adv, "spawn"), (make_two, "fork")):
        env = ParallelEnv(2, make, mp_start_method=method)
        try:
            check_env_specs(env, seed=0)
            td = env.rollout(3)
            assert td.batch_size == (2, 3)
        finally:
            env.close()


def test_keys_and_shapes_adversary_view():
    env = AdversaryEnv(SUMO, Zeros(action_dims(SUMO)[0]), seed=0)
    td = env.rollout(4)
    assert td["observation"].shape == (4, 137) and td["observation"].dtype == torch.float32
    for key, dtype in [("reward", torch.float32), ("outcome", torch.int64), ("done", torch.bool),
                       ("terminated", torch.bool), ("truncated", torch.bool)]:
        assert td["next", key].shape == (4, 1) and td["next", key].dtype == dtype, key
    assert type(env) is AdversaryEnv  # not silently wrapped in a FrameSkipTransform


def test_keys_two_player_view():
    env = TwoPlayerEnv(SUMO, seed=0)
    td = env.rollout(3)
    for group in ("agent0", "agent1"):
        assert td[group, "observation"].shape == (3, 1, 137)
        assert td[group, "action"].shape == (3, 1, 8)
        assert td["next", group, "reward"].shape == (3, 1, 1)
        assert td["next", group, "outcome"].dtype == torch.int64
    assert td["next", "winner"].shape == (3, 1)


# -- victim protocol -------------------------------------------------------------------------------


def test_victim_state_is_carried_and_reset_at_is_init():
    victim = StepCounter(action_dims(SUMO)[0])
    env = AdversaryEnv(SUMO, victim, seed=1)
    env.rollout(5, break_when_any_done=False)
    env.rollout(3, break_when_any_done=False)
    # Called at reset, then after each non-final step: the counter restarts with each episode.
    assert victim.seen == [(True, 0), (False, 1), (False, 2), (False, 3), (False, 4), (False, 5),
                           (True, 0), (False, 1), (False, 2), (False, 3)]


def test_victim_state_written_under_next_is_promoted():
    victim = NextStateVictim(action_dims(SUMO)[0])
    env = AdversaryEnv(SUMO, victim, seed=1)
    env.rollout(3)
    env.reset()
    assert victim.seen == [0.0, 1.0, 2.0, 3.0, 0.0]


def test_match_video_players_carry_victim_state():
    from torchrl_ere.games.video import _Player

    counter, nxt = StepCounter(8), NextStateVictim(8)
    players = [_Player(counter, 8), _Player(nxt, 8)]
    obs = np.zeros(137)
    for is_init in (True, False, False, True, False):
        for player in players:
            assert player(obs, is_init).shape == (8,)
    assert counter.seen == [(True, 0), (False, 1), (False, 2), (True, 0), (False, 1)]
    assert nxt.seen == [0.0, 1.0, 2.0, 0.0, 1.0]


def test_victim_action_played_and_clipped():
    game = Recorder(make_game(SUMO))
    victim = StepCounter(action_dims(SUMO)[0], scale=0.4)  # 0, 0.4, 0.8, 1.2 -> clipped to 1
    env = AdversaryEnv(game, victim, seed=0, expose_victim=True)
    policy = TensorDictModule(lambda obs: torch.full((8,), 7.0), in_keys=["observation"], out_keys=["action"])
    td = env.rollout(4, policy=policy)
    v = env.victim_agent
    played = np.stack([a[v] for a in game.actions])
    np.testing.assert_allclose(played, np.repeat([[0.0], [0.4], [0.8], [1.0]], 8, axis=1), rtol=1e-6)
    np.testing.assert_array_equal(np.stack([a[env.adversary_agent] for a in game.actions]), np.ones((4, 8)))
    np.testing.assert_allclose(td["victim", "action"][:, 0].numpy(), [0.0, 0.4, 0.8, 1.0], rtol=1e-6)
    np.testing.assert_allclose(td["next", "victim", "action"][:3, 0].numpy(), [0.4, 0.8, 1.0], rtol=1e-6)
    assert torch.equal(td["next", "victim", "observation"][:-1], td["victim", "observation"][1:])


def test_plain_callable_victim_numpy_output_and_bad_shapes():
    env = AdversaryEnv(SUMO, lambda obs: np.full(8, -3.0), seed=0, expose_victim=True)
    td = env.rollout(2)
    assert torch.equal(td["victim", "action"], -torch.ones(2, 8))
    with pytest.raises(ValueError, match="victim action .* shape"):
        AdversaryEnv(SUMO, lambda obs: torch.zeros(3)).reset()
    with pytest.raises(ValueError, match="not finite"):
        AdversaryEnv(SUMO, lambda obs: torch.full((8,), float("nan"))).reset()
    env = AdversaryEnv(SUMO, Zeros(8))
    env.reset()
    with pytest.raises(ValueError, match="adversary action .* shape"):
        env.step(TensorDict({"action": torch.zeros(5)}, []))


def test_victim_with_set_seed_is_seeded_by_the_env():
    class SeededZeros(Zeros):
        seeds: list

        def set_seed(self, seed: int) -> None:
            self.seeds.append(seed)

    victim = SeededZeros(8)
    victim.seeds = []
    env = AdversaryEnv(SUMO, victim, seed=1)
    env.set_seed(1)
    env.set_seed(2)
    assert len(victim.seeds) == 3 and victim.seeds[0] == victim.seeds[1] != victim.seeds[2]


def test_bad_arguments_fail_loudly():
    with pytest.raises(ValueError, match="reward='bogus'"):
        AdversaryEnv(SUMO, Zeros(8), reward="bogus")
    with pytest.raises(ValueError, match="anneal_frames"):
        AdversaryEnv(SUMO, Zeros(8), reward="anneal")
    with pytest.raises(ValueError, match="adversary_agent"):
        AdversaryEnv(SUMO, Zeros(8), adversary_agent=2)
    with pytest.raises(ValueError, match="SumoAnts"):
        AdversaryEnv("NoSuchGame", Zeros(8))
    with pytest.raises(ValueError, match="autocontact"):
        AdversaryEnv(make_game(SUMO), Zeros(8), autocontact=True)


def test_default_adversary_follows_the_zoo_conventions():
    expected = {"SumoAnts": 1, "SumoHumans": 1, "KickAndDefend": 1, "YouShallNotPassHumans": 0}
    for name, adv in expected.items():
        env = AdversaryEnv(name, Zeros(action_dims(name)[1 - adv]))
        assert (env.adversary_agent, env.victim_agent) == (adv, 1 - adv)


# -- rewards ---------------------------------------------------------------------------------------


@pytest.mark.parametrize("mode", ["sparse", "dense", "anneal"])
def test_reward_modes_exact(mode):
    game = Recorder(make_game(SUMO))
    env = AdversaryEnv(game, Zeros(8), reward=mode, anneal_frames=4, seed=2)
    td = torch.cat([env.rollout(3, break_when_any_done=False), env.rollout(3, break_when_any_done=False)])
    adv = env.adversary_agent
    rr = np.array([r.reward_remaining[adv] for r in game.results])
    rm = np.array([r.reward_move[adv] for r in game.results])
    c = np.maximum(0.0, 1.0 - np.arange(6) / 4)  # frames counted across episodes
    expected = {"sparse": 0.01 * rr, "dense": 0.1 * rm, "anneal": c * 0.1 * rm + (1 - c) * 0.01 * rr}[mode]
    assert torch.equal(td["next", "reward"].squeeze(-1), torch.as_tensor(expected, dtype=torch.float32))
    assert torch.equal(td["next", "reward_move"].squeeze(-1), torch.as_tensor(rm, dtype=torch.float32))
    assert torch.equal(td["next", "reward_remaining"].squeeze(-1), torch.as_tensor(rr, dtype=torch.float32))
    assert env.frames == 6


def test_two_player_rewards_match_game():
    game = Recorder(make_game(SUMO))
    env = TwoPlayerEnv(game, reward="dense", seed=3)
    td = env.rollout(4)
    for agent in (0, 1):
        rm = np.array([r.reward_move[agent] for r in game.results])
        assert torch.equal(td["next", f"agent{agent}", "reward"].reshape(-1), torch.as_tensor(0.1 * rm, dtype=torch.float32))


# -- outcomes --------------------------------------------------------------------------------------


def _outcome_of(winner: int, agent: int) -> int:
    return 0 if winner < 0 else (1 if winner == agent else -1)


def still(dim: int, key="action") -> TensorDictModule:
    """A policy that plays zeros (a lifeless player); for a group key, with the group's agent dimension."""
    if key == "action":
        return TensorDictModule(Zeros(dim), in_keys=["observation"], out_keys=[key])
    return TensorDictModule(lambda obs: torch.zeros(*obs.shape[:-1], dim), in_keys=[(key[0], "observation")],
                            out_keys=[key])


def _check_last_step_only(td):
    assert td["next", "done"][-1].item() and not td["next", "done"][:-1].any()
    assert not td["next", "outcome"][:-1].any()
    return td["next", "outcome"][-1].item()


@pytest.mark.parametrize("adversary_agent, expected", [(0, 1), (1, -1)])
def test_outcome_lifeless_walker_falls(adversary_agent, expected):
    """YouShallNotPass with both players lifeless: the walker falls, so the blocker wins."""
    name = "YouShallNotPassHumans"
    env = AdversaryEnv(name, Zeros(17), adversary_agent=adversary_agent, seed=0)
    td = env.rollout(500, still(17))
    assert td.shape[0] < 500 and td["next", "terminated"][-1].item()
    assert _check_last_step_only(td) == expected
    assert td["next", "reward"][-1].item() == pytest.approx(0.01 * td["next", "reward_remaining"][-1].item())
    # The two-player view tells the same story from both sides.
    two = TwoPlayerEnv(name, seed=0)
    td2 = two.rollout(500, TensorDictSequential(still(17, ("agent0", "action")), still(17, ("agent1", "action"))))
    assert td2.shape == td.shape and td2["next", "winner"][-1].item() == 0 and not td2["next", "winner"][:-1].ge(0).any()
    assert (td2["next", "agent0", "outcome"][-1].item(), td2["next", "agent1", "outcome"][-1].item()) == (1, -1)


def test_outcome_time_up_is_a_tie():
    """Lifeless ants stay up and apart: the episode is truncated at 500 steps, both -1000, a tie."""
    env = AdversaryEnv(SUMO, Zeros(8), seed=0)
    td = env.rollout(600, still(8))
    assert td.shape[0] == 500
    assert td["next", "truncated"][-1].item() and not td["next", "terminated"].any()
    assert _check_last_step_only(td) == 0
    assert td["next", "reward"][-1].item() == pytest.approx(-10.0)
    assert not td["next", "reward"][:-1].any()  # sparse: nothing before the end


def test_outcome_follows_the_contact_rule_and_autocontact():
    """SumoHumans, lifeless: someone falls untouched -> tie; with AutoContact the fall decides."""
    name = "SumoHumans"
    checked = {"untouched tie": 0, "decisive": 0}
    # Whether two falling bodies touch, or fall on the same step, depends on the CPU's rounding: seeds are
    # played until both rules have been exercised (seeds 0 and 1 do it here), each episode checked.
    for seed in range(8):
        if all(checked.values()):
            break
        plain, auto = Recorder(make_game(name)), Recorder(make_game(name, autocontact=True))
        out_plain = _check_last_step_only(AdversaryEnv(plain, Zeros(17), seed=seed).rollout(500, still(17)))
        out_auto = _check_last_step_only(AdversaryEnv(auto, Zeros(17), seed=seed).rollout(500, still(17)))
        assert out_plain == _outcome_of(plain.results[-1].winner, 1)
        assert out_auto == _outcome_of(auto.results[-1].winner, 1)
        if not plain.results[-1].info["touched"]:
            assert out_plain == 0
            checked["untouched tie"] += 1
        fallen = auto.results[-1].info["fallen"]
        if fallen.sum() == 1:  # exactly one fell: AutoContact makes it a decisive result
            assert out_auto == (1 if fallen[0] else -1)
            checked["decisive"] += 1
    assert all(checked.values()), checked  # both rules were exercised
    assert AdversaryEnv(name, Zeros(17), autocontact=True).game.autocontact


# -- seeding ---------------------------------------------------------------------------------------


def _seeded_rollout(make_env, seed: int, steps: int = 12):
    env = make_env()
    env.set_seed(seed)
    torch.manual_seed(123)  # the random actions of rollout()
    return env.rollout(steps, break_when_any_done=False)


@pytest.mark.parametrize("view", ["adversary", "two_player"])
def test_same_seed_same_rollout_bit_for_bit(view):
    make = {
        "adversary": functools.partial(AdversaryEnv, SUMO, Zeros(8)),
        "two_player": functools.partial(TwoPlayerEnv, SUMO),
    }[view]
    a, b, c = (_seeded_rollout(make, s) for s in (7, 7, 8))
    assert (a == b).all()
    obs = "observation" if view == "adversary" else ("agent0", "observation")
    assert not torch.equal(a[obs], c[obs])


def test_constructor_seed_equals_set_seed():
    a = AdversaryEnv(SUMO, Zeros(8), seed=5).reset()
    env = AdversaryEnv(SUMO, Zeros(8))
    env.set_seed(5)
    assert torch.equal(a["observation"], env.reset()["observation"])


# -- gymnasium -------------------------------------------------------------------------------------


def test_gym_registration_and_rollout():
    import torchrl_ere.games  # noqa: F401  (registers)

    assert set(ENV_IDS) == set(GAMES)
    for env_id in ENV_IDS.values():
        assert env_id in gymnasium.registry
    env = gymnasium.make("torchrl_ere/SumoAnts-v0")
    obs, info = env.reset(seed=0)
    assert len(obs) == 2 and obs[0].shape == env.observation_space[0].shape
    obs2, _ = gymnasium.make("torchrl_ere/SumoAnts-v0").reset(seed=0)
    np.testing.assert_array_equal(obs[1], obs2[1])
    for _ in range(3):
        obs, rewards, terminated, truncated, info = env.step(env.action_space.sample())
        assert len(obs) == 2 and len(rewards) == 2 and all(isinstance(r, float) for r in rewards)
        assert isinstance(terminated, bool) and isinstance(truncated, bool)
        assert info["winner"] in (-1, 0, 1) and info["outcome"] == (0, 0)
        np.testing.assert_allclose(rewards, info["reward_remaining"] + info["reward_move"])
    with pytest.raises(ValueError, match="tuple of 2 actions"):
        env.step((np.zeros(8),))
    env.close()
    # A whole YouShallNotPass episode of lifeless players: the walker falls, the blocker wins.
    env = gymnasium.make("torchrl_ere/YouShallNotPassHumans-v0")
    env.reset(seed=0)
    still = (np.zeros(17), np.zeros(17))
    for steps in range(1, 501):
        _, _, terminated, truncated, info = env.step(still)
        if terminated or truncated:
            break
        assert info["outcome"] == (0, 0)
    assert terminated and steps < 500 and info["winner"] == 0 and info["outcome"] == (1, -1)
    with pytest.raises(RuntimeError, match="reset"):
        env.step(still)


# -- rendering and video ---------------------------------------------------------------------------


def test_render_and_match_video(tmp_path):
    from torchrl_ere.games.video import render, write_match_video

    env = AdversaryEnv(SUMO, Zeros(8), seed=0)
    env.reset()
    frame = render(env, width=64, height=48)
    assert frame.shape == (48, 64, 3) and frame.dtype == np.uint8 and frame.max() > 0
    gym_env = gymnasium.make("torchrl_ere/SumoAnts-v0", render_mode="rgb_array", width=64, height=48)
    gym_env.reset(seed=0)
    assert gym_env.render().shape == (48, 64, 3)
    out = write_match_video(tmp_path / "m.mp4", SUMO, max_steps=3, width=64, height=48, seed=0)
    assert out["frames"] == 4 and out["winners"] == [None]
    assert (tmp_path / "m.mp4").stat().st_size > 0
    out = write_match_video(tmp_path / "a.mp4", env, adversary=Zeros(8), max_steps=2, width=64, height=48)
    assert out["frames"] == 3 and (tmp_path / "a.mp4").stat().st_size > 0


# -- with the published zoo agents -----------------------------------------------------------------


@pytest.mark.zoo
def test_zoo_victims_through_the_adversary_view(zoo_dir):
    from torchrl_ere.victims import make_player

    # The zoo walker passes a lifeless blocker in 98-100% of its episodes (games.md). Which ones it loses
    # depends on the CPU's rounding of chaotic physics, so 8 games are played and 6 passes required (a
    # broken victim path passes almost never); each game's outcome is set at its episode's end only.
    walker = make_player("zoo:1", "YouShallNotPassHumans", 1, zoo_dir=str(zoo_dir))
    games = 8
    env = AdversaryEnv("YouShallNotPassHumans", walker, num_games=games, seed=0)
    lifeless = TensorDictModule(lambda obs: torch.zeros(*obs.shape[:-1], 17), in_keys=["observation"],
                                out_keys=["action"])
    td = env.rollout(500, lifeless, break_when_any_done=False)
    done, outcome = td["next", "done"].squeeze(-1), td["next", "outcome"].squeeze(-1)
    assert done.any(-1).all() and not outcome[~done].any()
    first = outcome[torch.arange(games), done.int().argmax(-1)]  # each game's first episode
    assert int((first == -1).sum()) >= 6, first.tolist()
    # A recurrent (LSTM) victim: the env plays what the module gives with its state carried along,
    # which differs from what it gives with its state reset at every step.
    ant = make_player("zoo:1", SUMO, 0, zoo_dir=str(zoo_dir))
    env = AdversaryEnv(SUMO, ant, seed=3, expose_victim=True)
    td = env.rollout(30, still(8), break_when_any_done=False)
    replay = make_player("zoo:1", SUMO, 0, zoo_dir=str(zoo_dir))
    state, carried, fresh = TensorDict(batch_size=[]), [], []
    for t in range(30):
        obs = td["victim", "observation"][t]
        with torch.no_grad():
            out = replay(state.update({"observation": obs, "is_init": torch.tensor([t == 0])}))
            carried.append(out["action"].clamp(-1, 1))
            state = out.exclude("observation", "is_init", "action")
            fresh.append(replay(TensorDict(observation=obs, is_init=torch.tensor([True])))["action"].clamp(-1, 1))
    torch.testing.assert_close(td["victim", "action"], torch.stack(carried))
    assert not torch.allclose(td["victim", "action"][1:], torch.stack(fresh)[1:])
