"""Interval estimates for comparing algorithms over seeds, the estimators of Agarwal et al.
(2021), "Deep RL at the edge of the statistical precipice", computed with scipy.stats.bootstrap.

Per task and algorithm, each seed gives one score: its final evaluation return, the area under
its evaluation curve, or a training average of an exploration measure. The aggregate is the
interquartile mean (IQM: the mean of the middle 50 % of seeds, robust to an outlying seed and
more efficient than the median), with a 95 % percentile-bootstrap interval over seeds,
stratified by task where several tasks are pooled (each task's seeds resampled apart). Two
algorithms compare by the probability of improvement P(X > Y): the chance that a seed of X
scores above a seed of Y (ties count half), averaged over tasks, with an interval from
resampling both sets of seeds independently.

A claim "X improves on Y" is then `verdict(estimate)`: reproduced where the interval of
P(X > Y) lies above 1/2, refuted where it lies below, undecided where it holds 1/2.

(Agarwal et al.'s own library, rliable, needs `arch`, whose releases up to 7.2 fail to import
under pandas 3; these are the same estimators in a few lines.)
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

REPS = 20_000  # bootstrap resamples: the intervals' ends move by under 1 % of their width between seeds
CONFIDENCE = 0.95


class Estimate(NamedTuple):
    point: float
    low: float
    high: float

    def __str__(self) -> str:
        return f"{self.point:.3g} [{self.low:.3g}, {self.high:.3g}]"


def iqm(scores, axis=None) -> np.ndarray:
    """The interquartile mean: the mean of the scores left after cutting a quarter at each end
    (scipy's trim_mean, as rliable's aggregate_iqm)."""
    from scipy import stats

    return stats.trim_mean(np.asarray(scores, np.float64), 0.25, axis=axis)


def iqm_interval(scores, reps: int = REPS, seed: int = 0) -> Estimate:
    """IQM of the seeds' scores ([seeds] for one task, or [seeds, tasks], pooled) and its 95 %
    bootstrap interval, each task's seeds resampled apart."""
    tasks = list(_matrix(scores).T)

    def pooled_iqm(*resampled, axis=-1):
        return iqm(np.concatenate(resampled, axis=axis), axis=axis)

    return _bootstrap(tasks, pooled_iqm, reps, seed)


def iqm_estimate(scores, reps: int = REPS, seed: int = 0) -> Estimate:
    """iqm_interval, or for one seed's score the score alone (point, low and high alike): one
    seed has no interval."""
    scores = np.asarray(scores, np.float64)
    if len(scores) < 2:
        return Estimate(*[float(scores.ravel()[0])] * 3)
    return iqm_interval(scores, reps, seed)


def probability_of_improvement(x, y, reps: int = REPS, seed: int = 0) -> Estimate:
    """P(X > Y) + P(X = Y) / 2 over pairs of seeds, averaged over tasks ([seeds] or [seeds,
    tasks] each, the same tasks), and its 95 % interval from resampling X's and Y's seeds
    independently, task by task."""
    x, y = _matrix(x), _matrix(y)
    if x.shape[1] != y.shape[1]:
        raise ValueError(f"X and Y must score the same tasks, got {x.shape[1]} and {y.shape[1]}")
    tasks = x.shape[1]

    def improvement(*resampled, axis=-1):
        xs, ys = resampled[:tasks], resampled[tasks:]
        per_task = [_improvement(a, b) for a, b in zip(xs, ys)]
        return np.mean(per_task, axis=0)

    return _bootstrap(list(x.T) + list(y.T), improvement, reps, seed)


def verdict(improvement: Estimate) -> str:
    """The claim "X improves on Y", decided by the interval of P(X > Y)."""
    if improvement.low > 0.5:
        return "reproduced"
    if improvement.high < 0.5:
        return "refuted"
    return "undecided"


def _improvement(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """P(A > B) + P(A = B) / 2 over all pairs, along the last axis of each (leading axes: resamples)."""
    a, b = a[..., :, None], b[..., None, :]
    return ((a > b) + 0.5 * (a == b)).mean(axis=(-2, -1))


def _bootstrap(samples, statistic, reps: int, seed: int) -> Estimate:
    from scipy import stats

    point = float(statistic(*samples))
    result = stats.bootstrap(samples, statistic, n_resamples=reps, vectorized=True, paired=False,
                             confidence_level=CONFIDENCE, method="percentile", rng=np.random.default_rng(seed))
    low, high = result.confidence_interval
    return Estimate(point, float(low), float(high))


def _matrix(scores) -> np.ndarray:
    """[seeds, tasks]."""
    scores = np.asarray(scores, np.float64)
    if scores.ndim == 1:
        scores = scores[:, None]
    if scores.ndim != 2 or scores.shape[0] < 2 or not np.isfinite(scores).all():
        raise ValueError(f"interval estimates need finite scores of at least 2 seeds ([seeds] or [seeds, tasks]), "
                         f"got shape {scores.shape}")
    return scores


# ---- one score per seed, from a run's metrics (jtroac.read_metrics) -------------------------

def final_returns(metrics) -> dict:
    """{group: the final evaluation return of each seed}."""
    last = metrics[metrics["epoch"] == metrics["epoch"].max()]
    return {group: rows.sort_values("seed")["eval_return"].to_numpy() for group, rows in last.groupby("group", sort=False)}


def areas_under_curve(metrics) -> dict:
    """{group: each seed's area under its evaluation-return curve over env steps, divided by the
    steps it spans}: the mean return over training, which rewards learning early as well as well."""
    from scipy.integrate import trapezoid  # numpy's own needs numpy 2

    out = {}
    for group, rows in metrics.groupby("group", sort=False):
        per_seed = []
        for _, seed_rows in rows.sort_values(["seed", "env_steps"]).groupby("seed"):
            steps, returns = seed_rows["env_steps"].to_numpy(float), seed_rows["eval_return"].to_numpy(float)
            span = steps[-1] - steps[0]
            per_seed.append(trapezoid(returns, steps) / span if span > 0 else returns[-1])
        out[group] = np.asarray(per_seed)
    return out


def training_means(metrics, column: str) -> dict:
    """{group: each seed's mean of `column` over training, weighted by its exploration steps}:
    the boundary fraction and the discontinuity cost, measured at the states it explored from."""
    out = {}
    for group, rows in metrics.groupby("group", sort=False):
        per_seed = []
        for _, seed_rows in rows.groupby("seed"):
            weights = seed_rows["exploration_steps"].to_numpy(float)
            values = seed_rows[column].fillna(0).to_numpy(float)
            per_seed.append(np.average(values, weights=weights) if weights.sum() else np.nan)
        out[group] = np.asarray(per_seed)
    return out
