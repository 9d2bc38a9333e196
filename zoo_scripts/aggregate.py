"""RoboKoop against contrastive-only over the paper's five tasks, with rliable's aggregate statistics.

Each task's score is the return at the budget divided by DrQ's published 100k figure for that task (1.0 = DrQ's
level), so tasks of different return scales weigh alike. rliable's stratified bootstrap wants the same number of
runs on every task: the aggregate takes the first ``runs_per_task`` seeds that reached the budget on each task, the
fewest any task and arm has, and says how many. A task enters it with ``MIN_RUNS`` such seeds of each arm: the
bootstrap resamples each task's runs, and one run gives an interval of no width. Per task it also gives the paired
curve-mean difference of the two arms (``run_statistics.paired_curve_mean_difference``), which uses each task's own seeds.

    python zoo_scripts/experiments.py report   # writes BENCHMARKS.md's "Across tasks" section
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from zoo_scripts import paths
from zoo_scripts.registry import PUBLISHED_100K
from zoo_scripts.run_statistics import finished_curves, paired_curve_mean_difference

TASKS = ("cartpole-swingup", "reacher-easy", "walker-walk", "cheetah-run", "ball_in_cup-catch")
ARMS = ("robokoop", "contrastive")
#: The reference each task's return is divided by.
NORMALISER = "DrQ (its paper)"
#: The seeds at the budget each arm needs on a task for the task to enter the aggregate.
MIN_RUNS = 2


def finals_at_budget(row: dict, budget: int) -> dict[int, float]:
    """Each seed's return at its last evaluation, for the seeds that reached ``budget``."""
    return {seed: curve["mean_return"][-1] for seed, curve in finished_curves(row, budget).items()}


def task_results(bench: Path | None = None, arms: tuple[str, ...] = ARMS) -> dict[str, dict]:
    """The sample-efficiency result file of each task that has all of ``arms`` (default: both compared arms), by task,
    from ``bench`` (default: the repository's ``benchmarks/``)."""
    bench = paths.BENCH if bench is None else bench
    out = {}
    for task in TASKS:
        path = bench / f"sample_efficiency_{task}.json"
        if path.exists():
            data = json.loads(path.read_text())
            if all(arm in data["results"] for arm in arms):
                out[task] = data
    return out


def aggregate(results: dict[str, dict], reps: int = 2000, seed: int = 0) -> dict:
    """IQM and mean of the DrQ-normalised scores per arm with 95% stratified-bootstrap intervals, and the probability
    that robokoop improves on contrastive-only with its interval, over the tasks where both arms have ``MIN_RUNS``
    seeds at the budget (``runs_per_task`` of each); and per task the paired curve-mean difference."""
    from rliable import library, metrics

    finals = {task: {arm: finals_at_budget(data["results"][arm], data["env_steps"]) for arm in ARMS}
              for task, data in results.items()}
    tasks = [task for task in results if all(len(finals[task][arm]) >= MIN_RUNS for arm in ARMS)]
    runs = min((len(finals[task][arm]) for task in tasks for arm in ARMS), default=0)
    out: dict = {"normaliser": NORMALISER, "tasks": tasks, "runs_per_task": runs, "per_task": {}}
    for task, data in results.items():
        seeds, difference, error = paired_curve_mean_difference(data["results"]["robokoop"], data["results"]["contrastive"],
                                                                 data["env_steps"])
        out["per_task"][task] = {"seeds": seeds, "curve_mean_difference": difference, "standard_error": error,
                                 **{f"{arm}_finals": finals[task][arm] for arm in ARMS}}
    if not tasks:
        return out
    reference = np.array([PUBLISHED_100K[task][NORMALISER][0] for task in tasks])
    first = {task: {arm: [finals[task][arm][s] for s in sorted(finals[task][arm])[:runs]] for arm in ARMS} for task in tasks}
    scores = {arm: np.array([first[task][arm] for task in tasks]).T / reference for arm in ARMS}  # (runs, tasks)
    np.random.seed(seed)  # arch's bootstrap draws from NumPy's global generator: a fixed seed, a fixed table
    points, intervals = library.get_interval_estimates(
        scores, lambda x: np.array([metrics.aggregate_iqm(x), metrics.aggregate_mean(x)]), reps=reps)
    for arm in ARMS:
        out[arm] = {"iqm": float(points[arm][0]), "iqm_ci95": [float(v) for v in intervals[arm][:, 0]],
                    "mean": float(points[arm][1]), "mean_ci95": [float(v) for v in intervals[arm][:, 1]]}
    pair = {"robokoop,contrastive": (scores["robokoop"], scores["contrastive"])}
    np.random.seed(seed)
    improvement, interval = library.get_interval_estimates(pair, metrics.probability_of_improvement, reps=reps)
    out["probability_of_improvement"] = float(improvement["robokoop,contrastive"])
    out["probability_of_improvement_ci95"] = [float(v) for v in interval["robokoop,contrastive"].ravel()]
    return out
