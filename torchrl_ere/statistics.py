"""Interval estimates over a few runs: what a study of 3-5 seeds per method can claim, and how sure it is.

Agarwal et al. 2021 ("Deep RL at the edge of the statistical precipice", the ``rliable`` package) give
the field's practice for a handful of runs: aggregate scores over runs with **stratified bootstrap**
intervals (runs resampled with replacement within each task), the **interquartile mean** (IQM) as the
aggregate, and the **probability of improvement** ``P(X > Y)``. This module computes them in numpy,
with ``rliable``'s definitions (its test compares the two where ``rliable`` is installed), and the
Welch interval of a difference of means with the exact Welch-Satterthwaite degrees of freedom.

Scores are ``[runs, tasks]`` arrays (one column per game); a method's runs may differ in number.

Examples:
    >>> round(t_quantile(0.975, 3), 4), round(t_quantile(0.975, 3.95), 4)
    (3.1824, 2.7904)
    >>> iqm(np.array([[0.1], [0.2], [0.3], [0.4], [0.9]]))
    0.3
    >>> probability_of_improvement(np.array([[0.5], [0.7]]), np.array([[0.5], [0.2]]))
    0.875
"""

from __future__ import annotations

import math
import numpy as np

#: Bootstrap resamples (rliable's default), and the seed that makes every interval reproducible.
REPS, SEED = 50_000, 0


def _betacf(a: float, b: float, x: float) -> float:
    """The continued fraction of the regularised incomplete beta function (modified Lentz)."""
    tiny = 1e-300
    c, d = 1.0, 1.0 - (a + b) * x / (a + 1.0)
    d = 1.0 / (d if abs(d) > tiny else tiny)
    h = d
    for m in range(1, 300):
        for numerator in (m * (b - m) * x / ((a + 2 * m - 1) * (a + 2 * m)),
                          -(a + m) * (a + b + m) * x / ((a + 2 * m) * (a + 2 * m + 1))):
            d = 1.0 + numerator * d
            d = 1.0 / (d if abs(d) > tiny else tiny)
            c = 1.0 + numerator / c
            c = c if abs(c) > tiny else tiny
            h *= d * c
        if abs(d * c - 1.0) < 1e-15:
            break
    return h


def _betainc(a: float, b: float, x: float) -> float:
    """The regularised incomplete beta function ``I_x(a, b)``."""
    if x <= 0.0 or x >= 1.0:
        return 0.0 if x <= 0.0 else 1.0
    front = math.exp(math.lgamma(a + b) - math.lgamma(a) - math.lgamma(b) + a * math.log(x) + b * math.log1p(-x))
    if x < (a + 1.0) / (a + b + 2.0):
        return front * _betacf(a, b, x) / a
    return 1.0 - front * _betacf(b, a, 1.0 - x) / b


def t_cdf(t: float, df: float) -> float:
    """Student's t distribution function with ``df`` (real, > 0) degrees of freedom."""
    tail = 0.5 * _betainc(df / 2.0, 0.5, df / (df + t * t))
    return 1.0 - tail if t > 0 else tail


def t_quantile(p: float, df: float) -> float:
    """Student's t quantile (``t_cdf(t_quantile(p, df), df) == p``) for real ``df`` > 0, by bisection."""
    if not 0.0 < p < 1.0 or not df > 0:
        raise ValueError(f"t_quantile needs 0 < p < 1 and df > 0, got p={p}, df={df}")
    if p < 0.5:
        return -t_quantile(1.0 - p, df)
    low, high = 0.0, 1.0
    while t_cdf(high, df) < p:
        high *= 2.0
    for _ in range(200):
        mid = 0.5 * (low + high)
        low, high = (mid, high) if t_cdf(mid, df) < p else (low, mid)
    return 0.5 * (low + high)


def mean_interval(values, level: float = 0.95) -> dict[str, float]:
    """Mean of ``values`` over runs with its t interval (``low``/``high`` nan for fewer than two values)."""
    x = np.asarray([v for v in values if v is not None and math.isfinite(v)], float)
    if len(x) == 0:
        return {"mean": math.nan, "low": math.nan, "high": math.nan, "n": 0}
    mean = float(x.mean())
    if len(x) < 2:
        return {"mean": mean, "low": math.nan, "high": math.nan, "n": 1}
    half = t_quantile(0.5 + level / 2, len(x) - 1) * float(x.std(ddof=1)) / math.sqrt(len(x))
    return {"mean": mean, "low": mean - half, "high": mean + half, "n": len(x)}


