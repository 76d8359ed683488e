"""Does the memory know which patterns win? Its accuracy on episodes it has not been fitted on.

The revision fits the memory on a batch's episodes and then scores the same episodes (Algorithm 1), so
the h it revises with is in-sample: a memory that only memorised each batch's outcomes would look
perfect there. :func:`memory_accuracy` scores fresh episodes with the memory as it is, before any fit
(held-out), and again after the one fit the revision would take on them (in-sample), on a copy: the
revision itself is left untouched.
"""

from __future__ import annotations

import copy
import math

import torch
from tensordict import TensorDictBase
from torch import Tensor

from torchrl_ere.ere.revision import EpisodicRewardRevision

#: Episode-time thirds over which the win/loss AUC is also reported: (name, low, high) of t / T.
THIRDS = (("early", 0.0, 1 / 3), ("middle", 1 / 3, 2 / 3), ("late", 2 / 3, 1.0))


def average_ranks(x: Tensor) -> Tensor:
    """1-based ranks of ``x [N]``, ties sharing their average rank."""
    ordered, order = torch.sort(x)
    _, inverse, counts = torch.unique_consecutive(ordered, return_inverse=True, return_counts=True)
    last = torch.cumsum(counts, 0).to(torch.float64)
    mean_rank = last - (counts.to(torch.float64) - 1) / 2
    ranks = torch.empty(x.shape[0], dtype=torch.float64, device=x.device)
    ranks[order] = mean_rank[inverse]
    return ranks


def auc(score: Tensor, positive: Tensor, negative: Tensor) -> float:
    """P(score of a random positive > score of a random negative), ties counting 1/2 (Mann-Whitney).

    ``positive`` and ``negative`` are disjoint masks over ``score``; nan when either is empty.
    """
    n_pos, n_neg = int(positive.sum()), int(negative.sum())
    if n_pos == 0 or n_neg == 0:
        return math.nan
    ranks = average_ranks(torch.cat([score[positive], score[negative]]))
    return ((ranks[:n_pos].sum() - n_pos * (n_pos + 1) / 2) / (n_pos * n_neg)).item()


def _fit_measures(h: Tensor, target: Tensor, outcome: Tensor, position: Tensor, prefix: str) -> dict[str, float]:
    h, target = h.to(torch.float64), target.to(torch.float64)
    win, loss = outcome == 1, outcome == -1
    mse = (h - target).pow(2).mean().item()
    var = target.var(unbiased=False).item()
    h_c, t_c = h - h.mean(), target - target.mean()
    denominator = (h_c.pow(2).sum() * t_c.pow(2).sum()).sqrt().item()
    out = {f"{prefix}mse": mse, f"{prefix}r2": 1.0 - mse / var if var > 0 else math.nan,
           f"{prefix}corr": (h_c * t_c).sum().item() / denominator if denominator > 0 else math.nan,
           f"{prefix}auc": auc(h, win, loss)}
    for name, low, high in THIRDS:
        part = (position >= low) & ((position < high) if high < 1 else (position <= high))
        out[f"{prefix}auc_{name}"] = auc(h, win & part, loss & part)
    # The revision's Eq. 5 with the group mean taken as these episodes' mean return: the share of won
    # episodes' patterns that two_case would revise (delta > 0), and of lost ones' (delta < 0).
    delta = h - target.mean()
    out[f"{prefix}win_up_frac"] = (delta[win] > 0).double().mean().item() if win.any() else math.nan
    out[f"{prefix}loss_down_frac"] = (delta[loss] < 0).double().mean().item() if loss.any() else math.nan
    out[f"{prefix}h_mean_win"] = h[win].mean().item() if win.any() else math.nan
    out[f"{prefix}h_mean_loss"] = h[loss].mean().item() if loss.any() else math.nan
    return out


@torch.no_grad()
def memory_accuracy(revision: EpisodicRewardRevision, batch: TensorDictBase, *, refit: bool = True) -> dict[str, float]:
    """The memory's predictions h(p) against the returns of the finished episodes of ``batch``.

    ``batch`` is a collected ``[N]`` or ``[B, T]`` batch with the revision's keys, from the policy the
    memory belongs to; its episodes that finish within it are scored (unfinished ones are dropped), the
    revision's held fragments are neither used nor changed. Returns, under ``memory/``:

    * counts: ``episodes``, ``patterns``, ``win_episodes``, ``loss_episodes``, ``tie_episodes``, and
      ``return_mean`` / ``return_std`` of the targets (each pattern's episode return R_e);
    * held-out (``heldout_``, the memory as given): ``mse``, ``r2`` (1 - mse / var of the targets: 0 is
      no better than predicting their mean), Pearson ``corr``, the win/loss ``auc`` of h (0.5: no better
      than chance) overall and by the third of the episode the pattern starts in (``auc_early`` ...),
      ``win_up_frac`` / ``loss_down_frac`` (the share of won / lost episodes' patterns with
      delta = h - mean return above / below 0, which ``two_case`` revises) and ``h_mean_win`` / ``_loss``;
    * in-sample (``insample_``, the same, after the revision's one ``fit`` on these episodes, done on a
      deep copy of the memory), when ``refit`` (a memory that does not learn scores the same there).
    """
    if not isinstance(revision, EpisodicRewardRevision):
        raise TypeError(f"memory_accuracy needs an EpisodicRewardRevision with a learnt memory, got {revision!r}")
    idx, returns, outcome_episode = revision.finished_patterns(batch)
    layout = idx.layout
    episode = layout.episode[idx.step]
    target, outcome = returns[episode], outcome_episode[episode]
    position = layout.t[idx.step].to(torch.float64) / layout.length[episode].to(torch.float64)
    out = {
        "memory/episodes": float(returns.numel()), "memory/patterns": float(idx.step.numel()),
        "memory/win_episodes": float((outcome_episode == 1).sum()),
        "memory/loss_episodes": float((outcome_episode == -1).sum()),
        "memory/tie_episodes": float((outcome_episode == 0).sum()),
        "memory/return_mean": target.mean().item(), "memory/return_std": target.std(unbiased=False).item(),
    }
    h = revision.score(idx.states, idx.index).to(target.device)
    out.update(_fit_measures(h, target, outcome, position, "memory/heldout_"))
    if refit:
        fitted = copy.deepcopy(revision.memory)
        fitted.fit(idx.states, idx.index, target)
        h = revision.score(idx.states, idx.index, memory=fitted).to(target.device)
        out.update(_fit_measures(h, target, outcome, position, "memory/insample_"))
    return out
