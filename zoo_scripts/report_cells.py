"""The cells of the benchmark pages, shared by their sections: a result file by experiment, each seed's final return
at a budget (the seeds stopped short of it apart), and the score, IQM and budget cells built from them."""

from __future__ import annotations

import json
import subprocess
from pathlib import Path

import numpy as np

from zoo_scripts import paths
from zoo_scripts.registry import BENCHMARK_TASK
from zoo_scripts.run_statistics import iqm_with_interval


def git_last_commit(path: Path) -> str:
    out = subprocess.run(["git", "log", "-1", "--format=%h", "--", str(path.relative_to(paths.ROOT))], cwd=paths.ROOT,
                         capture_output=True, text=True)
    return out.stdout.strip() if out.returncode == 0 else ""


def load_result(name: str) -> dict | None:
    """The benchmark task's result file of experiment ``name``, None before its first run."""

    path = paths.BENCH / f"{name}_{BENCHMARK_TASK}.json"
    return json.loads(path.read_text()) if path.exists() else None


def finals(row: dict, budget: int) -> tuple[list[float], list[tuple[int, float]]]:
    """Each seed's last evaluation: the returns of the seeds that reached ``budget``, and ``(env steps, return)`` of
    those stopped short of it (or still training)."""
    finished, stopped = [], []
    for curve in row["curves"]:
        steps, value = curve["env_steps"][-1], curve["mean_return"][-1]
        (finished.append(value) if steps >= budget else stopped.append((steps, value)))
    return finished, stopped


def score(row: dict, budget: int) -> str:
    """Mean ± population std of the seeds that reached ``budget``; a seed stopped short of it is shown apart with the
    steps it reached, never averaged in."""
    finished, stopped = finals(row, budget)
    parts = []
    if finished:
        parts.append(f"{np.mean(finished):.1f} ± {np.std(finished):.1f}" if len(finished) > 1 else f"{finished[0]:.1f} (1 seed)")
    if stopped:
        parts.append("stopped: " + ", ".join(f"{value:.1f} at {steps // 1000}k" for steps, value in stopped))
    return "; ".join(parts)


def reached(row: dict, budget: int, note: str = " (stopped or running)") -> str:
    """The budget, or the steps each seed reached followed by ``note`` where one fell short of it."""
    steps = row["final_env_steps"]
    if min(steps) >= budget:
        return f"{budget // 1000}k"
    return ", ".join(f"{s // 1000}k" for s in steps) + note


def iqm_cell(row: dict, budget: int) -> str:
    """IQM with its 95% bootstrap interval over the seeds that reached ``budget`` (empty if none has)."""

    finished, _ = finals(row, budget)
    if not finished:
        return ""
    point, low, high = iqm_with_interval(finished)
    return f"{point:.1f}" + ("" if low is None else f" [{low:.1f}, {high:.1f}]")


def seeds_text(count: int) -> str:
    return f"{count} seed{'s' if count > 1 else ''}"
