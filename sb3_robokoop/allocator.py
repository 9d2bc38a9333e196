"""Keep the memory a CPU gradient step frees, so the next step does not fault it in again.

A CPU training step allocates and frees the same activation buffers every time (the conv
net's outputs are 1-8 MB at the CPU profile's 64 px, batch 64). glibc's malloc serves
blocks above its mmap threshold with ``mmap`` and gives them back with ``munmap``, and
trims the top of its heap once more than its trim threshold is free; the next step then
touches fresh pages, each a minor page fault the kernel zero-fills (thousands a step; the measurement is
in docs/performance.md). Raising both thresholds keeps freed blocks in the heap for reuse. The cost is memory: the process keeps its peak
heap instead of returning it between steps.

This changes the allocator of the whole process, so it is a call the training script
makes (``zoo_scripts/train.py``), not something importing the package does.
"""

from __future__ import annotations

import ctypes
import ctypes.util

#: glibc's ``mallopt`` parameters (malloc.h).
M_TRIM_THRESHOLD = -1
M_MMAP_THRESHOLD = -3
#: The largest mmap threshold glibc accepts on 64-bit systems (HEAP_MAX_SIZE / 2); larger blocks still use mmap.
MAX_MMAP_THRESHOLD = 32 * 1024 * 1024
#: Freed memory at the top of the heap beyond which glibc gives it back to the system (``mallopt`` takes an int).
TRIM_THRESHOLD = 1024 ** 3


def retain_freed_memory() -> bool:
    """Set glibc's mmap threshold to 32 MiB and its trim threshold to 1 GiB; False where malloc is not glibc's.

    Equivalent to starting the process with ``MALLOC_MMAP_THRESHOLD_=33554432 MALLOC_TRIM_THRESHOLD_=1073741824``.
    """
    name = ctypes.util.find_library("c")
    if name is None:
        return False
    try:
        mallopt = ctypes.CDLL(name).mallopt
    except (OSError, AttributeError):  # not glibc (musl, macOS, Windows): nothing to tune
        return False
    mallopt.argtypes, mallopt.restype = [ctypes.c_int, ctypes.c_int], ctypes.c_int
    return bool(mallopt(M_MMAP_THRESHOLD, MAX_MMAP_THRESHOLD)) and bool(mallopt(M_TRIM_THRESHOLD, TRIM_THRESHOLD))
