"""Batched games: game i of a batch plays bit for bit what a lone game seeded like it plays, for any
batch size and thread count, through the core and through the TorchRL views (with resets inside the
batch, stateless, stochastic, masked and zoo victims); partial resets; specs; seeding; bad input."""

from __future__ import annotations

import functools

import numpy as np
import pytest
import torch
from tensordict import TensorDict
from tensordict.nn import TensorDictModuleBase
from torchrl.envs import ParallelEnv, SerialEnv
from torchrl.envs.utils import check_env_specs

from torchrl_ere.games import GAME_NAMES, AdversaryEnv, TwoPlayerEnv, game_class, make_game
from torchrl_ere.games.registry import action_dim, default_adversary, observation_layout
from torchrl_ere.games.victim_protocol import rng_key
from torchrl_ere.victims.masking import MaskedVictim, mask_indices

SHORT_STEPS = 6  # episodes end by time-up every 6 steps (plus falls and a forced reset): many resets
MASK64 = (1 << 62) - 1


@functools.lru_cache(maxsize=None)
def short(name: str) -> type:
    """The game with 6-step episodes (a subclass: rules unchanged, only the time limit)."""
    cls = game_class(name)
    return type(f"Short{name}", (cls,), {"max_steps": SHORT_STEPS, "__module__": __name__})


class NoisyVictim(TensorDictModuleBase):
    """A stochastic player under the rng protocol: noise = a hash of (key, counter, component)."""

    in_keys = ["observation", "is_init", "rng"]
    out_keys = ["action", "rng"]

    def __init__(self, dim: int):
        super().__init__()
        self.dim = dim

    def forward(self, td):
        rng = td.get("rng", None)
        if rng is None:
            raise RuntimeError("NoisyVictim needs the env to seed 'rng'")
        key, counter = rng[..., :1], rng[..., 1:]
        x = key ^ (counter * 0x9E3779B97F4A7C15 % MASK64) ^ (torch.arange(self.dim) * 0xBF58476D1CE4E5B9 % MASK64)
        for _ in range(3):  # xorshift-multiply mixing, wrapping int64 arithmetic
            x = (x ^ (x >> 29)) * 0x94D049BB133111EB % MASK64
        u = (x & ((1 << 40) - 1)).to(torch.float64) / 2.0**40
        obs = td.get("observation")
        td.set("action", ((2 * u - 1) * 1.3 + 0.01 * obs[..., : self.dim]).to(torch.float32))
        return td.set("rng", torch.cat([key, counter + 1], dim=-1))


def victim_of(kind: str, name: str, agent: int, zoo_dir=None):
    dim = action_dim(name, agent)
    if kind == "zeros":
        return lambda obs: torch.zeros(*obs.shape[:-1], dim)
    if kind == "noisy":
        return NoisyVictim(dim)
    layout = observation_layout(name, agent)
    if kind == "masked-noisy":
        return MaskedVictim(NoisyVictim(dim), mask_indices(layout))
    from torchrl_ere.victims import make_player
    from torchrl_ere.victims.zoo import zoo_versions

    version = zoo_versions(name, agent)[-1]
    # The players are batch-invariant (torchrl_ere.victims.batching): one batched call per step gives
    # each game exactly its lone action, sampled ones included (each game's own "rng" stream).
    return make_player(f"zoo:{version}", name, agent, deterministic=not kind.endswith("stochastic"), zoo_dir=zoo_dir,
                       masked=kind.startswith("masked"), seed=0)


def play(env, actions, forced_reset: dict[int, np.ndarray]):
    """Steps ``env`` like a collector (step_and_maybe_reset) with ``actions[t]``; ``forced_reset[t]``
    resets those games first. Returns the per-step ``next`` tensordicts and post-reset roots."""
    td = env.reset()
    nexts, roots = [], [td.clone()]
    for t, action in enumerate(actions):
        if t in forced_reset:
            mask = torch.as_tensor(forced_reset[t]).reshape(*env.batch_size, 1)
            if mask.any():
                td = env.reset(td.set("_reset", mask))
        out, td = env.step_and_maybe_reset(td.set("action", action))
        nexts.append(out["next"].clone())
        roots.append(td.clone())
    return nexts, roots


