"""Side-by-side timing for the benchmarks: the functions compared run in turn within each round, so a slow
spell of a shared machine falls on all of them, and each gets the median of its rounds."""

from __future__ import annotations

import statistics
import time
from typing import Callable, Sequence


def median_times(fns: Sequence[Callable[[], object]], repeats: int) -> tuple[float, ...]:
    """Median seconds of each fn over `repeats` rounds, the fns called in turn within a round, after one
    warm-up call each (compilation). Each fn must block until its work is done."""
    for fn in fns:
        fn()
    times = [[] for _ in fns]
    for _ in range(repeats):
        for fn, fn_times in zip(fns, times):
            start = time.perf_counter()
            fn()
            fn_times.append(time.perf_counter() - start)
    return tuple(statistics.median(t) for t in times)
