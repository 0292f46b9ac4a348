"""Side-by-side timing for the benchmarks: the functions compared run in turn within each round, so a slow
spell of a shared machine falls on all of them, and each gets the median of its rounds."""

from __future__ import annotations

import statistics
import time
from typing import Callable, Sequence


def median_times(fns: Sequence[Callable[[], object]], repeats: int) -> tuple[tuple[float, float], ...]:
    """(median wall seconds, median CPU seconds of this process, all its threads) of each fn over `repeats`
    rounds, the fns called in turn within a round, after one warm-up call each (compilation). Each fn must
    block until its work is done."""
    for fn in fns:
        fn()
    walls, cpus = [[] for _ in fns], [[] for _ in fns]
    for _ in range(repeats):
        for fn, wall, cpu in zip(fns, walls, cpus):
            start, start_cpu = time.perf_counter(), time.process_time()
            fn()
            wall.append(time.perf_counter() - start)
            cpu.append(time.process_time() - start_cpu)
    return tuple((statistics.median(w), statistics.median(c)) for w, c in zip(walls, cpus))