def welch(a, b, level: float = 0.95) -> dict[str, float]:
    """``mean(b) - mean(a)`` with its Welch interval: the standard error of unequal variances and the exact
    (real-valued) Welch-Satterthwaite degrees of freedom ``df``, used as they are; ``p`` two-sided."""
    a, b = np.asarray(a, float), np.asarray(b, float)
    if min(len(a), len(b)) < 2:
        raise ValueError(f"welch needs at least two values per group, got {len(a)} and {len(b)}")
    va, vb = a.var(ddof=1) / len(a), b.var(ddof=1) / len(b)
    diff = float(b.mean() - a.mean())
    if va + vb == 0:
        return {"difference": diff, "ci": [diff, diff], "df": math.inf, "t": math.copysign(math.inf, diff) if diff else 0.0,
                "p": 0.0 if diff else 1.0, "level": level}
    df = float((va + vb) ** 2 / (va ** 2 / (len(a) - 1) + vb ** 2 / (len(b) - 1)))
    se = math.sqrt(va + vb)
    half = t_quantile(0.5 + level / 2, df) * se
    t = diff / se
    return {"difference": diff, "ci": [diff - half, diff + half], "df": df, "t": t,
            "p": 2 * (1 - t_cdf(abs(t), df)), "level": level}


def tasks_of(scores) -> list[np.ndarray]:
    """Scores as one 1-D array of runs per task: from a ``[runs, tasks]`` array, one task's 1-D runs, or a
    sequence of per-task runs (tasks may have different numbers of runs)."""
    if isinstance(scores, np.ndarray) and scores.ndim == 2:
        tasks = list(np.asarray(scores, float).T)
    elif all(np.ndim(v) == 0 for v in scores):
        tasks = [np.asarray(scores, float).reshape(-1)]
    else:
        tasks = [np.asarray(t, float).reshape(-1) for t in scores]
    if not tasks or any(len(t) == 0 for t in tasks):
        raise ValueError("every task needs at least one run's score")
    return tasks


def iqm(scores) -> float:
    """Interquartile mean of every score (``scipy.stats.trim_mean(x, 0.25)``, rliable's): the mean of what
    remains after dropping ``floor(n / 4)`` of the lowest and of the highest of the ``n`` scores."""
    return float(_trimmed(np.concatenate(tasks_of(scores))[None])[0])


def mean_score(scores) -> float:
    """The mean over tasks of each task's mean over runs (rliable's mean; the plain mean when every task
    has as many runs)."""
    return float(np.mean([t.mean() for t in tasks_of(scores)]))


def probability_of_improvement(x, y) -> float:
    """``P(X > Y)``: per task, the share of (run of x, run of y) pairs where x's score is higher (ties count
    half: the Mann-Whitney U over ``m * n``), averaged over tasks."""
    return float(_improvement([t[None] for t in tasks_of(x)], [t[None] for t in _same_tasks(x, y)])[0])


def _same_tasks(x, y) -> list[np.ndarray]:
    tx, ty = tasks_of(x), tasks_of(y)
    if len(tx) != len(ty):
        raise ValueError(f"x and y must score the same tasks, got {len(tx)} and {len(ty)}")
    return ty


def _trimmed(values: np.ndarray) -> np.ndarray:
    """The interquartile mean of each row of ``values`` ``[reps, n]``."""
    flat = np.sort(values, axis=1)
    cut = int(0.25 * flat.shape[1])
    return flat[:, cut:flat.shape[1] - cut].mean(axis=1)


def _improvement(x: list[np.ndarray], y: list[np.ndarray]) -> np.ndarray:
    """``[reps]`` probabilities of improvement from per-task ``[reps, runs]`` draws of x and y."""
    per_task = []
    for a, b in zip(x, y):
        diff = a[:, :, None] - b[:, None, :]
        per_task.append((diff > 0).mean(axis=(1, 2)) + 0.5 * (diff == 0).mean(axis=(1, 2)))
    return np.mean(per_task, axis=0)


def stratified_draws(scores, rng: np.random.Generator, reps: int) -> list[np.ndarray]:
    """Per task, ``[reps, runs]``: that task's runs drawn with replacement from its own runs."""
    return [t[rng.integers(0, len(t), size=(reps, len(t)))] for t in tasks_of(scores)]


def _percentiles(point: float, values: np.ndarray, level: float, reps: int) -> dict[str, float]:
    tail = (1 - level) / 2
    low, high = np.quantile(values, [tail, 1 - tail])
    return {"value": point, "low": float(low), "high": float(high), "level": level, "reps": reps}


def aggregate_intervals(scores, level: float = 0.95, reps: int = REPS, seed: int = SEED) -> dict[str, dict]:
    """IQM and mean of ``scores`` (:func:`tasks_of`) with their stratified-bootstrap percentile intervals:
    each task's runs resampled with replacement within that task, ``reps`` times."""
    drawn = stratified_draws(scores, np.random.default_rng(seed), reps)
    return {"iqm": _percentiles(iqm(scores), _trimmed(np.concatenate(drawn, axis=1)), level, reps),
            "mean": _percentiles(mean_score(scores), np.mean([d.mean(axis=1) for d in drawn], axis=0), level, reps)}


def improvement_interval(x, y, level: float = 0.95, reps: int = REPS, seed: int = SEED) -> dict[str, float]:
    """:func:`probability_of_improvement` of ``x`` over ``y`` with its stratified-bootstrap percentile
    interval (both methods' runs resampled independently within each task)."""
    _same_tasks(x, y)
    rng = np.random.default_rng(seed)
    dx, dy = stratified_draws(x, rng, reps), stratified_draws(y, rng, reps)
    return _percentiles(probability_of_improvement(x, y), _improvement(dx, dy), level, reps)
