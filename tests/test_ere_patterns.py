"""Pattern extraction, group means (Eq. 4) and the revision rule (Eq. 3), on plain tensors."""

import doctest

import pytest
import torch

import torchrl_ere.ere.feedback
import torchrl_ere.ere.memory
import torchrl_ere.ere.patterns
import torchrl_ere.ere.revision
from torchrl_ere.ere import extract_patterns
from torchrl_ere.ere.feedback import GroupMean, conditional_revision
from torchrl_ere.ere.patterns import episode_layout


def _stream(lengths):
    """1-D observations numbering every step: episode e's steps then its final state, 10*e + t."""
    obs, nxt, end = [], [], []
    for e, length in enumerate(lengths):
        t = torch.arange(length, dtype=torch.float32)
        obs.append(10 * e + t)
        nxt.append(10 * e + t + 1)
        end.append(t == length - 1)
    return torch.cat(obs).unsqueeze(-1), torch.cat(nxt).unsqueeze(-1), torch.cat(end)


@pytest.mark.parametrize("module", [torchrl_ere.ere.patterns, torchrl_ere.ere.feedback,
                                    torchrl_ere.ere.memory, torchrl_ere.ere.revision])
def test_docstring_examples_run(module):
    result = doctest.testmod(module, optionflags=doctest.ELLIPSIS)
    assert result.attempted > 0 and result.failed == 0


def test_layout_of_concatenated_episodes():
    layout = episode_layout(torch.tensor([False, True, True, False, False]))  # trailing fragment closes
    assert layout.episode.tolist() == [0, 0, 1, 2, 2]
    assert layout.t.tolist() == [0, 1, 0, 0, 1]
    assert layout.start.tolist() == [0, 2, 3]
    assert layout.length.tolist() == [2, 1, 2]
    assert layout.end.tolist() == [1, 2, 4]


@pytest.mark.parametrize("k", [1, 2, 3, 4, 5, 7])
def test_pattern_count_and_content(k):
    lengths = [1, 2, 3, 4, 6]
    obs, nxt, end = _stream(lengths)
    patterns, step = extract_patterns(obs, nxt, end, k)
    expected, expected_step, offset = [], [], 0
    for e, T in enumerate(lengths):
        states = [10 * e + s for s in range(T + 1)]  # s_0..s_T, s_T = final next-observation
        n = max(0, min(T, T - k + 2))
        for t in range(n):
            expected.append(states[t : t + k])
            expected_step.append(offset + t)
        offset += T
    assert step.tolist() == expected_step
    assert patterns.shape == (len(expected), k, 1)
    assert patterns.squeeze(-1).tolist() == expected


def test_k1_patterns_are_the_states_and_k_beyond_episode_gives_none():
    obs, nxt, end = _stream([3])
    patterns, step = extract_patterns(obs, nxt, end, k=1)
    assert step.tolist() == [0, 1, 2] and patterns.squeeze(-1).tolist() == [[0.0], [1.0], [2.0]]
    patterns, step = extract_patterns(obs, nxt, end, k=5)  # T = 3 < k - 1 = 4: nothing
    assert patterns.shape == (0, 5, 1) and step.numel() == 0
    patterns, step = extract_patterns(obs, nxt, end, k=4)  # T = k - 1: one pattern, s_0..s_3
    assert step.tolist() == [0] and patterns.squeeze(-1).tolist() == [[0.0, 1.0, 2.0, 3.0]]


def test_edge_padding_gives_every_step_a_pattern():
    obs, nxt, end = _stream([2, 3])
    patterns, step = extract_patterns(obs, nxt, end, k=3, pad="edge")
    assert step.tolist() == [0, 1, 2, 3, 4]
    assert patterns.squeeze(-1).tolist() == [
        [0, 1, 2], [1, 2, 2], [10, 11, 12], [11, 12, 13], [12, 13, 13]
    ]


def test_batched_rows_never_run_into_each_other():
    # [B=2, T=4]: row 0 = a 4-step fragment (not done: the row's end closes it, it must not run on
    # into row 1), row 1 = a 2-step episode then a 2-step fragment.
    obs = torch.tensor([[0.0, 1, 2, 3], [10, 11, 20, 21]]).unsqueeze(-1)
    nxt = torch.tensor([[1.0, 2, 3, 4], [11, 12, 21, 22]]).unsqueeze(-1)
    end = torch.tensor([[False, False, False, False], [False, True, False, False]])
    patterns, step = extract_patterns(obs, nxt, end, k=2)
    assert step.tolist() == [0, 1, 2, 3, 4, 5, 6, 7]
    assert patterns.squeeze(-1).tolist() == [
        [0, 1], [1, 2], [2, 3], [3, 4], [10, 11], [11, 12], [20, 21], [21, 22]
    ]
    flat_patterns, flat_step = extract_patterns(obs.reshape(8, 1), nxt.reshape(8, 1),
                                                torch.tensor([0, 0, 0, 1, 0, 1, 0, 1]).bool(), k=2)
    assert torch.equal(flat_patterns, patterns) and torch.equal(flat_step, step)


