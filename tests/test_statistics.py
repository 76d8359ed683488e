"""The interval estimates of torchrl_ere.statistics against hand-computed cases (and scipy/rliable where installed)."""

import math

import numpy as np
import pytest

from torchrl_ere import statistics as st


@pytest.mark.parametrize("p, df, expected", [
    (0.975, 1, 12.706204736), (0.975, 3, 3.182446305), (0.975, 4, 2.776445105), (0.975, 30, 2.042272456),
    (0.95, 2, 2.919985580), (0.5, 7, 0.0), (0.025, 3, -3.182446305)])
def test_t_quantile_matches_tables(p, df, expected):
    assert st.t_quantile(p, df) == pytest.approx(expected, abs=1e-8)


def test_t_quantile_real_df_lies_between_its_integer_neighbours():
    assert st.t_quantile(0.975, 4) < st.t_quantile(0.975, 3.95) < st.t_quantile(0.975, 3)
    with pytest.raises(ValueError, match="df > 0"):
        st.t_quantile(0.975, 0)


def test_t_functions_match_scipy():
    stats = pytest.importorskip("scipy.stats")
    for df in (1.0, 2.5, 3.95, 12.0, 250.0):
        for p in (0.6, 0.9, 0.975, 0.999):
            assert st.t_quantile(p, df) == pytest.approx(stats.t.ppf(p, df), rel=1e-10)
        assert st.t_cdf(1.7, df) == pytest.approx(stats.t.cdf(1.7, df), rel=1e-12)


def test_welch_by_hand():
    # a: mean 2, var 1 (n 3); b: mean 5, var 4 (n 3): se^2 = 1/3 + 4/3, df = (5/3)^2 / ((1/3)^2/2 + (4/3)^2/2)
    a, b = [1.0, 2.0, 3.0], [3.0, 5.0, 7.0]
    w = st.welch(a, b)
    df = (5 / 3) ** 2 / ((1 / 9) / 2 + (16 / 9) / 2)
    assert w["difference"] == 3.0 and w["df"] == pytest.approx(df)
    half = st.t_quantile(0.975, df) * math.sqrt(5 / 3)
    assert w["ci"] == pytest.approx([3 - half, 3 + half])
    assert w["t"] == pytest.approx(3 / math.sqrt(5 / 3))
    assert w["p"] == pytest.approx(2 * (1 - st.t_cdf(w["t"], df)))


def test_welch_matches_scipy_on_the_study():
    stats = pytest.importorskip("scipy.stats")
    ppo, ere = [0.274, 0.354, 0.152], [0.344, 0.568, 0.420]  # YouShallNotPassHumans at 5M frames, seeds 0-2
    w, ref = st.welch(ppo, ere), stats.ttest_ind(ere, ppo, equal_var=False)
    assert w["t"] == pytest.approx(ref.statistic) and w["p"] == pytest.approx(ref.pvalue) and w["df"] == pytest.approx(ref.df)
    assert w["df"] == pytest.approx(3.95, abs=0.01)  # the exact df, not floored to 3
    with pytest.raises(ValueError, match="two values per group"):
        st.welch([0.1], ere)


def test_iqm_drops_a_quarter_each_side():
    assert st.iqm(np.array([[0.1], [0.2], [0.3], [0.4], [0.9]])) == pytest.approx(0.3)  # drops 0.1 and 0.9
    assert st.iqm(np.array([1.0, 2.0, 9.0])) == pytest.approx(4.0)  # n = 3: floor(0.75) = 0 dropped
    assert st.iqm(np.arange(8.0)) == pytest.approx(3.5)  # drops 0, 1 and 6, 7


def test_probability_of_improvement_counts_pairs_and_ties():
    x, y = np.array([[0.5], [0.7]]), np.array([[0.5], [0.2]])
    assert st.probability_of_improvement(x, y) == pytest.approx(3.5 / 4)
    assert st.probability_of_improvement(y, x) == pytest.approx(0.5 / 4)
    two_tasks = st.probability_of_improvement(np.array([[1.0, 0.0]]), np.array([[0.0, 1.0]]))
    assert two_tasks == pytest.approx(0.5)  # wins one task, loses the other
    with pytest.raises(ValueError, match="same tasks"):
        st.probability_of_improvement(np.zeros((2, 1)), np.zeros((2, 2)))


def test_bootstrap_intervals_are_reproducible_and_bracket_the_estimate():
    scores = np.array([[0.344], [0.568], [0.420], [0.5], [0.31]])
    first, again = st.aggregate_intervals(scores, reps=2000), st.aggregate_intervals(scores, reps=2000)
    assert first == again
    for name in ("iqm", "mean"):
        assert first[name]["low"] <= first[name]["value"] <= first[name]["high"]
        assert scores.min() <= first[name]["low"] and first[name]["high"] <= scores.max()
    # a reference bootstrap written the slow way: resample the runs, take the IQM, 2000 times
    rng = np.random.default_rng(st.SEED)
    slow = [st.iqm(scores[rng.integers(0, 5, 5)]) for _ in range(2000)]
    assert (first["iqm"]["low"], first["iqm"]["high"]) == pytest.approx(tuple(np.quantile(slow, [0.025, 0.975])))


def test_tasks_may_have_different_numbers_of_runs():
    ragged = [[0.2, 0.4, 0.6, 0.8, 1.0], [0.1, 0.3, 0.5]]
    assert st.iqm(ragged) == pytest.approx(0.45)  # 8 scores, 2 dropped each side: mean of 0.3, 0.4, 0.5, 0.6
    assert st.mean_score(ragged) == pytest.approx((0.6 + 0.3) / 2)  # the mean of the task means
    out = st.aggregate_intervals(ragged, reps=500)
    assert out["mean"]["low"] <= out["mean"]["value"] <= out["mean"]["high"]
    assert st.probability_of_improvement(ragged, [[0.5], [0.2]]) == pytest.approx((3 / 5 + 2 / 3) / 2)


def test_improvement_interval_separates_only_disjoint_groups():
    far = st.improvement_interval(np.array([[0.8], [0.9], [0.85]]), np.array([[0.1], [0.2], [0.15]]), reps=2000)
    assert far["value"] == 1.0 and far["low"] == 1.0  # every resample keeps every x above every y
    near = st.improvement_interval(np.array([[0.3], [0.5]]), np.array([[0.4], [0.2]]), reps=2000)
    assert near["low"] < 0.5 < near["high"]


def test_matches_rliable():
    metrics = pytest.importorskip("rliable.metrics")
    x, y = np.array([[0.34, 0.6], [0.57, 0.7], [0.42, 0.2]]), np.array([[0.27, 0.5], [0.35, 0.1], [0.15, 0.3]])
    assert st.iqm(x) == pytest.approx(metrics.aggregate_iqm(x))
    assert st.probability_of_improvement(x, y) == pytest.approx(metrics.probability_of_improvement(x, y))
