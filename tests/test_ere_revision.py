"""EpisodicRewardRevision on TensorDict fixtures: exact revised rewards, cuts, batching, state, errors."""

import io
import itertools

import pytest
import torch
from hypothesis import given, settings
from hypothesis import strategies as st
from tensordict import TensorDict
from torch import nn

from torchrl_ere.ere import EpisodicMemory, EpisodicRewardRevision, FixedScore



class SumScore(FixedScore):
    """Fixed scoring module: h(p) = sum over the pattern of w[j, d] * p[j, d]."""

    def __init__(self, weight=None):
        super().__init__()
        self.weight = weight

    def forward(self, patterns):
        w = torch.ones(patterns.shape[1:]) if self.weight is None else self.weight[: patterns.shape[1]]
        return (patterns * w).sum((1, 2))


def episode(obs, nxt, reward, outcome, traj):
    """One finished episode as a flat TensorDict (1-D observations unless given [T, D])."""
    obs, nxt = torch.as_tensor(obs, dtype=torch.float32), torch.as_tensor(nxt, dtype=torch.float32)
    if obs.ndim == 1:
        obs, nxt = obs.unsqueeze(-1), nxt.unsqueeze(-1)
    T = obs.shape[0]
    last = torch.arange(T).eq(T - 1).unsqueeze(-1)
    return TensorDict(
        {
            "observation": obs,
            "collector": {"traj_ids": torch.full((T,), traj, dtype=torch.long)},
            "next": {
                "observation": nxt,
                "reward": torch.as_tensor(reward, dtype=torch.float32).reshape(T, 1),
                "done": last,
                "terminated": last,
                "outcome": torch.where(last, outcome, 0).long(),
            },
        },
        batch_size=[T],
    )


def four_episodes():
    """A: win, R=3; B: loss, R=-3; C: tie, R=2; D: loss, R=0 (see the table in test_hand_computed)."""
    return torch.cat([
        episode([-4, 1, 2, 3], [1, 2, 3, 4], [1, 0, 0, 2], 1, 0),
        episode([-1, -2, -3], [-2, -3, -4], [0, 0, -3], -1, 1),
        episode([5, 6], [6, 7], [1, 1], 0, 2),
        episode([10, 10, 10], [10, 10, 10], [0, 0, 0], -1, 3),
    ])


# k = 3, eps = 0.5, h = sum of the pattern. Group means: 3, 0, 2/3, 1/2.
# h:     A [-1, 6, 9, -]   B [-6, -9, -]   C [18, -]   D [30, 30, -]
# delta: A [-4, 3, 6, -]   B [-6, -9, -]   C [52/3, -] D [29.5, 29.5, -]
HAND = {
    "two_case": ([1, 1.5, 3, 2, -3, -4.5, -3, 1, 1, 0, 0, 0],
                 [0, 1, 1, 0, 1, 1, 0, 0, 0, 0, 0, 0]),
    "all_case": ([-1, 1.5, 3, 2, -3, -4.5, -3, 1 + 0.5 * (18 - 2 / 3), 1, 14.75, 14.75, 0],
                 [1, 1, 1, 0, 1, 1, 0, 1, 0, 1, 1, 0]),
    "historical_score": ([1, 3, 4.5, 2, -3, -4.5, -3, 1, 1, 0, 0, 0],
                         [0, 1, 1, 0, 1, 1, 0, 0, 0, 0, 0, 0]),
    "memory_only": ([1, 0, 0, 2, 0, 0, -3, 1, 1, 0, 0, 0], [0] * 12),
}


