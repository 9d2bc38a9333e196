"""Medians of repeated timings, the benchmarks' one way of timing code (wall clock, ``time.perf_counter``)."""

from __future__ import annotations

import time

import numpy as np


def median_time(fn, repeats: int, warmup: int = 2) -> float:
    """Median seconds of ``repeats`` calls of ``fn`` after ``warmup`` untimed ones."""
    for _ in range(warmup):
        fn()
    times = []
    for _ in range(repeats):
        start = time.perf_counter()
        fn()
        times.append(time.perf_counter() - start)
    return float(np.median(times))


def interleaved_medians(candidates: dict, repeats: int) -> dict[str, float]:
    """Median seconds of each callable, run in turn ``repeats`` times (after one warm-up round each), so that a shared
    machine's drift falls on all of them alike; a callable that returns a float has timed itself (its set-up left out)."""
    times: dict[str, list[float]] = {name: [] for name in candidates}
    for round_ in range(repeats + 1):
        for name, fn in candidates.items():
            start = time.perf_counter()
            timed = fn()
            if round_:
                times[name].append(timed if isinstance(timed, float) else time.perf_counter() - start)
    return {name: float(np.median(values)) for name, values in times.items()}
