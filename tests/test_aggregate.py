"""The five-task aggregate: DrQ-normalised scores through rliable, and the per-task paired differences."""

import numpy as np
import pytest

from zoo_scripts import aggregate
from zoo_scripts.registry import PUBLISHED_100K


def _row(finals, curve_means=None, budget=100_000, stopped=()):
    """A result row of seeds 0.. whose last evaluation is each final (at the budget, except the seeds in ``stopped``)."""
    curves = []
    for seed, final in enumerate(finals):
        first = 2 * (curve_means[seed] if curve_means else final) - final  # two points whose mean is the curve mean
        curves.append({"env_steps": [budget // 2, budget // 2 if seed in stopped else budget], "mean_return": [first, final]})
    return {"seeds": list(range(len(finals))), "curves": curves}


def test_the_aggregate_normalises_by_drq_and_takes_as_many_runs_of_each_task():
    from rliable import metrics

    results = {
        "cartpole-swingup": {"env_steps": 100_000, "results": {"robokoop": _row([800.0, 700.0, 760.0]),
                                                                "contrastive": _row([600.0, 500.0, 580.0])}},
        "reacher-easy": {"env_steps": 100_000, "results": {"robokoop": _row([900.0, 100.0, 50.0], stopped=(2,)),
                                                            "contrastive": _row([300.0, 200.0])}},
    }
    out = aggregate.aggregate(results, reps=200)
    assert out["tasks"] == ["cartpole-swingup", "reacher-easy"] and out["runs_per_task"] == 2  # reacher's seed 2 stopped
    drq = np.array([PUBLISHED_100K[task]["DrQ (its paper)"][0] for task in out["tasks"]])
    robokoop = np.array([[800.0, 900.0], [700.0, 100.0]]) / drq  # (runs, tasks), by hand
    contrastive = np.array([[600.0, 300.0], [500.0, 200.0]]) / drq
    assert out["robokoop"]["iqm"] == pytest.approx(metrics.aggregate_iqm(robokoop))
    assert out["contrastive"]["mean"] == pytest.approx(contrastive.mean())
    low, high = out["robokoop"]["mean_ci95"]
    assert low <= robokoop.mean() <= high
    # per task, P(X > Y) over the runs, averaged over the tasks: cartpole 1.0; reacher 900 beats both, 100 neither
    assert out["probability_of_improvement"] == pytest.approx((1.0 + 0.5) / 2)
    cartpole = out["per_task"]["cartpole-swingup"]
    assert cartpole["seeds"] == [0, 1, 2] and cartpole["curve_mean_difference"] == pytest.approx(np.mean([200.0, 200.0, 180.0]))


def test_a_task_with_one_run_of_an_arm_stays_out_of_the_aggregate_and_keeps_its_paired_row():
    """One run of cheetah's contrastive arm would bring every task down to one run, whose bootstrap interval has no
    width: the aggregate keeps cartpole's two runs and lists cheetah per task only."""
    results = {
        "cartpole-swingup": {"env_steps": 100_000, "results": {"robokoop": _row([800.0, 700.0]),
                                                                "contrastive": _row([600.0, 500.0])}},
        "cheetah-run": {"env_steps": 100_000, "results": {"robokoop": _row([230.0, 240.0]), "contrastive": _row([270.0])}},
    }
    out = aggregate.aggregate(results, reps=200)
    assert out["tasks"] == ["cartpole-swingup"] and out["runs_per_task"] == 2
    low, high = out["robokoop"]["mean_ci95"]
    assert low < high
    assert out["per_task"]["cheetah-run"]["seeds"] == [0] and out["per_task"]["cheetah-run"]["curve_mean_difference"] == -40.0


def test_no_task_with_both_arms_at_the_budget_gives_no_aggregate():
    results = {"reacher-easy": {"env_steps": 100_000, "results": {"robokoop": _row([400.0], stopped=(0,)),
                                                                   "contrastive": _row([300.0])}}}
    out = aggregate.aggregate(results, reps=50)
    assert out["tasks"] == [] and "robokoop" not in out
    assert out["per_task"]["reacher-easy"]["seeds"] == []


def test_the_mean_interval_is_scipys_percentile_bootstrap_of_the_mean():
    """rliable's stratified bootstrap of one task's runs against SciPy's percentile bootstrap of the mean. Both draw
    their resamples from NumPy's ``RandomState(0)`` here (arch from the global one that ``mean_interval`` seeds), so
    the intervals agree to rounding."""
    from scipy import stats

    from zoo_scripts.run_statistics import mean_interval

    scores = np.random.default_rng(3).normal(500.0, 100.0, 40)
    low, high = mean_interval(scores, reps=4000)
    reference = stats.bootstrap((scores,), np.mean, n_resamples=4000, method="percentile", random_state=0).confidence_interval
    assert (low, high) == pytest.approx((reference.low, reference.high), rel=1e-9)
    assert low < scores.mean() < high
    assert np.isnan(mean_interval([1.0])).all()