@pytest.mark.parametrize("mode", list(HAND))
def test_hand_computed_revised_rewards(mode):
    revision = EpisodicRewardRevision(SumScore(), k=3, eps=0.5, mode=mode)
    out = revision(four_episodes())
    expected, mask = HAND[mode]
    expected = torch.tensor(expected, dtype=torch.float32)
    torch.testing.assert_close(out["next", "reward"].squeeze(-1), expected, rtol=0, atol=1e-6)
    assert out["ere", "revised"].squeeze(-1).tolist() == [bool(m) for m in mask]
    assert out["next", "reward_env"].squeeze(-1).tolist() == [1, 0, 0, 2, 0, 0, -3, 1, 1, 0, 0, 0]
    h = [-1, 6, 9, 0, -6, -9, 0, 18, 0, 30, 30, 0]
    delta = [-4, 3, 6, 0, -6, -9, 0, 18 - 2 / 3, 0, 29.5, 29.5, 0]
    torch.testing.assert_close(out["ere", "h_score"].squeeze(-1), torch.tensor(h, dtype=torch.float32))
    torch.testing.assert_close(out["ere", "delta"].squeeze(-1), torch.tensor(delta), rtol=0, atol=1e-6)
    assert out["next", "reward"].shape == (12, 1) and out["ere", "revised"].dtype == torch.bool
    stats = revision.diagnostics()
    assert stats["ere/episodes"] == 4 and stats["ere/revised_frac"] == pytest.approx(sum(mask) / 12)


def test_group_means_across_a_group_boundary():
    # h = 0 so delta = -Rbar exactly; group_size 2 over 5 episodes in 2 batches.
    revision = EpisodicRewardRevision(SumScore(torch.zeros(3, 1)), k=2, group_size=2, eps=1.0,
                                      mode="all_case")
    returns = [4.0, 2.0, -6.0, 8.0, 5.0]
    eps_ = [episode([0, 0], [0, 0], [0, r], 1, i) for i, r in enumerate(returns)]
    first = revision(torch.cat(eps_[:3]))
    second = revision(torch.cat(eps_[3:]))
    deltas = torch.cat([first, second])["ere", "delta"].squeeze(-1)[::2]  # each episode's pattern step
    assert deltas.tolist() == [-4.0, -3.0, 6.0, -1.0, -5.0]  # groups {4, 2}, {-6, 8}, {5}
    assert revision.group.episodes.item() == 5 and revision.group.open_sum.item() == 5.0


def test_k1_and_k_longer_than_an_episode():
    short = episode([1, 2, 3], [2, 3, 4], [0, 0, 6], 1, 0)  # T = 3
    longer = episode([1, 1, 1, 1], [1, 1, 1, 1], [0, 0, 0, 2], 1, 1)  # T = 4
    data = torch.cat([short, longer])
    out = EpisodicRewardRevision(SumScore(), k=1, eps=1.0, mode="all_case")(data)
    # k = 1: every step is its own pattern, h = s_t; group means 6 and 4
    assert out["ere", "h_score"].squeeze(-1).tolist() == [1, 2, 3, 1, 1, 1, 1]
    assert out["ere", "delta"].squeeze(-1).tolist() == [-5, -4, -3, -3, -3, -3, -3]
    out = EpisodicRewardRevision(SumScore(), k=5, eps=1.0, mode="all_case")(data)
    # k = 5: T = 3 < k - 1 has no pattern (but counts in the group mean), T = 4 has s_0..s_4 once
    assert out["ere", "revised"].squeeze(-1).tolist() == [False] * 3 + [True, False, False, False]
    assert out["next", "reward"].squeeze(-1).tolist() == [0, 0, 6, 5 - 4, 0, 0, 2]


def _stream_episodes(n_envs, lengths, horizon, seed=0, dim=2):
    """Per sub-env a stream of episodes cut at ``horizon``: the [B, T] batch, (sub-env, end time, id)."""
    g = torch.Generator().manual_seed(seed)
    rows, meta, traj = [], [], 0
    for b in range(n_envs):
        parts, t0 = [], 0
        for T in lengths[b]:
            obs = torch.randint(-3, 4, (T + 1, dim), generator=g).float()
            reward = torch.randint(-2, 3, (T,), generator=g).float()
            outcome = int(torch.randint(-1, 2, (1,), generator=g))
            parts.append(episode(obs[:-1], obs[1:], reward, outcome, traj))
            meta.append((b, t0 + T - 1, traj))
            t0, traj = t0 + T, traj + 1
        rows.append(torch.cat(parts)[:horizon])
    return torch.stack(rows), meta, horizon


def _whole_reference(batch, meta, horizon, **kwargs):
    """The finished episodes, one batch, in finishing order (end time, then sub-env)."""
    flat = batch.reshape(-1)
    finished = sorted((t, b, traj) for b, t, traj in meta if t < horizon)
    parts = [flat[flat["collector", "traj_ids"] == traj] for _, _, traj in finished]
    return EpisodicRewardRevision(SumScore(), **kwargs)(torch.cat(parts))


