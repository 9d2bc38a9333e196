"""Statistics over a run set: rliable's interquartile mean with its bootstrap interval, the seeds that reached a
budget, and the paired curve-mean difference of two arms."""

from __future__ import annotations

import numpy as np


def finished_curves(row: dict, budget: int) -> dict[int, dict]:
    """The learning curve of each seed of an arm's result row that reached ``budget`` (environment steps), by seed;
    the seeds stopped short of it (or still training) are left out."""
    return {seed: curve for seed, curve in zip(row["seeds"], row["curves"]) if curve["env_steps"][-1] >= budget}


def iqm_with_interval(run_scores, reps: int = 2000, seed: int = 0) -> tuple[float, float | None, float | None]:
    """rliable's interquartile mean of the runs' scores and its 95% stratified-bootstrap interval over runs.

    One score per run (seed): the interval says how much the aggregate could move with other seeds,
    so with one run it is None; with few it is wide, as it should be.
    """
    from rliable import library, metrics

    scores = np.asarray(run_scores, dtype=np.float64).reshape(-1, 1)  # (runs, tasks = 1)
    point = float(metrics.aggregate_iqm(scores))
    if len(scores) < 2:
        return point, None, None
    np.random.seed(seed)  # arch's bootstrap draws from NumPy's global generator: a fixed seed, a fixed table
    _, intervals = library.get_interval_estimates({"run": scores}, lambda x: np.array([metrics.aggregate_iqm(x)]), reps=reps)
    low, high = intervals["run"][:, 0]
    return point, float(low), float(high)


def mean_interval(run_scores, reps: int = 1000, seed: int = 0) -> tuple[float, float]:
    """rliable's 95% stratified-bootstrap interval of the mean of the runs' scores (NaN, NaN below two runs)."""
    from rliable import library, metrics

    scores = np.asarray(run_scores, dtype=np.float64).reshape(-1, 1)
    if len(scores) < 2:
        return float("nan"), float("nan")
    np.random.seed(seed)  # arch's bootstrap draws from NumPy's global generator: a fixed seed, a fixed figure
    _, intervals = library.get_interval_estimates({"run": scores}, lambda x: np.array([metrics.aggregate_mean(x)]), reps=reps)
    low, high = intervals["run"][:, 0]
    return float(low), float(high)


def paired_curve_mean_difference(first: dict, second: dict, budget: int) -> tuple[list[int], float, float | None]:
    """The seeds that both arms ran to ``budget``, the mean over them of the first arm's curve mean minus the
    second's (each curve's mean over its evaluations: the area under it), and the standard error of that mean
    difference (the sample std of the per-seed differences over sqrt(n); None below two seeds): the curve-mean part
    of ``paired_test``."""
    test = paired_test(first, second, budget)
    return test["seeds"], test["curve_mean"]["difference"], test["curve_mean"]["standard_error"]


def paired_test(first: dict, second: dict, budget: int) -> dict:
    """Two arms compared seed by seed on the seeds both ran to ``budget``: for the return at the end (each seed's last
    evaluation) and the curve mean, the mean of the per-seed differences (first minus second), its standard error and
    the two-sided p-value of the paired t-test (``scipy.stats.ttest_rel``; the error and p are None below two seeds).

    Pairing by seed removes what a seed's replay and evaluation draws share across arms, which an unpaired test
    over so few seeds would count as noise."""
    from scipy import stats

    curves = [finished_curves(row, budget) for row in (first, second)]
    seeds = sorted(set(curves[0]) & set(curves[1]))
    out: dict = {"seeds": seeds}
    for metric, value in (("final", lambda c: c["mean_return"][-1]), ("curve_mean", lambda c: float(np.mean(c["mean_return"])))):
        a = np.array([value(curves[0][seed]) for seed in seeds])
        b = np.array([value(curves[1][seed]) for seed in seeds])
        differences = a - b
        row = {"difference": float(differences.mean()) if seeds else float("nan"), "standard_error": None, "t": None, "p": None}
        if len(seeds) > 1:
            test = stats.ttest_rel(a, b)
            row.update(standard_error=float(differences.std(ddof=1) / np.sqrt(len(seeds))),
                       t=float(test.statistic), p=float(test.pvalue))
        out[metric] = row
    return out
