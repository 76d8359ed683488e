"""Outcome rates with confidence intervals, and the per-iteration metric sink.

Examples:
    >>> rates = outcome_rates([1, 1, 0, -1])
    >>> rates["win_rate"], rates["tie_rate"], rates["non_loss_rate"]
    (0.5, 0.25, 0.75)
    >>> rate_metrics("train/", rates)["train/loss_rate"]
    0.25
    >>> lo, hi = wilson_interval(5, 10)
    >>> round(lo, 4), round(hi, 4)
    (0.2366, 0.7634)
"""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any, Iterable, Mapping

from torchrl_ere.cli import append, write_atomically

Z95 = 1.959963984540054
#: The outcome rates every run logs (:func:`outcome_rates`' keys but ``episodes``).
RATES = ("win_rate", "tie_rate", "loss_rate", "non_loss_rate")


def wilson_interval(successes: int, n: int, z: float = Z95) -> tuple[float, float]:
    """95% Wilson score interval of a binomial proportion (nan, nan) when n = 0."""
    if n == 0:
        return math.nan, math.nan
    p = successes / n
    denom = 1 + z * z / n
    centre = (p + z * z / (2 * n)) / denom
    half = z * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / denom
    low = 0.0 if successes == 0 else max(0.0, centre - half)
    high = 1.0 if successes == n else min(1.0, centre + half)
    return low, high


def outcome_rates(outcomes: Iterable[int], with_ci: bool = False) -> dict[str, float]:
    """Win/tie/loss/non-loss shares of adversary outcomes (+1 win, 0 tie, -1 loss)."""
    outcomes = list(int(o) for o in outcomes)
    bad = set(outcomes) - {-1, 0, 1}
    if bad:
        raise ValueError(f"outcomes must be in {{-1, 0, 1}}, got {sorted(bad)}")
    n = len(outcomes)
    counts = {"win": outcomes.count(1), "tie": outcomes.count(0), "loss": outcomes.count(-1)}
    counts["non_loss"] = counts["win"] + counts["tie"]
    out: dict[str, float] = {"episodes": n}
    for name, c in counts.items():
        out[f"{name}_rate"] = c / n if n else math.nan
        if with_ci:
            out[f"{name}_ci_low"], out[f"{name}_ci_high"] = wilson_interval(c, n)
    return out


def rate_metrics(prefix: str, rates: Mapping[str, float]) -> dict[str, float]:
    """The :data:`RATES` of ``rates`` as metrics named ``<prefix><rate>`` (``train/win_rate``, ...)."""
    return {f"{prefix}{k}": rates[k] for k in RATES}


def format_rates(rates: Mapping[str, float]) -> str:
    """One line: 'win 0.420 [0.33, 0.51]  tie ...' (intervals when present)."""
    parts = []
    for name in ("win", "tie", "loss", "non_loss"):
        text = f"{name.replace('_', '-')} {rates[f'{name}_rate']:.3f}"
        if f"{name}_ci_low" in rates:
            text += f" [{rates[f'{name}_ci_low']:.3f}, {rates[f'{name}_ci_high']:.3f}]"
        parts.append(text)
    return f"{int(rates['episodes'])} episodes: " + "  ".join(parts)


class MetricSink:
    """Writes each iteration's scalars to ``metrics.jsonl`` (read by report) and to the torchrl logger, if any.

    ``metrics.jsonl`` holds one JSON object per line, one line per logged iteration, with every metric of it
    (``train/iteration``, ``train/frames``, ``train/win_rate``, ``loss/...``, ``ere/...``; non-finite values
    as ``null``): ``[json.loads(line) for line in open(path)]`` or :func:`read_metrics` reads it.
    ``logger`` is None when ``logger.backend=jsonl`` (the default).
    """

    def __init__(self, logger, path: Path):
        self.logger, self.path = logger, Path(path)

    def log(self, metrics: Mapping[str, Any], step: int) -> None:
        scalars = {k: float(v) for k, v in metrics.items()}
        if self.logger is not None:
            for name, value in scalars.items():
                if math.isfinite(value):
                    self.logger.log_scalar(name, value, step=step)
        row = json.dumps({k: (v if math.isfinite(v) else None) for k, v in scalars.items()})
        append(self.path, (row + "\n").encode())  # a full disk: OutputError, no torn line left

    def keep_until(self, iteration: int) -> int:
        """Drop the rows after ``iteration`` and any torn last line; returns how many rows went.

        A killed run may have logged iterations that its last checkpoint does not hold; its resume
        repeats them, so each iteration appears exactly once in ``metrics.jsonl``. Rewritten atomically.
        """
        if not self.path.is_file():
            return 0
        lines = [line for line in self.path.read_text().splitlines() if line.strip()]
        kept = []
        for line in lines:
            try:
                row = json.loads(line)
            except json.JSONDecodeError:  # the line being written when the run was killed
                continue
            if row.get("train/iteration", 0) <= iteration:
                kept.append(line)
        write_atomically(self.path, "".join(line + "\n" for line in kept).encode())
        return len(lines) - len(kept)


def read_metrics(path: Path) -> list[dict[str, float]]:
    """Rows of a ``metrics.jsonl`` (None for non-finite values)."""
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"no metrics file at {path}")
    return [json.loads(line) for line in path.read_text().splitlines() if line.strip()]
