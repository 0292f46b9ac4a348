"""Results files (docs/results.md: results/<experiment>.json, results/bench.json) and seed statistics."""

from __future__ import annotations

import datetime

import io
import json
import os
import platform
from pathlib import Path

import numpy as np
from scipy import stats

from aodjax.atomic import write_bytes_atomic, write_json_atomic
from aodjax.textfile import read_text

RESULTS_DIR = Path(os.environ.get("AODJAX_RESULTS", "results"))


def mean_ci95(per_seed) -> tuple[float, float]:
    """Mean and half-width of the 95% Student-t interval over seeds (NaNs, e.g. AS with no success, dropped)."""
    x = np.asarray(per_seed, np.float64).ravel()
    x = x[np.isfinite(x)]
    if x.size == 0:
        return float("nan"), float("nan")
    if x.size == 1:
        return float(x[0]), float("nan")
    half = stats.t.ppf(0.975, x.size - 1) * x.std(ddof=1) / np.sqrt(x.size)
    return float(x.mean()), float(half)


def paired_difference(per_seed_a, per_seed_b) -> tuple[float, float, int]:
    """Mean of a - b over the seeds both score (same seed, same position), the 95% Student-t half-width
    of that mean, and the number of pairs: the paired comparison of two methods trained on the same seeds."""
    a = np.asarray(per_seed_a, np.float64).ravel()
    b = np.asarray(per_seed_b, np.float64).ravel()
    if a.shape != b.shape:
        raise ValueError(f"paired seeds: {a.size} values against {b.size}")
    difference = a - b
    mean, half = mean_ci95(difference)
    return mean, half, int(np.isfinite(difference).sum())


def row(method: str, metric: str, per_seed, **where) -> dict:
    """One results row: where = scan="Home_001_2" | arm="left", optionally step=k."""
    mean, ci = mean_ci95(per_seed)
    values = [float(v) for v in np.asarray(per_seed, np.float64).ravel()]
    return {"method": method, **where, "metric": metric, "mean": mean, "ci95": ci,
            "n": int(np.isfinite(values).sum()), "per_seed": values}


STATISTICS = ("mean", "ci95", "n", "per_seed")


def row_key(r: dict) -> tuple:
    """What a row is about (method, metric, scan, step, ...): everything but its statistics, hashable."""
    return tuple(sorted((k, json.dumps(v)) for k, v in r.items() if k not in STATISTICS))


def versions() -> dict:
    import flax
    import jax
    import optax

    import aodjax
    return {"aodjax": aodjax.__version__, "jax": jax.__version__, "flax": flax.__version__,
            "optax": optax.__version__, "numpy": np.__version__, "python": platform.python_version()}


def code_commit() -> str | None:
    """The git commit of the checkout aodjax runs from (None outside a git checkout)."""
    import subprocess
    try:
        out = subprocess.run(["git", "rev-parse", "--short=12", "HEAD"], cwd=Path(__file__).parent,
                             capture_output=True, text=True, timeout=10)
    except (OSError, subprocess.TimeoutExpired):
        return None
    return (out.stdout.strip() or None) if out.returncode == 0 else None


def write_experiment(name: str, payload: dict, results_dir: str | os.PathLike | None = None) -> Path:
    """results/<name>.json, atomically; payload holds paper, reproduces, dataset, backbone, seeds, rows, published;
    the file records the versions, the code's commit and when it was written (UTC)."""
    out = Path(results_dir or RESULTS_DIR) / f"{name}.json"
    doc = {"experiment": name, **payload}
    doc.setdefault("versions", versions())
    doc.setdefault("code_commit", code_commit())
    doc.setdefault("written", datetime.datetime.now(datetime.timezone.utc).strftime("%Y-%m-%d %H:%M UTC"))
    write_json_atomic(out, doc)
    return out


def save_figure(figure, path: str | os.PathLike, dpi: int) -> Path:
    """A matplotlib figure as a PNG, written atomically (a report never links half a plot); closes it."""
    import matplotlib.pyplot as plt
    buffer = io.BytesIO()
    figure.savefig(buffer, format="png", dpi=dpi)
    plt.close(figure)
    write_bytes_atomic(path, buffer.getvalue())
    return Path(path)


class ResultsError(ValueError):
    """A results file that cannot be read: not JSON, truncated, or without the fields of docs/results.md."""


ROW_KEYS = ("method", "metric", "mean", "ci95", "n", "per_seed")


def read_json(path: str | os.PathLike):
    """The JSON document of a results or bench file; ResultsError (one line naming the file) if it is not JSON."""
    try:
        return json.loads(read_text(path))
    except json.JSONDecodeError as e:
        raise ResultsError(f"{path}: not JSON (line {e.lineno}, column {e.colno}: {e.msg}); truncated?") from None


def read_experiment(path: str | os.PathLike) -> dict:
    """A results/<experiment>.json as written, with the rows' nulls (non-finite statistics,
    write_json_atomic) back as NaN, so that a report computes and formats them as numbers.
    ResultsError (one line naming the file and the entry) on a file that is not one."""
    doc = read_json(path)
    if not isinstance(doc, dict) or not isinstance(doc.get("rows"), list):
        raise ResultsError(f"{path}: not an aodjax results file (no list of rows)")
    for i, r in enumerate(doc["rows"]):
        missing = [k for k in ROW_KEYS if not isinstance(r, dict) or k not in r]
        if missing:
            raise ResultsError(f"{path}: rows[{i}]: missing {missing[0]!r}")
        if not isinstance(r["per_seed"], list):
            raise ResultsError(f"{path}: rows[{i}]: per_seed is not a list")
    nan = lambda v: float("nan") if v is None else v  # noqa: E731
    doc["rows"] = [{k: [nan(x) for x in v] if isinstance(v, list) else nan(v) for k, v in r.items()}
                   for r in doc.get("rows", [])]
    return doc


def machine() -> dict:
    import jax
    cpu = platform.processor() or platform.machine()
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                cpu = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    # the XLA device and process counts differ between entries: each entry records its own
    return {"cpu": cpu, "cores": os.cpu_count(), "platform": jax.default_backend()}


def record_bench(name: str, ours: float, reference: float | None, unit: str, reference_is: str,
                 target: float | None, results_dir: str | os.PathLike | None = None, *, devices: int,
                 processes: int = 1, reference_processes: int | None = None, **extra) -> dict:
    """Merge one entry into results/bench.json (replacing an entry of the same name), atomically.

    ratio = ours / reference, both measured in the same run; for times pass rates (1 / time) so that
    higher stays better. devices and processes: the XLA devices and processes ours ran on;
    reference_processes: the reference's processes at once. The machine's 1-, 5- and 15-minute load
    averages at the time of recording go with the entry."""
    path = Path(results_dir or RESULTS_DIR) / "bench.json"
    doc = {"machine": machine(), "entries": []}
    if path.is_file():
        try:
            doc["entries"] = json.loads(path.read_text())["entries"]
        except (ValueError, KeyError):
            pass
    ratio = float(ours) / float(reference) if reference else None
    entry = {"name": name, "ours": float(ours), "reference": None if reference is None else float(reference),
             "unit": unit, "reference_is": reference_is, "ratio": ratio, "target": target, "devices": devices,
             "processes": processes, "reference_processes": reference_processes,
             "load_avg": [round(x, 2) for x in os.getloadavg()], **extra}
    doc["entries"] = [e for e in doc["entries"] if e.get("name") != name] + [entry]
    write_json_atomic(path, doc)
    return entry
