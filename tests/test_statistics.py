"""The reproduction's statistics (jtroac.statistics), against cases computed by hand."""

import numpy as np
import pandas as pd
import pytest

from jtroac import statistics as st


def test_the_interquartile_mean_averages_the_middle_half():
    assert st.iqm([8, 1, 7, 2, 6, 3, 5, 4]) == 4.5  # (3 + 4 + 5 + 6) / 4
    assert st.iqm([1, 2, 3, 4, 100]) == 3.0  # a quarter of 5 rounds down: one cut at each end


def test_two_seeds_give_the_interval_of_their_enumerated_bootstrap():
    # resamples of [0, 1]: IQM 0 (p 1/4), 0.5 (p 1/2), 1 (p 1/4); the 2.5 and 97.5 percentiles are 0 and 1
    assert st.iqm_interval([0.0, 1.0]) == (0.5, 0.0, 1.0)


def test_pooled_tasks_are_resampled_task_by_task():
    # every stratified resample keeps two seeds of each task: [0, 0, 10, 10] -> IQM 5 every time
    assert st.iqm_interval([[0.0, 10.0], [0.0, 10.0]]) == (5.0, 5.0, 5.0)


def test_the_probability_of_improvement_counts_pairs_and_half_the_ties():
    # pairs of (x, y): 1 beats 0; 2 beats 0 and ties 2; 3 beats 0 and 2: (1 + 1.5 + 2) / 9
    assert st.probability_of_improvement([1, 2, 3], [0, 2, 5]).point == pytest.approx(0.5)
    assert st.probability_of_improvement([1, 2, 3], [0, 0, 5]).point == pytest.approx(6 / 9)
    # two tasks: 1 in the first, 0 in the second
    assert st.probability_of_improvement([[3, 0], [4, 0]], [[1, 1], [2, 1]]).point == pytest.approx(0.5)


def test_the_verdict_reads_the_interval_of_the_probability_of_improvement():
    better = st.probability_of_improvement([3, 4, 5], [1, 2, 2.5])
    assert better == (1.0, 1.0, 1.0) and st.verdict(better) == "reproduced"
    assert st.verdict(st.probability_of_improvement([1, 2, 2.5], [3, 4, 5])) == "refuted"
    # X's seeds sit on both sides of Y's: resamples give 0, 1/2 and 1
    even = st.probability_of_improvement([0, 1], [0.5, 0.5])
    assert even == (0.5, 0.0, 1.0) and st.verdict(even) == "undecided"


def test_intervals_are_reproducible_and_narrow_with_more_seeds():
    rng = np.random.default_rng(0)
    few, many = rng.normal(size=5), rng.normal(size=200)
    assert st.iqm_interval(few, seed=3) == st.iqm_interval(few, seed=3)
    width = lambda e: e.high - e.low
    assert width(st.iqm_interval(many)) < width(st.iqm_interval(few))
    estimate = st.iqm_interval(many)
    assert estimate.low < estimate.point < estimate.high and abs(estimate.point) < 0.3


def test_one_seed_or_a_missing_score_is_refused_in_one_line():
    for scores in ([1.0], [1.0, float("nan")]):
        with pytest.raises(ValueError, match="at least 2 seeds"):
            st.iqm_interval(scores)


def metrics_of_two_seeds():
    """Two epochs of SAC's seeds 0 and 1, as read_metrics gives them."""
    return pd.DataFrame({
        "group": ["sac"] * 4, "seed": [0, 1, 0, 1], "epoch": [0, 0, 1, 1], "env_steps": [100, 100, 300, 300],
        "eval_return": [10.0, 20.0, 30.0, 60.0], "exploration_steps": [1, 3, 1, 1],
        "boundary_fraction": [0.2, 0.4, 0.6, 0.8],
    })


def test_each_seed_scores_once_from_the_metrics():
    metrics = metrics_of_two_seeds()
    np.testing.assert_array_equal(st.final_returns(metrics)["sac"], [30.0, 60.0])
    # the curve's mean over 100..300 steps: the trapezoid (10 + 30) / 2 and (20 + 60) / 2
    np.testing.assert_allclose(st.areas_under_curve(metrics)["sac"], [20.0, 40.0])
    # weighted by exploration steps: seed 0 (0.2 + 0.6) / 2, seed 1 (3 * 0.4 + 0.8) / 4
    np.testing.assert_allclose(st.training_means(metrics, "boundary_fraction")["sac"], [0.4, 0.5])


def test_one_seed_is_its_own_estimate_without_an_interval():
    assert st.iqm_estimate([3.5]) == st.Estimate(3.5, 3.5, 3.5)
    assert st.iqm_estimate([1.0, 2.0, 3.0, 4.0]) == st.iqm_interval([1.0, 2.0, 3.0, 4.0])
