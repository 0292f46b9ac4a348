"""Compare two results folders row by row, per-seed value by value: what `aodjax compare` prints.

Every results/<experiment>.json of the first folder (bench.json and seed slices aside) is matched with the
file of the same name in the second; rows are matched by what they are about (aodjax.results.row_key) and
their per_seed lists compared element by element (NaN equals NaN). Published numbers, timings and versions
are not compared: they are not results of the run.
"""

from __future__ import annotations

import math
from pathlib import Path

from aodjax.results import read_experiment, row_key


def results_files(folder: Path) -> dict[str, Path]:
    return {p.name: p for p in sorted(folder.glob("*.json")) if p.name != "bench.json" and ".slice-" not in p.name}


def _same(a: float, b: float, rtol: float) -> bool:
    if math.isnan(a) or math.isnan(b):
        return math.isnan(a) and math.isnan(b)
    return a == b or abs(a - b) <= rtol * max(abs(a), abs(b))


def _describe(key: tuple) -> str:
    return ", ".join(f"{k}={v}" for k, v in key)


def compare_files(before: Path, after: Path, rtol: float = 0.0) -> list[str]:
    """One line per difference between the rows of two results files; empty when every per_seed value agrees."""
    rows_before = {row_key(r): r for r in read_experiment(before)["rows"]}
    rows_after = {row_key(r): r for r in read_experiment(after)["rows"]}
    lines = [f"{after.name}: row only in {before.parent}: {_describe(k)}" for k in rows_before if k not in rows_after]
    lines += [f"{after.name}: row only in {after.parent}: {_describe(k)}" for k in rows_after if k not in rows_before]
    for key, old in rows_before.items():
        new = rows_after.get(key)
        if new is None:
            continue
        a, b = old.get("per_seed", []), new.get("per_seed", [])
        if len(a) != len(b):
            lines.append(f"{after.name}: {_describe(key)}: {len(a)} seeds, then {len(b)}")
            continue
        changed = [i for i, (x, y) in enumerate(zip(a, b)) if not _same(float(x), float(y), rtol)]
        if changed:
            i = changed[0]
            lines.append(f"{after.name}: {_describe(key)}: {len(changed)} of {len(a)} seeds differ "
                         f"(seed {i}: {a[i]!r} -> {b[i]!r})")
    return lines


def compare_folders(before: str | Path, after: str | Path, rtol: float = 0.0,
                    names: list[str] | None = None) -> tuple[list[str], int]:
    """(differences, number of files compared) between two results folders; `names` limits the files
    (experiment names, e.g. tam_table3) to those, which must then be in both folders."""
    before, after = Path(before), Path(after)
    for folder in (before, after):
        if not folder.is_dir():
            raise FileNotFoundError(f"{folder}: no such results folder")
    old, new = results_files(before), results_files(after)
    wanted = sorted(old) if names is None else [f"{n.removesuffix('.json')}.json" for n in names]
    lines = []
    for name in wanted:
        if name not in old:
            raise FileNotFoundError(f"{before / name}: no such results file")
        if name not in new:
            lines.append(f"{name}: missing in {after}")
            continue
        lines += compare_files(old[name], new[name], rtol)
    if names is None:
        lines += [f"{name}: only in {after}" for name in sorted(set(new) - set(old))]
    return lines, len(wanted)
