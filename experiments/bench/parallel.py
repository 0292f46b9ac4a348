"""Fair references: a plain-Python, NumPy or PyTorch reference gets the whole machine, as a user with N cores
would run it, N processes at once (one per core), each doing its share of the work.

`ReferencePool` starts N copies of `python -m <module> --serve-reference <name> <args...> <index>`; each
builds its inputs once (untimed), prints a "ready" line, then for every "go" line on its stdin does one
share of the work and prints the perf_counter span it took, its own CPU seconds and the items it did
(`serve`). A round tells every process "go" back to back and waits for all of them: its wall time is the
span from the first start to the last end (perf_counter is the system's monotonic clock, one for every
process), its CPU time the sum of the processes'. Rates per wall second and per CPU second follow.
"""

from __future__ import annotations

import dataclasses
import json
import os
import subprocess
import sys
import time
from typing import Callable, Sequence

# One BLAS / OpenMP thread per process: N processes of one thread fill N cores.
ONE_THREAD = {k: "1" for k in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS")}


@dataclasses.dataclass(frozen=True)
class Round:
    wall: float        # seconds, first start to last end over the processes
    cpu: float         # CPU seconds, summed over the processes
    items: int         # work items done, summed over the processes

    @property
    def per_s(self) -> float:
        return self.items / self.wall

    @property
    def per_cpu_s(self) -> float:
        return self.items / self.cpu


def serve(work: Callable[[], int]) -> None:
    """The served side of a ReferencePool (see the module docstring); `work()` returns the items it did."""
    print(json.dumps({"ready": True}), flush=True)
    for _ in sys.stdin:
        start, start_cpu = time.perf_counter(), time.process_time()
        items = work()
        end, cpu = time.perf_counter(), time.process_time() - start_cpu
        print(json.dumps({"start": start, "end": end, "cpu": cpu, "items": int(items)}), flush=True)


class ReferencePool:
    """N served reference processes (module docstring); a context manager."""

    def __init__(self, module: str, name: str, processes: int, args: Sequence[str] = (), env: dict | None = None):
        self.processes = processes
        command = [sys.executable, "-m", module, "--serve-reference", name, *map(str, args)]
        environment = {**os.environ, **ONE_THREAD, **(env or {})}
        self.children = [subprocess.Popen(command + [str(i)], env=environment, stdin=subprocess.PIPE,
                                          stdout=subprocess.PIPE, text=True) for i in range(processes)]
        self.label = f"{module} {name}"
        for child in self.children:
            self._read(child)

    def _read(self, child) -> dict:
        line = child.stdout.readline()
        if not line:
            raise RuntimeError(f"{self.label}: a reference process exited (status {child.wait()})")
        return json.loads(line)

    def round(self) -> Round:
        for child in self.children:
            child.stdin.write("go\n")
            child.stdin.flush()
        done = [self._read(child) for child in self.children]
        return Round(wall=max(d["end"] for d in done) - min(d["start"] for d in done),
                     cpu=sum(d["cpu"] for d in done), items=sum(d["items"] for d in done))

    def close(self) -> None:
        for child in self.children:
            child.stdin.close()
        for child in self.children:
            if child.wait(timeout=120) != 0:
                raise RuntimeError(f"{self.label}: a reference process failed (status {child.returncode})")

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        if exc[0] is None:
            self.close()
        else:
            for child in self.children:
                child.kill()


def cores() -> int:
    """The cores this process may run on (the machine's, unless an affinity mask narrows them)."""
    return len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count()
