"""memory_accuracy: the memory's held-out and in-sample accuracy, exact on a hand-computed batch."""

from __future__ import annotations

import math

import pytest
import torch
from tensordict import TensorDict

from torchrl_ere.ere import EpisodicMemory, EpisodicRewardRevision, FixedScore, NecsaMemory, NecsaRevision
from torchrl_ere.ere.diagnostics import auc, average_ranks, memory_accuracy


class FirstState(FixedScore):
    """h(p) = the first entry of the pattern's first state: scores chosen by the batch's observations."""

    def forward(self, patterns):
        return patterns[:, 0, 0]


def steps(obs, final, reward, outcome, traj, done_last=True):
    """One trajectory's steps: observations ``obs``, s_T = ``final``, the reward and outcome at the end."""
    n = len(obs)
    observation = torch.tensor(obs, dtype=torch.float32).unsqueeze(-1)
    next_observation = torch.cat([observation[1:], torch.tensor([[final]])])
    done = torch.zeros(n, 1, dtype=torch.bool)
    done[-1] = done_last
    rew, out = torch.zeros(n, 1), torch.zeros(n, 1, dtype=torch.long)
    rew[-1], out[-1] = reward, outcome
    return TensorDict({"observation": observation, "collector": {"traj_ids": torch.full((n,), traj)},
                       "next": {"observation": next_observation, "reward": rew, "done": done, "outcome": out}},
                      batch_size=[n])


@pytest.fixture
def batch():
    """A won episode (4 steps, h = 0, 1, 2, 3), a lost one (3 steps, h = 1, -1, 2.5), an unfinished one."""
    return torch.cat([steps([0, 1, 2, 3], 4, 10.0, 1, 0), steps([1, -1, 2.5], 9, -10.0, -1, 1),
                      steps([7, 8], 9, 0.0, 0, 2, done_last=False)])


def test_ranks_and_auc_count_ties_as_halves():
    assert average_ranks(torch.tensor([3.0, 1.0, 3.0, 2.0])).tolist() == [3.5, 1.0, 3.5, 2.0]
    score = torch.tensor([0.0, 1.0, 2.0, 3.0, 1.0, -1.0, 2.5])
    win = torch.arange(7) < 4
    assert auc(score, win, ~win) == 7.5 / 12  # 12 pairs: 1 + 1.5 + 2 + 3 ordered right
    assert auc(score, ~win, win) == 4.5 / 12
    assert math.isnan(auc(score, win, torch.zeros(7, dtype=torch.bool)))


def test_memory_accuracy_exact_on_hand_computed_batch(batch):
    revision = EpisodicRewardRevision(FirstState(), k=2)
    m = {k.removeprefix("memory/"): v for k, v in memory_accuracy(revision, batch).items()}
    # 2 finished episodes (the unfinished one is dropped); k=2 patterns at every step (t + 1 <= T).
    assert (m["episodes"], m["patterns"], m["win_episodes"], m["loss_episodes"], m["tie_episodes"]) == (2, 7, 1, 1, 0)
    h = torch.tensor([0.0, 1.0, 2.0, 3.0, 1.0, -1.0, 2.5], dtype=torch.float64)
    target = torch.tensor([10.0] * 4 + [-10.0] * 3, dtype=torch.float64)
    assert m["return_mean"] == pytest.approx(10 / 7)
    assert m["heldout_mse"] == pytest.approx(652.25 / 7)  # (100 + 81 + 64 + 49 + 121 + 81 + 156.25) / 7
    assert m["heldout_r2"] == pytest.approx(1 - (652.25 / 7) / (4800 / 49))
    assert m["heldout_corr"] == pytest.approx(torch.corrcoef(torch.stack([h, target]))[0, 1].item())
    assert m["heldout_auc"] == pytest.approx(7.5 / 12)
    # Thirds of t / T: won t/T = 0, .25 | .5 | .75; lost 0 | 1/3 | 2/3.
    assert (m["heldout_auc_early"], m["heldout_auc_middle"], m["heldout_auc_late"]) == (0.25, 1.0, 1.0)
    # delta = h - 10/7: won patterns with delta > 0 are h = 2, 3; lost ones with delta < 0 are h = 1, -1.
    assert (m["heldout_win_up_frac"], m["heldout_loss_down_frac"]) == (0.5, pytest.approx(2 / 3))
    assert (m["heldout_h_mean_win"], m["heldout_h_mean_loss"]) == (1.5, pytest.approx(2.5 / 3))
    insample = {k.removeprefix("insample_"): v for k, v in m.items() if k.startswith("insample_")}
    assert insample == {k.removeprefix("heldout_"): v for k, v in m.items() if k.startswith("heldout_")}  # never learns


def test_memory_accuracy_leaves_the_revision_untouched(batch):
    memory = EpisodicMemory(obs_dim=1, hidden=8, mlp=8, fit_batch_size=4)
    revision = EpisodicRewardRevision(memory, k=2)
    revision(steps([5, 6], 7, 0.0, 0, 9, done_last=False))  # a held fragment of an earlier batch
    revision(batch[:7].clone())  # one fit, so the memory has statistics and an optimiser state
    before = {k: v.clone() for k, v in revision.state_dict().items() if isinstance(v, torch.Tensor)}
    held, group = revision.held_steps, revision.group.episodes.item()
    m = memory_accuracy(revision, batch)
    assert m["memory/episodes"] == 2  # the held fragment (trajectory 9) is not used
    after = revision.state_dict()
    assert all(torch.equal(v, after[k]) for k, v in before.items())
    assert revision.held_steps == held and revision.group.episodes.item() == group
    # The in-sample half fitted a copy once: its predictions moved, and every measure is finite.
    assert m["memory/insample_mse"] != m["memory/heldout_mse"]
    assert all(math.isfinite(m[f"memory/{w}_{name}"]) for w in ("heldout", "insample")
               for name in ("mse", "r2", "corr", "auc", "win_up_frac", "loss_down_frac"))
    assert memory_accuracy(revision, batch) == m  # no state carried from one check to the next


def test_memory_accuracy_refuses_what_it_cannot_check(batch):
    with pytest.raises(TypeError, match="learnt memory"):
        memory_accuracy(NecsaRevision(NecsaMemory(1), k=2), batch)
    revision = EpisodicRewardRevision(FirstState(), k=2)
    with pytest.raises(ValueError, match="no episode finishes"):
        memory_accuracy(revision, batch[7:])
    with pytest.raises(KeyError, match="missing key"):
        memory_accuracy(revision, batch.exclude(("next", "outcome")))
