"""The one key of the experiments' caches of trained runs (TAM's sweeps and states, history's per-task
results, under <out_dir>/cache/): a hash of what decides a cached result, of the source of the code that
makes it, and of the XLA device count (a sweep's float results depend on how its runs are batched over the
devices, so another count is another result)."""

from __future__ import annotations

import hashlib
import json
from pathlib import Path

import jax


def cache_key(decides: list, sources: tuple[Path, ...]) -> str:
    """16 hex digits of sha256 over `decides` (JSON; other values by their str), the bytes of every file
    of `sources` and jax.device_count()."""
    source = hashlib.sha256(b"".join(path.read_bytes() for path in sources)).hexdigest()
    text = json.dumps([decides, source, jax.device_count()], sort_keys=True, default=str)
    return hashlib.sha256(text.encode()).hexdigest()[:16]