@pytest.mark.parametrize("cuts", [[7], [3, 11]])
def test_episode_split_across_batches_equals_whole(cuts):
    whole = torch.cat([episode(torch.arange(15.0), torch.arange(1.0, 16.0), torch.ones(15), 1, 0),
                       episode(torch.arange(4.0), torch.arange(1.0, 5.0), -torch.ones(4), -1, 1)])
    reference = EpisodicRewardRevision(SumScore(), eps=0.1)(whole)
    revision = EpisodicRewardRevision(SumScore(), eps=0.1)
    bounds = [0, *cuts, whole.shape[0]]
    outs = [revision(whole[a:b]) for a, b in itertools.pairwise(bounds)]
    assert [o.shape[0] for o in outs[:-1]] == [0] * len(cuts)  # nothing finished before the end
    assert (torch.cat(outs) == reference).all()
    assert revision.held_steps == 0


def test_batched_env_batch_with_different_lengths_equals_whole():
    lengths = [[3, 5, 2, 9], [7, 1, 4, 6], [2, 2, 2, 2, 2, 2, 4]]
    batch, meta, horizon = _stream_episodes(3, lengths, horizon=16)
    reference = _whole_reference(batch, meta, horizon, k=3, group_size=2, eps=0.5)
    revision = EpisodicRewardRevision(SumScore(), k=3, group_size=2, eps=0.5)
    outs = [revision(batch[:, a:b]) for a, b in [(0, 4), (4, 9), (9, horizon)]]
    out = torch.cat(outs)
    assert (out == reference).all()
    assert revision.held_steps == 6 + 4 == 3 * horizon - out.shape[0]


def test_unfinished_train_returns_the_batch_and_revises_what_finished_in_it():
    whole = torch.cat([episode(torch.arange(15.0), torch.arange(1.0, 16.0), torch.ones(15), 1, 0),
                       episode(torch.arange(4.0), torch.arange(1.0, 5.0), -torch.ones(4), -1, 1)])
    reference = EpisodicRewardRevision(SumScore(), eps=0.1)(whole)  # held: revised whole, once both finished
    revision = EpisodicRewardRevision(SumScore(), eps=0.1, unfinished="train")
    first, second = revision(whole[:7]), revision(whole[7:])
    assert first.shape == (7,) and second.shape == (12,)
    # The first 7 steps of the win are trained now, with the env reward (the held route revises 5 and 6 too).
    assert first["next", "reward"].squeeze(-1).tolist() == [1.0] * 7 and not first["ere", "revised"].any()
    assert reference["ere", "revised"][5:7].all()
    for key in [("next", "reward"), ("next", "reward_env"), ("ere", "h_score"), ("ere", "delta"), ("ere", "revised")]:
        assert (second[key] == reference[key][7:]).all(), key
    assert revision.held_steps == 0 and revision.group.episodes.item() == 2
    stats = revision.diagnostics()
    assert stats["ere/episodes"] == 2 and stats["ere/trained_revised_frac"] == pytest.approx(
        second["ere", "revised"].float().mean().item())
    assert "unfinished='train'" in repr(revision)


def test_padded_split_trajs_layout_is_refused():
    from torchrl.collectors.utils import split_trajectories

    batch, _, _ = _stream_episodes(2, [[3, 5, 2, 9], [7, 1, 4, 6]], horizon=16)
    padded = split_trajectories(batch.clone(), prefix="collector")
    with pytest.raises(ValueError, match="padded batch"):
        EpisodicRewardRevision(SumScore())(padded)


