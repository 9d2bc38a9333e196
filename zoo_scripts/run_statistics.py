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
    difference (the sample std of the per-seed differences over sqrt(n); None below two seeds)."""
    a, b = ({seed: float(np.mean(curve["mean_return"])) for seed, curve in finished_curves(row, budget).items()}
            for row in (first, second))
    seeds = sorted(set(a) & set(b))
    if not seeds:
        return [], float("nan"), None
    differences = np.array([a[seed] - b[seed] for seed in seeds])
    error = float(differences.std(ddof=1) / np.sqrt(len(seeds))) if len(seeds) > 1 else None
    return seeds, float(differences.mean()), error


