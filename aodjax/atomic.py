"""Atomic writers: everything goes to a temporary file (or folder) in the target's folder and is renamed onto
the target when complete, so that a reader never sees half a file and a failed write leaves no debris."""

from __future__ import annotations

import contextlib
import json
import math
import os
import shutil
import tempfile
from pathlib import Path
from typing import BinaryIO, Iterator

import numpy as np


@contextlib.contextmanager
def _temporary_file(path: Path) -> Iterator[Path]:
    """An empty temporary file beside `path`: renamed onto it when the block ends, removed if it raises."""
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=path.name, suffix=".tmp")
    os.close(fd)
    try:
        yield Path(tmp)
        os.chmod(tmp, 0o644)  # mkstemp makes owner-only files; data and results are meant to be shared
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise


@contextlib.contextmanager
def atomic_file(path: str | os.PathLike) -> Iterator[BinaryIO]:
    """A binary file to write `path` through: renamed onto it when the block ends, removed if it raises."""
    with _temporary_file(Path(path)) as tmp, open(tmp, "wb") as f:
        yield f


@contextlib.contextmanager
def atomic_memmap(path: str | os.PathLike, dtype, shape: tuple[int, ...]) -> Iterator[np.memmap]:
    """A writable .npy memmap of `dtype` and `shape` to fill in place: flushed and renamed onto `path` when the
    block ends, removed if it raises (for arrays too large to build in memory first)."""
    with _temporary_file(Path(path)) as tmp:
        array = np.lib.format.open_memmap(tmp, mode="w+", dtype=dtype, shape=shape)
        yield array
        array.flush()


@contextlib.contextmanager
def atomic_directory(path: str | os.PathLike) -> Iterator[Path]:
    """A hidden temporary folder `.<name>.<random>.tmp` beside `path` to fill: renamed onto `path` when the
    block ends (replace_directory: a previous folder there is replaced), removed if it raises."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp"))
    try:
        os.chmod(tmp, 0o755)  # mkdtemp makes it private; the folder is for everyone
        yield tmp
        replace_directory(tmp, path)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise


def replace_directory(folder: str | os.PathLike, target: str | os.PathLike) -> None:
    """Rename the finished `folder` onto `target`. A folder cannot be renamed onto a non-empty one, so a
    previous target is first moved aside to `.<name>.old` and removed after; a kill between the two renames
    leaves it there for restore_directory."""
    target = Path(target)
    if target.exists():
        aside = _aside(target)
        shutil.rmtree(aside, ignore_errors=True)
        os.replace(target, aside)
        os.replace(folder, target)
        shutil.rmtree(aside, ignore_errors=True)
    else:
        os.replace(folder, target)


def restore_directory(target: str | os.PathLike) -> None:
    """Put back the previous `target` that a kill between replace_directory's two renames left aside."""
    target, aside = Path(target), _aside(Path(target))
    if not target.exists() and aside.is_dir():
        os.replace(aside, target)


def _aside(target: Path) -> Path:
    return target.with_name(f".{target.name}.old")


def write_bytes_atomic(path: str | os.PathLike, data: bytes) -> None:
    with atomic_file(path) as f:
        f.write(data)


def write_text_atomic(path: str | os.PathLike, text: str) -> None:
    write_bytes_atomic(path, text.encode())


def write_json_atomic(path: str | os.PathLike, obj) -> None:
    """Strict JSON (what any parser reads): a non-finite number (NaN: no success, one seed) becomes null."""
    write_text_atomic(path, json.dumps(_finite_or_null(obj), indent=2, allow_nan=False) + "\n")


def save_npz_atomic(path: str | os.PathLike, **arrays: np.ndarray) -> None:
    with atomic_file(path) as f:
        np.savez(f, **arrays)


def save_npy_atomic(path: str | os.PathLike, array: np.ndarray) -> None:
    with atomic_file(path) as f:
        np.save(f, array)


def _finite_or_null(obj):
    if isinstance(obj, dict):
        return {k: _finite_or_null(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_finite_or_null(v) for v in obj]
    if isinstance(obj, float) and not math.isfinite(obj):
        return None
    return obj