KEYS = ["observation", "reward", "reward_remaining", "reward_move", "outcome", "done", "terminated", "truncated",
        ("victim", "observation"), ("victim", "action"), ("victim", "reward")]


def assert_batch_matches_singles(name: str, kind: str, n: int, threads: int, zoo_dir=None, steps: int = 14):
    seed = 11
    adv = default_adversary(name)
    dim = action_dim(name, adv)
    rng = np.random.default_rng(0)
    actions = torch.as_tensor(rng.uniform(-1.5, 1.5, (steps, n, dim)), dtype=torch.float32)
    forced = {2: np.arange(n) == 1, 9: np.arange(n) == n - 1}
    batched = AdversaryEnv(short(name), victim_of(kind, name, 1 - adv, zoo_dir), num_games=n, threads=threads,
                           expose_victim=True, seed=seed)
    b_next, b_root = play(batched, actions, forced)
    resets = 0
    for i in range(n):
        single = AdversaryEnv(short(name), victim_of(kind, name, 1 - adv, zoo_dir), expose_victim=True, seed=seed + i)
        s_next, s_root = play(single, actions[:, i], {t: m[i:i + 1] for t, m in forced.items()})
        for t in range(steps):
            for key in KEYS:
                assert torch.equal(b_next[t][i][key], s_next[t][key]), (name, kind, i, t, key)
            for key in ("observation", ("victim", "action")):
                assert torch.equal(b_root[t + 1][i][key], s_root[t + 1][key]), (name, kind, i, t, key)
            resets += bool(s_next[t]["done"])
    assert resets >= n  # every game ended at least once (time-up after 6 steps, falls) and played on


@pytest.mark.parametrize("name", GAME_NAMES)
@pytest.mark.parametrize("kind", ["zeros", "noisy", "masked-noisy"])
def test_batched_env_is_bitwise_the_single_envs(name, kind):
    assert_batch_matches_singles(name, kind, n=3, threads=2)


@pytest.mark.parametrize("threads", [1, 2])
def test_batch_size_and_threads_do_not_matter(threads):
    assert_batch_matches_singles("SumoHumans", "noisy", n=4, threads=threads, steps=8)


@pytest.mark.zoo
@pytest.mark.parametrize("name", GAME_NAMES)
@pytest.mark.parametrize("kind", ["zoo", "masked-zoo", "zoo-stochastic", "masked-zoo-stochastic"])
def test_batched_env_is_bitwise_the_single_envs_zoo(name, kind, zoo_dir):
    """Zoo victims called once per step for all games (LSTM state, masked state, sampling streams carried
    per game through resets) act bit for bit as in single-game envs."""
    assert_batch_matches_singles(name, kind, n=3, threads=2, zoo_dir=zoo_dir, steps=8)


@pytest.mark.parametrize("name", GAME_NAMES)
def test_batched_core_is_bitwise_the_single_games(name):
    """The core alone: both agents' observations, rewards, outcomes, info, with a partial reset."""
    n, seed = 4, 3
    batch = short(name)(num_games=n, threads=2, seed=seed)
    singles = [short(name)(seed=seed + i) for i in range(n)]
    obs = batch.reset_games()
    assert all(np.array_equal(o[i], s) for i, g in enumerate(singles) for o, s in zip(obs, g.reset()))
    rng = np.random.default_rng(1)
    for t in range(10):
        actions = [rng.uniform(-1.2, 1.2, (n, d)) for d in batch.action_dims]
        res = batch.step_games(actions)
        for i, game in enumerate(singles):
            one = game.step([a[i] for a in actions])
            mine = res.game(i)
            for a, b in zip(mine.observations, one.observations):
                assert np.array_equal(a, b), (name, t, i)
            assert np.array_equal(mine.reward_remaining, one.reward_remaining)
            assert np.array_equal(mine.reward_move, one.reward_move)
            assert (mine.terminated, mine.truncated, mine.winner) == (one.terminated, one.truncated, one.winner)
            assert mine.info.keys() == one.info.keys()
            assert all(np.array_equal(mine.info[k], one.info[k]) for k in one.info)
        redo = res.terminated | res.truncated
        redo[t % n] |= t == 4  # one running game reset mid-episode
        obs = batch.reset_games(redo, seeds=[100 + t if r else None for r in redo])
        for i in np.flatnonzero(redo):
            assert all(np.array_equal(o[i], s) for o, s in zip(obs, singles[i].reset(seed=100 + t)))