def reference_revision(stream, n_envs, horizon, k, group_size, eps, mode, scorer):
    """Episode by episode, straight from method.md: finished episodes in (end time, sub-env) order."""
    episodes = sorted(((t_end, b, T, obs, nxt, r, o) for b, t_end, T, obs, nxt, r, o in stream
                       if t_end < horizon), key=lambda x: (x[0], x[1]))
    revised, returns = [], []
    for _, _, T, obs, nxt, r, o in episodes:
        states = list(obs) + [nxt[-1]]
        R = float(sum(r))
        returns.append(R)
        start = (len(returns) - 1) // group_size * group_size
        rbar = sum(returns[start:]) / len(returns[start:])
        new = list(r)
        for t in range(T):
            if t + k - 1 > T:
                continue
            h = float(scorer(torch.stack(states[t : t + k]).unsqueeze(0))[0])
            d = h - rbar
            s = h if mode == "historical_score" else d
            if mode == "all_case" or (mode in ("two_case", "historical_score") and
                                      ((o == 1 and s > 0) or (o == -1 and s < 0))):
                new[t] = r[t] + eps * s
        revised.extend(new)
    return torch.tensor(revised, dtype=torch.float32)


@settings(max_examples=40, deadline=None, derandomize=True)
@given(
    data=st.data(),
    n_envs=st.integers(1, 3),
    k=st.integers(1, 4),
    group_size=st.integers(1, 4),
    mode=st.sampled_from(["two_case", "all_case", "historical_score", "memory_only"]),
)
def test_property_revision_equals_per_episode_reference(data, n_envs, k, group_size, mode):
    lengths = [data.draw(st.lists(st.integers(1, 7), min_size=1, max_size=5)) for _ in range(n_envs)]
    outcomes = [data.draw(st.lists(st.sampled_from([-1, 0, 1]), min_size=5, max_size=5)) for _ in range(n_envs)]
    horizon = data.draw(st.integers(1, max(sum(ls) for ls in lengths)))
    cuts = sorted(set(data.draw(st.lists(st.integers(1, max(1, horizon - 1)), max_size=4))) - {horizon})
    g = torch.Generator().manual_seed(data.draw(st.integers(0, 1000)))
    weight = torch.randint(-2, 3, (4, 2), generator=g).float()
    scorer = SumScore(weight)
    stream, rows, traj = [], [], 0
    for b in range(n_envs):
        parts, t0 = [], 0
        for T, o in zip(lengths[b], outcomes[b]):
            obs = torch.randint(-3, 4, (T + 1, 2), generator=g).float()
            r = torch.randint(-2, 3, (T,), generator=g).float()
            parts.append(episode(obs[:-1], obs[1:], r, o, traj))
            stream.append((b, t0 + T - 1, T, obs[:-1], obs[1:], r.tolist(), o))
            t0, traj = t0 + T, traj + 1
        row = torch.cat(parts)
        pad = horizon - row.shape[0]
        if pad > 0:  # keep the sub-env running with an unfinished episode
            filler = episode(torch.zeros(pad, 2), torch.zeros(pad, 2), torch.zeros(pad), 0, 1000 + b)
            filler["next", "done"] = torch.zeros(pad, 1, dtype=torch.bool)
            row = torch.cat([row, filler])
        rows.append(row[:horizon])
    batch = torch.stack(rows) if n_envs > 1 else rows[0]
    batch["sid"] = torch.arange(batch.numel()).reshape(batch.shape)  # each step's identity
    revision = EpisodicRewardRevision(scorer, k=k, group_size=group_size, eps=0.5, mode=mode)
    bounds = [0, *cuts, horizon]
    outs = [revision(batch[..., a:b]) for a, b in itertools.pairwise(bounds)]
    out = torch.cat(outs)
    expected = reference_revision(stream, n_envs, horizon, k, group_size, 0.5, mode, scorer)
    torch.testing.assert_close(out["next", "reward"].reshape(-1), expected, rtol=0, atol=1e-5)
    assert out.shape[0] + revision.held_steps == n_envs * horizon

    # unfinished="train": each cut comes back as it went in; a step carries its revised reward if its episode
    # finished in the step's own cut (held steps of earlier cuts were trained unrevised), else the env reward.
    fresh = EpisodicRewardRevision(scorer, k=k, group_size=group_size, eps=0.5, mode=mode, unfinished="train")
    revised_at = {}
    for held_out in outs:
        revised_at.update(zip(held_out["sid"].tolist(), held_out["next", "reward"].reshape(-1).tolist()))
    for (a, b), held_out in zip(itertools.pairwise(bounds), outs):
        cut = batch[..., a:b]
        got = fresh(cut)
        assert got.shape == cut.shape and (got["sid"] == cut["sid"]).all()
        finished_here = set(held_out["sid"].tolist())
        want = [revised_at[i] if i in finished_here else r
                for i, r in zip(cut["sid"].reshape(-1).tolist(), cut["next", "reward"].reshape(-1).tolist())]
        torch.testing.assert_close(got["next", "reward"].reshape(-1), torch.tensor(want), rtol=0, atol=1e-5)
        assert (got["next", "reward_env"] == cut["next", "reward"]).all()
        unrevised = torch.tensor([i not in finished_here for i in cut["sid"].reshape(-1).tolist()])
        assert not got["ere", "revised"].reshape(-1)[unrevised].any()
        assert (got["ere", "delta"].reshape(-1)[unrevised] == 0).all()
    assert fresh.held_steps == revision.held_steps  # the memory still sees every episode whole


