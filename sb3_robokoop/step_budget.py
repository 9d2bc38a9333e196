"""Where a gradient step's time and arithmetic go: named parts, timed and FLOP-counted on request.

``RoboKoop``'s gradient step marks each of its parts (replay sampling, cropping, the encoder forward,
the key-encoder passes, each loss's backward, each Adam, the LQR solve, the EMAs) with ``part(name)``.
Outside a ``StepBudget`` that mark is a shared no-op context, so training pays nothing for it. Inside
``with StepBudget() as budget:`` every part's wall time is added up per name, and with
``count_flops=True`` the matmul and convolution FLOPs of each part are counted too, by
``torch.utils.flop_counter.FlopCounterMode`` (forward and backward; element-wise operations are not
counted). ``benchmark_compute.py --parts`` turns the totals into the step's budget table.

Parts do not nest: a part opened inside another is not recorded (its time stays with the outer one).
"""

from __future__ import annotations

import contextlib
import time
from collections import defaultdict

from torch.utils.flop_counter import FlopCounterMode

_active: StepBudget | None = None
_NO_OP = contextlib.nullcontext()


class StepBudget:
    """Seconds and FLOPs per named part of every step run inside it (totals over the steps; ``calls`` counts them).

    :param count_flops: also count each part's matmul and convolution FLOPs (slower: time only without it).
    """

    def __init__(self, count_flops: bool = False) -> None:
        self.count_flops = count_flops
        self.seconds: dict[str, float] = defaultdict(float)
        self.flops: dict[str, int] = defaultdict(int)
        self.calls: dict[str, int] = defaultdict(int)
        self._open: str | None = None

    def __enter__(self) -> StepBudget:
        global _active
        if _active is not None:
            raise RuntimeError("a StepBudget is already recording; budgets do not nest")
        _active = self
        return self

    def __exit__(self, *exc) -> None:
        global _active
        _active = None

    @contextlib.contextmanager
    def _record(self, name: str):
        if self._open is not None:  # nested: the outer part keeps the time
            yield
            return
        self._open = name
        counter = FlopCounterMode(display=False) if self.count_flops else _NO_OP
        start = time.perf_counter()
        try:
            with counter:
                yield
        finally:
            self.seconds[name] += time.perf_counter() - start
            self.calls[name] += 1
            if self.count_flops:
                self.flops[name] += counter.get_total_flops()
            self._open = None


def part(name: str):
    """A context that books its block to ``name`` in the active ``StepBudget`` (a no-op when none is active).

    :param name: the part's name in the budget's table.
    """
    return _NO_OP if _active is None else _active._record(name)