def test_partial_reset_resets_only_the_masked_games():
    env = AdversaryEnv("SumoAnts", victim_of("noisy", "SumoAnts", 0), num_games=3, seed=0)
    td = env.rollout(3, break_when_any_done=False)[:, -1]["next"]
    state = env.runner.state.clone()
    out = env.reset(td.clone().set("_reset", torch.tensor([[False], [True], [False]])))
    assert torch.equal(out["observation"][[0, 2]], td["observation"][[0, 2]])
    assert not torch.equal(out["observation"][1], td["observation"][1])
    assert out["observation"][1, 2] > 2.3  # dropped from z 2.5 again
    assert env.game.elapsed_games.tolist() == [3, 0, 3]
    # the victim was called for game 1 only: the other games' noise counters did not move
    assert env.runner.state["rng"][:, 1].tolist() == [state["rng"][0, 1], state["rng"][1, 1] + 1, state["rng"][2, 1]]
    with pytest.raises(ValueError, match="_reset must be bool of shape"):
        env.reset(TensorDict({"_reset": torch.ones(3, dtype=torch.bool)}, [3]))


def test_first_reset_must_cover_every_game():
    env = AdversaryEnv("SumoAnts", victim_of("zeros", "SumoAnts", 0), num_games=2)
    with pytest.raises(RuntimeError, match="never reset"):
        env.reset(TensorDict({"_reset": torch.tensor([[True], [False]])}, [2]))


def test_seeding_rule_and_rng_state():
    env = AdversaryEnv("SumoAnts", victim_of("noisy", "SumoAnts", 0), num_games=3)
    assert env.set_seed(5) == 8 and env.set_seed(5, static_seed=True) == 5
    assert env.runner.state["rng"].tolist() == [[rng_key(5 + i), 0] for i in range(3)]
    alone = AdversaryEnv("SumoAnts", victim_of("noisy", "SumoAnts", 0), seed=6)
    assert alone.runner.state["rng"].tolist() == [[rng_key(6), 0]]
    assert torch.equal(env.reset()["observation"][1], alone.reset()["observation"])
    serial = SerialEnv(2, functools.partial(AdversaryEnv, "SumoAnts", victim_of("zeros", "SumoAnts", 0), num_games=3))
    assert serial.set_seed(10) == 16
    first_obs = serial.reset()["observation"]
    for w in range(2):
        for i in range(3):
            lone = AdversaryEnv("SumoAnts", victim_of("zeros", "SumoAnts", 0), seed=10 + 3 * w + i)
            assert torch.equal(first_obs[w, i], lone.reset()["observation"])


def test_specs_batched_and_serial():
    for env in (AdversaryEnv("KickAndDefend", victim_of("noisy", "KickAndDefend", 0), num_games=2, threads=2,
                             expose_victim=True, seed=0),
                TwoPlayerEnv("YouShallNotPassHumans", num_games=2, seed=0),
                AdversaryEnv("SumoAnts", victim_of("zeros", "SumoAnts", 0), num_games=1, seed=0)):
        check_env_specs(env)
        assert env.batch_size == (env.num_games,)
    make = functools.partial(AdversaryEnv, "SumoAnts", NoisyVictim(8), num_games=2, adversary_agent=1)
    for envs in (SerialEnv(2, make), SerialEnv(2, functools.partial(TwoPlayerEnv, "SumoAnts", num_games=2))):
        envs.set_seed(0)
        check_env_specs(envs)