def test_state_dict_round_trip_mid_episode():
    torch.manual_seed(0)
    lengths = [[5, 9, 4], [8, 8, 2], [3, 6, 9]]
    batch, _, horizon = _stream_episodes(3, lengths, horizon=18, dim=4)

    def make(seed):
        torch.manual_seed(seed)
        return EpisodicRewardRevision(EpisodicMemory(4, hidden=16, mlp=16, fit_steps=3, fit_batch_size=4, seed=1),
                                      k=3, group_size=2)

    original = make(0)
    original(batch[:, :6])
    assert original.held_steps > 0
    buffer = io.BytesIO()
    torch.save(original.state_dict(), buffer)
    buffer.seek(0)
    restored = make(123)
    restored.load_state_dict(torch.load(buffer, weights_only=True))
    assert restored.held_steps == original.held_steps
    for a, b in [(6, 11), (11, horizon)]:
        expected, got = original(batch[:, a:b]), restored(batch[:, a:b])
        assert got.shape[0] > 0
        assert (got == expected).all()
    for p, q in zip(original.memory.parameters(), restored.memory.parameters()):
        assert torch.equal(p, q)
    original(batch[:, :3])
    held = original.held_steps
    resumable = original.resumable_state_dict()
    assert resumable["assembler._extra_state"] == {"held": None} and original.held_steps == held  # nothing dropped
    fresh = make(5)
    fresh.load_state_dict(resumable)
    assert fresh.held_steps == 0 and all(torch.equal(p, q) for p, q in zip(original.memory.parameters(),
                                                                           fresh.memory.parameters()))
    assert original.drop_held() == held > 0 and original.held_steps == 0
    assert original.state_dict()["assembler._extra_state"]["held"] is None
    old_names = {key.replace("assembler.", "episodes.", 1): value for key, value in original.state_dict().items()}
    make(7).load_state_dict(old_names)  # a state dict of an earlier release, whose assembler was "episodes"


def test_every_entry_point_passes_already_revised_data_through():
    revision = EpisodicRewardRevision(SumScore())
    out = revision(four_episodes())
    assert revision(out) is out and revision.revise(out) is out and revision._inv_call(out) is out
    assert revision.group.episodes.item() == 4  # revised once
    empty = revision(four_episodes()[:1])  # an unfinished fragment: nothing to train
    assert empty.batch_size == (0,) and revision._inv_call(four_episodes()[1:2]) is None


def test_bad_arguments():
    memory = SumScore()
    for kwargs, match in [
        ({"k": 0}, "k must be an integer >= 1"),
        ({"group_size": 0}, "group size n must be an integer >= 1"),
        ({"eps": -0.1}, "eps must be a finite number >= 0"),
        ({"mode": "two-case"}, "unknown revision mode"),
        ({"pad": "zero"}, "pad must be one of"),
        ({"unfinished": "drop"}, "unknown revision unfinished='drop'"),
    ]:
        with pytest.raises(ValueError, match=match):
            EpisodicRewardRevision(memory, **kwargs)
    for kwargs, match in [
        ({"fit_steps": -1}, "fit_steps must be null"),
        ({"fit_batch_size": 0}, "fit_batch_size"),
        ({"lr": 0.0}, "lr must be > 0"),
        ({"encoder": "pca"}, "unknown encoder"),
    ]:
        with pytest.raises(ValueError, match=match):
            EpisodicMemory(2, **kwargs)
    with pytest.raises(TypeError, match="nn.Module"):
        EpisodicRewardRevision(lambda p: p.sum((1, 2)))
    with pytest.raises(TypeError, match="PatternMemory.*got Linear.*FixedScore"):
        EpisodicRewardRevision(nn.Linear(3, 1))  # a module that scores but has no fit/score_indexed


