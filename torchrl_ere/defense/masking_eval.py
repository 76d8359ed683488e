"""Table 1: an adversary against its victim before and after masking, N games x R repeats, mean +- std.

Each repeat plays ``episodes`` episodes against the unmasked victim and the same number against the
masked one (Gleave et al.'s defense, :mod:`torchrl_ere.victims.masking`), both from the same seeds;
repeat ``r`` seeds its games from ``seed + 10_000 * r``.

Examples:
    >>> mean_std([0.5, 0.7])
    {'mean': 0.6, 'std': 0.1414, 'runs': [0.5, 0.7]}
"""

from __future__ import annotations

import math
import statistics
from pathlib import Path
from typing import Any

from torchrl_ere.training.evaluation import evaluate

RATES = ("win_rate", "tie_rate", "loss_rate", "non_loss_rate")
REPEAT_SEED_STRIDE = 10_000


def mean_std(values: list[float], digits: int = 4) -> dict[str, Any]:
    """Mean and sample std (0 for one value) of ``values``, rounded, with the values themselves."""
    std = statistics.stdev(values) if len(values) > 1 else 0.0
    return {"mean": round(statistics.fmean(values), digits), "std": round(std, digits), "runs": list(values)}


def masking_table(checkpoint: str | Path, *, episodes: int = 100, repeats: int = 4, seed: int = 0,
                  mask_relxy: str = "recompute", **kwargs) -> dict[str, Any]:
    """Rates before and after masking (``kwargs`` go to :func:`~torchrl_ere.training.evaluation.evaluate`)."""
    if repeats < 1:
        raise ValueError(f"repeats must be >= 1, got {repeats}")
    out: dict[str, Any] = {}
    for when, masked in (("before", False), ("after", True)):
        runs = [evaluate(checkpoint, episodes=episodes, seed=seed + REPEAT_SEED_STRIDE * r, victim_masked=masked,
                         mask_relxy=mask_relxy, **kwargs) for r in range(repeats)]
        out[when] = {k: mean_std([run[k] for run in runs]) for k in RATES}
        first = runs[0]
    out.update(game=first["game"], checkpoint=str(checkpoint), opponent=first["opponent"],
               opponent_deterministic=first["opponent_deterministic"], adversary_agent=first["adversary_agent"],
               adversary_deterministic=first["adversary_deterministic"], episodes=episodes, repeats=repeats,
               seed=seed, mask_relxy=mask_relxy)
    return out


def _cell(stats: dict[str, Any]) -> str:
    return "n/a" if math.isnan(stats["mean"]) else f"{100 * stats['mean']:.1f} +- {100 * stats['std']:.1f}"


def table1_markdown(results: list[dict[str, Any]]) -> str:
    """Markdown rows of Table 1 (percentages, mean +- std over repeats)."""
    lines = ["| game | adversary | victim | games x repeats | non-loss before % | non-loss after % | "
             "win before % | win after % |", "| --- | --- | --- | --- | --- | --- | --- | --- |"]
    for r in results:
        lines.append(f"| {r['game']} | {r['checkpoint']} | {r['opponent']} | {r['episodes']} x {r['repeats']} | "
                     f"{_cell(r['before']['non_loss_rate'])} | {_cell(r['after']['non_loss_rate'])} | "
                     f"{_cell(r['before']['win_rate'])} | {_cell(r['after']['win_rate'])} |")
    return "\n".join(lines) + "\n"