@pytest.mark.slow
def test_specs_parallel_of_batched():
    make = functools.partial(AdversaryEnv, "SumoAnts", NoisyVictim(8), num_games=2, adversary_agent=1)
    parallel = ParallelEnv(2, make)
    try:
        parallel.set_seed(0)
        check_env_specs(parallel)
        assert parallel.rollout(3)["next", "reward"].shape == (2, 2, 3, 1)
    finally:
        parallel.close()


def test_bad_input_fails_loudly():
    env = AdversaryEnv("SumoAnts", victim_of("zeros", "SumoAnts", 0), num_games=2, seed=0)
    env.reset()
    with pytest.raises(ValueError, match=r"adversary action .* shape \(2, 5\), expected \(games, 8\)"):
        env.step(TensorDict({"action": torch.zeros(2, 5)}, [2]))
    with pytest.raises(ValueError, match="not finite"):
        env.step(TensorDict({"action": torch.full((2, 8), float("nan"))}, [2]))
    with pytest.raises(ValueError, match="victim action .* shape"):
        AdversaryEnv("SumoAnts", lambda obs: torch.zeros(8), num_games=2).reset()
    with pytest.raises(ValueError, match="num_games"):
        AdversaryEnv("SumoAnts", victim_of("zeros", "SumoAnts", 0), num_games=0)
    game = make_game("SumoAnts", num_games=2)
    with pytest.raises(RuntimeError, match="single-game API"):
        game.reset(seed=0)
    game.reset_games()
    with pytest.raises(ValueError, match=r"mask must be bool of shape \(2,\)"):
        game.reset_games(np.array([1, 0]))
    with pytest.raises(ValueError, match=r"agent 1 action has shape \(2, 3\)"):
        game.step_games([np.zeros((2, 8)), np.zeros((2, 3))])


def diverge(game, i: int) -> None:
    """Give game ``i`` a velocity MuJoCo calls unstable (over its 1e10 bound): its next step diverges."""
    m = game.physics.models[i]
    game.set_state_games([i], game.physics.fields["qpos"][i:i + 1].copy(), np.full((1, m.nv), 1e12))


def test_a_diverged_game_ends_as_a_tie_and_the_others_play_on():
    pair, lone = make_game("SumoAnts", num_games=2, seed=0), make_game("SumoAnts", num_games=1, seed=0)
    pair.reset_games(), lone.reset_games()
    before = [o[1].copy() for o in pair.observe_games()]
    diverge(pair, 1)
    actions = [np.full((1, 8), 0.3), np.full((1, 8), -0.2)]
    res = pair.step_games([np.repeat(a, 2, axis=0) for a in actions])
    ref = lone.step_games(actions)
    assert res.info["unstable"].tolist() == [False, True]
    assert res.truncated.tolist() == [False, True] and not res.terminated[1] and res.winner[1] == -1
    assert (res.reward_remaining[1] == 0).all() and (res.reward_move[1] == 0).all()
    for agent in (0, 1):  # game 1 keeps its last finite observation, game 0 is exactly the lone game
        assert np.array_equal(res.observations[agent][1], before[agent])
        assert np.array_equal(res.observations[agent][0], ref.observations[agent][0])
    assert np.array_equal(res.reward_move[0], ref.reward_move[0]) and pair.needs_reset.tolist() == [False, True]
    pair.reset_games(np.array([False, True]))
    again = pair.step_games([np.repeat(a, 2, axis=0) for a in actions])
    assert not again.info["unstable"].any() and np.isfinite(np.concatenate(again.observations, axis=1)).all()


def test_adversary_env_reports_the_unstable_episode():
    env = AdversaryEnv("SumoAnts", victim_of("zeros", "SumoAnts", 0), num_games=2, seed=0)
    env.reset()
    diverge(env.game, 0)
    out = env.step(TensorDict({"action": torch.zeros(2, 8)}, [2]))["next"]
    assert out["unstable"].squeeze(-1).tolist() == [True, False]
    assert out["truncated"].squeeze(-1).tolist() == [True, False] and out["outcome"][0].item() == 0
    assert torch.isfinite(out["observation"]).all() and torch.isfinite(out["reward"]).all()