def test_pattern_argument_errors():
    obs, nxt, end = _stream([3])
    with pytest.raises(ValueError, match="k must be an integer >= 1"):
        extract_patterns(obs, nxt, end, k=0)
    with pytest.raises(ValueError, match="pad must be one of"):
        extract_patterns(obs, nxt, end, k=2, pad="zeros")
    with pytest.raises(ValueError, match="same shape"):
        extract_patterns(obs, nxt[:2], end, k=2)
    with pytest.raises(ValueError, match="episode_end shape"):
        extract_patterns(obs, nxt, end[:2], k=2)


def test_group_mean_across_group_boundaries_and_calls():
    group = GroupMean(group_size=3)
    means = [group(torch.tensor(r)).tolist() for r in ([1.0, 2.0], [3.0, 4.0, 5.0], [6.0, 7.0, 8.0, 9.0, 10.0])]
    # groups {1,2,3}, {4,5,6}, {7,8,9}, {10}: mean of the group's episodes so far, current included
    assert means == [[1.0, 1.5], [2.0, 4.0, 4.5], [5.0, 7.0, 7.5, 8.0, 10.0]]
    assert group.episodes.item() == 10 and group.open_sum.item() == 10.0
    assert group(torch.zeros(0)).numel() == 0 and group.episodes.item() == 10


def test_group_mean_equals_per_episode_definition_and_survives_state_dict():
    returns = torch.randn(23, dtype=torch.float64) * 100
    n = 5
    reference = torch.stack([returns[(i // n) * n : i + 1].mean() for i in range(23)])
    group = GroupMean(n)
    first = group(returns[:7])
    restored = GroupMean(n)
    restored.load_state_dict(group.state_dict())
    second = restored(returns[7:])
    torch.testing.assert_close(torch.cat([first, second]), reference, rtol=0, atol=1e-12)


def test_group_size_must_be_positive():
    with pytest.raises(ValueError, match="group size n must be an integer >= 1"):
        GroupMean(0)


def test_group_mean_refuses_non_finite_returns_and_keeps_its_state():
    group = GroupMean(4)
    group(torch.tensor([1.0, 3.0]))
    for bad in (float("nan"), float("inf")):
        with pytest.raises(ValueError, match="non-finite episode returns"):
            group(torch.tensor([2.0, bad]))
    assert group.episodes.item() == 2 and group.open_sum.item() == 4.0
    assert group(torch.tensor([5.0])).tolist() == [3.0]


def test_conditional_revision_cases():
    reward = torch.zeros(6)
    h = torch.tensor([2.0, -2.0, 2.0, -2.0, 2.0, 2.0], dtype=torch.float64)
    delta = torch.tensor([1.0, -1.0, -1.0, 1.0, 1.0, 1.0], dtype=torch.float64)
    outcome = torch.tensor([1, -1, 1, -1, 0, 1])
    has = torch.tensor([True, True, True, True, True, False])
    cases = {
        "two_case": ([0.5, -0.5, 0, 0, 0, 0], [1, 1, 0, 0, 0, 0]),
        "all_case": ([0.5, -0.5, -0.5, 0.5, 0.5, 0], [1, 1, 1, 1, 1, 0]),
        "historical_score": ([1.0, -1.0, 1.0, -1.0, 0, 0], [1, 1, 1, 1, 0, 0]),
        "memory_only": ([0.0] * 6, [0] * 6),
    }
    for mode, (expected, mask) in cases.items():
        revised, revised_mask = conditional_revision(reward, h, delta, outcome, has, eps=0.5, mode=mode)
        assert revised.tolist() == expected, mode
        assert revised_mask.tolist() == [bool(m) for m in mask], mode
        assert revised.dtype == reward.dtype
    with pytest.raises(ValueError, match="unknown revision mode"):
        conditional_revision(reward, h, delta, outcome, has, eps=0.5, mode="three_case")
    zero = torch.zeros(2, dtype=torch.float64)  # delta = h = 0 exactly: strictly no revision
    for mode in ("two_case", "historical_score"):
        _, revised_mask = conditional_revision(torch.zeros(2), zero, zero, torch.tensor([1, -1]),
                                               torch.ones(2, dtype=torch.bool), eps=0.5, mode=mode)
        assert revised_mask.tolist() == [False, False], mode
    with pytest.raises(ValueError, match=r"flat per-step tensors \[N\] of one shape"):
        conditional_revision(reward.unsqueeze(-1), h, delta, outcome, has, eps=0.5, mode="two_case")
    with pytest.raises(ValueError, match="'outcome': \\(1,\\)"):
        conditional_revision(reward, h, delta, outcome[:1], has, eps=0.5, mode="all_case")


def test_the_method_knows_nothing_of_mujoco_or_the_games():
    import ast
    from pathlib import Path

    forbidden = ("mujoco", "gymnasium", "torchrl_ere.games", "torchrl_ere.victims", "torchrl_ere.training")
    package = Path(torchrl_ere.ere.__file__).parent
    imported = set()
    for path in package.glob("*.py"):
        for node in ast.walk(ast.parse(path.read_text())):
            if isinstance(node, ast.Import):
                imported.update(alias.name for alias in node.names)
            elif isinstance(node, ast.ImportFrom) and node.module:
                imported.add(node.module)
    assert "torch" in imported and not [m for m in imported if m.startswith(forbidden)]
