"""EpisodicMemory: architecture, normalisers in the state_dict, TensorDictModule use, and that it learns."""

import pytest
import torch
from tensordict import TensorDict
from torch import nn

from torchrl_ere.ere import EpisodicMemory, EpisodicRewardRevision



def test_architecture_is_table_4():
    memory = EpisodicMemory(obs_dim=380)
    assert isinstance(memory.lstm, nn.LSTM)
    assert (memory.lstm.input_size, memory.lstm.hidden_size, memory.lstm.num_layers) == (380, 256, 1)
    first, act, last = memory.head
    assert (first.in_features, first.out_features) == (256, 512) and isinstance(act, nn.Tanh)
    assert (last.in_features, last.out_features) == (512, 1)
    assert memory(torch.randn(7, 3, 380)).shape == (7,)


@pytest.mark.parametrize("k", [1, 3, 5])
def test_output_is_the_mlp_on_the_last_hidden_state(k):
    memory = EpisodicMemory(obs_dim=5, hidden=8, mlp=16, target_norm=False)
    patterns = torch.randn(4, k, 5)
    _, (h, _) = memory.lstm(patterns)  # no statistics yet: inputs pass unstandardised
    torch.testing.assert_close(memory(patterns), memory.head(h[-1]).squeeze(-1))
    # bfloat16's written-out recurrence (no hidden product at the zero state), run in float32, is nn.LSTM's
    torch.testing.assert_close(memory._last_hidden(memory._input_gates(patterns)), h[-1])


def test_bfloat16_scores_track_float32_scores():
    # Same weights, both precisions: bfloat16 rounds every product's output to 8 significant bits.
    g = torch.Generator().manual_seed(0)
    states, w = torch.randn(2000, 40, generator=g), torch.randn(40, generator=g)
    index = torch.arange(1998)[:, None] + torch.arange(3)
    memory = EpisodicMemory(obs_dim=40, hidden=32, mlp=64)
    memory.fit(states, index, torch.sign(states[index[:, 0]] @ w) * 500)
    with torch.no_grad():
        exact = memory.score_indexed(states, index)
        memory.precision = "bfloat16"
        rounded = memory.score_indexed(states, index)
        # both entry points agree (to bfloat16 rounding: another CPU may block the products otherwise)
        torch.testing.assert_close(memory(states[index[:7]]), rounded[:7], rtol=0, atol=0.01 * exact.std().item())
    assert rounded.dtype == torch.float32
    error = (rounded - exact).abs() / exact.std()
    assert error.mean() < 0.01 and error.max() < 0.05, (error.mean(), error.max())


def test_random_projection_encoder():
    memory = EpisodicMemory(obs_dim=380, encoder="random_projection", proj_dim=64, seed=3)
    assert memory.lstm.input_size == 64 and memory.projection.shape == (380, 64)
    again = EpisodicMemory(obs_dim=380, encoder="random_projection", proj_dim=64, seed=3)
    assert torch.equal(memory.projection, again.projection)
    assert "projection" in memory.state_dict()
    assert memory(torch.randn(2, 3, 380)).shape == (2,)


def test_running_statistics_are_buffers_and_exact():
    memory = EpisodicMemory(obs_dim=3, hidden=8, mlp=8)
    a, b = torch.randn(50, 3) * 4 + 2, torch.randn(30, 3) - 1
    memory.update_stats(a, torch.arange(5.0))
    memory.update_stats(b, torch.arange(5.0, 12.0))
    both = torch.cat([a, b]).double()
    state = memory.state_dict()
    for key in ("obs_stats.count", "obs_stats.mean", "obs_stats.m2", "target_stats.mean"):
        assert key in state
    torch.testing.assert_close(memory.obs_stats.mean, both.mean(0))
    torch.testing.assert_close(memory.obs_stats.std(0.0), both.std(0, unbiased=False))
    torch.testing.assert_close(memory.target_stats.mean, torch.tensor(5.5, dtype=torch.float64))
    x = torch.randn(2, 3, 3)
    expected = ((x - both.mean(0).float()) / both.std(0, unbiased=False).float()).clamp(-10, 10)
    torch.testing.assert_close(memory.standardise(x), expected)
    restored = EpisodicMemory(obs_dim=3, hidden=8, mlp=8)
    restored.load_state_dict(state)
    torch.testing.assert_close(restored(x), memory(x))