def test_bad_inputs():
    revision = EpisodicRewardRevision(SumScore())
    good = four_episodes()
    with pytest.raises(KeyError, match="missing key"):
        revision(good.exclude(("next", "outcome")))
    with pytest.raises(KeyError, match="traj_ids"):
        revision(good.exclude(("collector", "traj_ids")))
    bad = good.clone()
    bad["next", "outcome"][3] = 2
    with pytest.raises(ValueError, match=r"outcome .* must be in \{-1, 0, 1\}"):
        revision(bad)
    for key in [("next", "reward"), "observation", ("next", "observation")]:
        for value in (float("nan"), float("inf")):
            bad = good.clone()
            bad[key][1] = value
            with pytest.raises(ValueError, match="non-finite"):
                revision(bad)
    bad = good.clone()
    bad["next", "reward"] = torch.zeros(12, 2)
    with pytest.raises(ValueError, match="one value per step"):
        revision(bad)
    with pytest.raises(ValueError, match="batch of steps"):
        revision(good[0])
    wrong = EpisodicRewardRevision(FixedScore(nn.Linear(1, 2)))
    with pytest.raises(ValueError, match="memory must map patterns"):
        wrong(good[:5])  # one finished episode and an unfinished fragment
    assert wrong.held_steps == 0 and wrong.group.episodes.item() == 0  # a failed call changes nothing
    assert revision.held_steps == 0  # failed calls held nothing back


def test_float64_observations_and_a_trainable_float32_memory():
    data = four_episodes()
    data["observation"] = data["observation"].double()
    data["next", "observation"] = data["next", "observation"].double()
    revision = EpisodicRewardRevision(EpisodicMemory(1, hidden=8, mlp=8, fit_steps=2))
    out = revision(data)
    assert out["ere", "h_score"].dtype == torch.float32 and torch.isfinite(out["next", "reward"]).all()


def test_edge_padding_revises_the_last_steps_too():
    revision = EpisodicRewardRevision(SumScore(), k=3, eps=0.5, pad="edge")
    out = revision(four_episodes()[:4])  # episode A alone: h(s_3, s_4, s_4) = 11, Rbar = 3
    assert out["ere", "h_score"].squeeze(-1).tolist() == [-1, 6, 9, 11]
    assert out["next", "reward"].squeeze(-1).tolist() == [1, 1.5, 3, 2 + 0.5 * 8]


def test_custom_nested_keys():
    data = four_episodes()
    data["agent", "obs"] = data.pop("observation")
    data["next", "agent", "obs"] = data.pop(("next", "observation"))
    data["next", "agent", "r"] = data.pop(("next", "reward"))
    revision = EpisodicRewardRevision(SumScore(), k=3, eps=0.5, observation_key=("agent", "obs"),
                                      reward_key=("next", "agent", "r"))
    out = revision(data)
    expected = torch.tensor(HAND["two_case"][0], dtype=torch.float32)
    torch.testing.assert_close(out["next", "agent", "r"].squeeze(-1), expected, rtol=0, atol=1e-6)
    assert ("next", "agent", "r_env") in out.keys(True)


