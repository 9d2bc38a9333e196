"""Where the experiment harness reads and writes: the repository, its ``benchmarks/`` folder and the runs under it.

Every harness module reads these names from this module when it runs (``paths.RUNS``), so one assignment here
(as the tests make) moves every run, result file and page at once.
"""

from __future__ import annotations

from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
BENCH = ROOT / "benchmarks"
RUNS = BENCH / "runs"


def shown(path: Path) -> str:
    """A file as the result files name it: relative to the repository when inside it."""
    return str(path.relative_to(ROOT)) if path.is_relative_to(ROOT) else str(path)
