"""The one key of the experiments' caches of trained runs (TAM's sweeps and states, history's per-task
results, under <out_dir>/cache/): a hash of what decides a cached result, of the source of the code that
makes it, and of the XLA device count (a sweep's float results depend on how its runs are batched over the
devices, so another count is another result); and the checksums of a data folder a run reads."""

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


def data_checksums(folder: Path) -> dict | None:
    """The sha256 of every file a data folder's meta.json lists (an AVD bundle), else of its files (GERMS
    belief pickles); None where the folder is not built yet (a runner may build it)."""
    meta = folder / "meta.json"
    if not meta.is_file():
        return None
    listed = json.loads(meta.read_text()).get("files")
    if isinstance(listed, dict):
        return {name: record.get("sha256") for name, record in sorted(listed.items())}
    return {f.name: hashlib.sha256(f.read_bytes()).hexdigest() for f in sorted(folder.iterdir())
            if f.is_file() and not f.name.startswith(".")}


def data_read(doc: dict) -> dict:
    """The sha256 of every data file a results file's run read, meta.json aside (a rebuild of the same data
    rewrites it), by data folder; {} for a file without a fingerprint."""
    return {key: {f: sha for f, sha in (files or {}).items() if f != "meta.json"}
            for key, files in doc.get("fingerprint", {}).get("data", {}).items()}


def read_other_data(doc: dict, other: dict) -> bool:
    """Did the two results files' runs read different files from a data folder both name? False where
    nothing tells (a file without a fingerprint)."""
    own, theirs = data_read(doc), data_read(other)
    return any(key in theirs and theirs[key] != files for key, files in own.items())