def test_memory_is_fitted_first_then_predicts_and_sees_each_state_once():
    """Algorithm 1: fit M on (P, R_e) (normalisers updated first), then h = M(P) with the fitted M."""
    torch.manual_seed(0)
    data = four_episodes()
    memory = EpisodicMemory(1, hidden=8, mlp=8, fit_steps=3, fit_batch_size=None)
    revision = EpisodicRewardRevision(memory, k=3)
    before = [p.detach().clone() for p in memory.parameters()]
    out = revision(data)
    assert any(not torch.equal(a, b) for a, b in zip(before, memory.parameters()))
    # the state table: each episode's observations and its final next-observation, each once
    states = torch.tensor([-4, 1, 2, 3, 4, -1, -2, -3, -4, 5, 6, 7, 10, 10, 10, 10], dtype=torch.float64)
    assert memory.obs_stats.count.item() == 16
    torch.testing.assert_close(memory.obs_stats.mean, states.mean().reshape(1))
    targets = torch.tensor([3.0] * 3 + [-3.0] * 2 + [2.0] + [0.0] * 2, dtype=torch.float64)  # R_e per pattern
    torch.testing.assert_close(memory.target_stats.mean, targets.mean())
    patterns = torch.tensor([[-4, 1, 2], [1, 2, 3], [2, 3, 4], [-1, -2, -3], [-2, -3, -4], [5, 6, 7],
                             [10, 10, 10], [10, 10, 10]], dtype=torch.float32).unsqueeze(-1)
    with torch.no_grad():
        expected = memory(patterns)
    steps = [0, 1, 2, 4, 5, 7, 9, 10]
    torch.testing.assert_close(out["ere", "h_score"].squeeze(-1)[steps], expected, rtol=0, atol=1e-6)


def test_mode_memory_only_leaves_rewards_but_still_trains_the_memory_for_logging():
    torch.manual_seed(0)
    memory = EpisodicMemory(1, hidden=8, mlp=8, fit_steps=2, fit_batch_size=None)
    revision = EpisodicRewardRevision(memory, k=3, mode="memory_only")
    before = [p.detach().clone() for p in memory.parameters()]
    out = revision(four_episodes())
    assert torch.equal(out["next", "reward"], out["next", "reward_env"]) and not out["ere", "revised"].any()
    assert any(not torch.equal(a, b) for a, b in zip(before, memory.parameters()))
    assert out["ere", "h_score"].ne(0).sum() == 8 and revision.diagnostics()["ere/memory_loss"] >= 0


def test_done_flags_split_episodes_that_share_a_trajectory_id():
    """Per-env ids (one id for a stream of episodes): done flags alone cut the episodes."""
    reference = EpisodicRewardRevision(SumScore(), k=3, eps=0.5)(four_episodes())
    shared = four_episodes()
    shared["collector", "traj_ids"] = torch.zeros(12, dtype=torch.long)
    revision = EpisodicRewardRevision(SumScore(), k=3, eps=0.5)
    first = revision(shared[:-1])  # A, B, C finish; D's first two steps are held
    assert first.shape[0] == 9 and revision.held_steps == 2
    out = torch.cat([first, revision(shared[-1:])])
    assert torch.equal(out["next", "reward"], reference["next", "reward"])
    torch.testing.assert_close(out["next", "reward"].squeeze(-1), torch.tensor(HAND["two_case"][0]), rtol=0, atol=1e-6)