@pytest.mark.parametrize("encoder", ["identity", "random_projection"])
def test_score_indexed_equals_forward_on_gathered_patterns(encoder):
    memory = EpisodicMemory(obs_dim=6, hidden=16, mlp=8, encoder=encoder, proj_dim=4)
    states = torch.randn(20, 6)
    memory.update_stats(states * 3 + 1, torch.randn(10) * 50)
    index = torch.randint(0, 20, (15, 3))
    torch.testing.assert_close(memory.score_indexed(states, index), memory(states[index]))
    torch.testing.assert_close(memory.score_indexed(states, index, chunk=4), memory(states[index]))  # 4 chunks, last short
    assert memory.score_indexed(states, index[:0]).shape == (0,)
    with pytest.raises(ValueError, match="score_indexed expects"):
        memory.score_indexed(states[:, :5], index)


def test_as_tensordict_module():
    memory = EpisodicMemory(obs_dim=4, hidden=8, mlp=8)
    td = TensorDict(pattern=torch.randn(6, 3, 4), batch_size=[6])
    out = memory.as_tensordict_module("pattern")(td)
    torch.testing.assert_close(out["ere", "h_score"], memory(td["pattern"]))


def test_bad_arguments_and_shapes():
    with pytest.raises(ValueError, match="unknown encoder"):
        EpisodicMemory(4, encoder="pca")
    with pytest.raises(ValueError, match="obs_dim must be a positive integer"):
        EpisodicMemory(0)
    with pytest.raises(ValueError, match="unknown precision 'float16'; valid: float32, bfloat16"):
        EpisodicMemory(4, precision="float16")
    with pytest.raises(ValueError, match=r"patterns \[N, k, 4\]"):
        EpisodicMemory(4, hidden=8, mlp=8)(torch.zeros(3, 5))
    with pytest.raises(ValueError, match=r"patterns \[N, k, 4\]"):
        EpisodicMemory(4, hidden=8, mlp=8)(torch.zeros(3, 2, 5))
    memory = EpisodicMemory(4, hidden=8, mlp=8)
    memory.update_stats(torch.ones(2, 4), torch.ones(2))
    bad = torch.ones(2, 4)
    bad[1, 2] = float("nan")
    with pytest.raises(ValueError, match="non-finite"):
        memory.update_stats(bad)
    with pytest.raises(ValueError, match="non-finite"):
        memory.update_stats(targets=torch.tensor([1.0, float("inf")]))
    assert memory.obs_stats.count.item() == 2 and memory.target_stats.mean.item() == 1.0


def _episode(states, reward, outcome, traj):
    """A 6-step episode over the given 7 states (the last one is the final next-observation)."""
    states = torch.stack(states)
    last = torch.arange(6).eq(5).unsqueeze(-1)
    return TensorDict({
        "observation": states[:-1],
        "collector": {"traj_ids": torch.full((6,), traj)},
        "next": {"observation": states[1:], "reward": torch.where(last, reward, 0.0),
                 "done": last, "outcome": torch.where(last, outcome, 0)},
    }, batch_size=[6])


@pytest.mark.parametrize("precision, atol", [("float32", 0.01), ("bfloat16", 0.03)])
def test_memory_learns_average_returns_of_patterns(precision, atol):
    # Winning episodes: (c, c, c) then a's (R = 2); losing ones: (c, c, c) then b's (R = -1).
    # The historical score of (a, a, a) is 2, of (b, b, b) -1, and of (c, c, c), in both, 0.5.
    torch.manual_seed(0)
    a, b, c = torch.eye(3)
    win = [c, c, c, a, a, a, a]
    loss = [c, c, c, b, b, b, b]
    memory = EpisodicMemory(obs_dim=3, fit_steps=15, fit_batch_size=None, precision=precision)
    revision = EpisodicRewardRevision(memory, k=3)
    for i in range(20):
        batch = torch.cat([_episode(win, 2.0, 1, 4 * i), _episode(loss, -1.0, -1, 4 * i + 1),
                           _episode(win, 2.0, 1, 4 * i + 2), _episode(loss, -1.0, -1, 4 * i + 3)])
        revision(batch)
    with torch.no_grad():
        h = memory(torch.stack([torch.stack([a, a, a]), torch.stack([b, b, b]), torch.stack([c, c, c])]))
    torch.testing.assert_close(h, torch.tensor([2.0, -1.0, 0.5]), rtol=0, atol=atol)
    # the optimum leaves only (c, c, c)'s spread: (1.5 ** 2) for 1 pattern in 5
    assert revision.diagnostics()["ere/memory_loss"] == pytest.approx(0.45, abs=atol / 2)