def test_warns_once_when_every_episode_is_a_tie():
    """An env without an outcome (a reader filling it with 0) makes two_case revise nothing: say so once."""
    import warnings

    from tensordict import TensorDict

    from torchrl_ere.ere import EpisodicMemory, EpisodicRewardRevision
    from torchrl_ere.ere.revision import TIE_WARNING_EPISODES

    def batch(episodes: int, outcome: int, first_traj: int) -> TensorDict:
        steps = 4 * episodes
        done = (torch.arange(steps) % 4 == 3).unsqueeze(-1)
        return TensorDict({"observation": torch.randn(steps, 2),
                           "collector": {"traj_ids": first_traj + torch.arange(steps) // 4},
                           "next": {"observation": torch.randn(steps, 2), "reward": torch.ones(steps, 1),
                                    "done": done, "outcome": done.long() * outcome}}, batch_size=[steps])

    revision = EpisodicRewardRevision(EpisodicMemory(2, hidden=4, mlp=4, fit_steps=0), k=2)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        revision(batch(TIE_WARNING_EPISODES - 1, 0, 0))
        assert not caught  # not yet: fewer episodes than the threshold
        revision(batch(1, 0, 10_000))
        revision(batch(50, 0, 20_000))
    assert len(caught) == 1 and "('next', 'outcome')" in str(caught[0].message)
    assert f"all {TIE_WARNING_EPISODES} finished episodes" in str(caught[0].message)
    decisive = EpisodicRewardRevision(EpisodicMemory(2, hidden=4, mlp=4, fit_steps=0), k=2)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        decisive(batch(1, 1, 0))  # one win among the ties: the env reports outcomes
        decisive(batch(2 * TIE_WARNING_EPISODES, 0, 10_000))
    assert not caught


def test_scoring_before_fit_scores_with_the_memory_earlier_batches_left_then_fits_the_same():
    """The held-out control: h = M(P) with M as it was before this batch; the fit is the method's, unchanged."""
    def memory():
        torch.manual_seed(0)
        return EpisodicMemory(1, hidden=8, mlp=8, fit_steps=3, fit_batch_size=None)

    method, heldout = memory(), memory()
    for m in (method, heldout):  # one earlier batch, so that M is neither at its init nor fitted on this batch
        EpisodicRewardRevision(m, k=3)(four_episodes()[:7])
    patterns = torch.tensor([[-4, 1, 2], [1, 2, 3], [2, 3, 4], [-1, -2, -3], [-2, -3, -4], [5, 6, 7],
                             [10, 10, 10], [10, 10, 10]], dtype=torch.float32).unsqueeze(-1)
    with torch.no_grad():
        expected = heldout(patterns)
    out = EpisodicRewardRevision(heldout, k=3, eps=0.5, scoring="before_fit")(four_episodes())
    fitted = EpisodicRewardRevision(method, k=3, eps=0.5)(four_episodes())
    steps = [0, 1, 2, 4, 5, 7, 9, 10]
    torch.testing.assert_close(out["ere", "h_score"].squeeze(-1)[steps], expected, rtol=0, atol=1e-6)
    assert not torch.allclose(out["ere", "h_score"], fitted["ere", "h_score"])
    assert all(torch.equal(a, b) for a, b in zip(method.parameters(), heldout.parameters()))
    revised = out["ere", "revised"].squeeze(-1)
    change = (out["next", "reward"] - out["next", "reward_env"]).squeeze(-1)
    torch.testing.assert_close(change[revised], 0.5 * out["ere", "delta"].squeeze(-1)[revised], rtol=0, atol=1e-5)
    with pytest.raises(ValueError, match="unknown revision scoring='later'"):
        EpisodicRewardRevision(FixedScore(lambda p: p.sum((1, 2))), scoring="later")


def test_outcome_shaping_adds_eps_to_won_steps_and_takes_it_from_lost_ones():
    from torchrl_ere.ere import OutcomeShaping

    out = OutcomeShaping(eps=0.25)(four_episodes())  # A win, B loss, C tie, D loss
    env = [1, 0, 0, 2, 0, 0, -3, 1, 1, 0, 0, 0]
    shift = [0.25] * 4 + [-0.25] * 3 + [0] * 2 + [-0.25] * 3
    assert out["next", "reward"].squeeze(-1).tolist() == [e + s for e, s in zip(env, shift)]
    assert out["next", "reward_env"].squeeze(-1).tolist() == env
    assert out["ere", "delta"].squeeze(-1).tolist() == [1] * 4 + [-1] * 3 + [0] * 2 + [-1] * 3
    assert out["ere", "revised"].squeeze(-1).tolist() == [True] * 7 + [False] * 2 + [True] * 3
    assert not out["ere", "h_score"].any()
    # an episode cut across batches is held, then shaped whole, as ERE's are
    shaping = OutcomeShaping(eps=0.25)
    first = shaping(four_episodes()[:10])
    assert first.shape[0] == 9 and shaping.held_steps == 1
    rest = shaping(four_episodes()[10:])
    assert torch.equal(torch.cat([first, rest])["next", "reward"], out["next", "reward"])
    assert shaping.diagnostics()["ere/eps_residual_max"] == 0.0
    fresh = OutcomeShaping(eps=0.25)
    fresh.load_state_dict(shaping.state_dict())
    assert fresh.held_steps == 0 and "memory" not in repr(fresh)
    for bad in ({"k": 3}, {"mode": "two_case"}):
        with pytest.raises(TypeError, match="OutcomeShaping takes no"):
            OutcomeShaping(**bad)
    with pytest.raises(ValueError, match="revision coefficient eps must be a finite number >= 0"):
        OutcomeShaping(eps=-1.0)
