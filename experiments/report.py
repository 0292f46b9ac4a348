"""results/report.md: a header saying what produced the numbers, then one section per paper."""

from __future__ import annotations

import datetime
import json
from pathlib import Path

from aodjax.atomic import write_text_atomic
from aodjax.results import ResultsError, machine, read_experiment, versions
from aodjax.textfile import read_text
from experiments.germs.report import report_section as germs_section
from experiments.history.report import report_section as history_section
from experiments.tam.report import report_section as tam_section

PAPER_TITLES = {
    "TAM": "TAM: DQN active object detection with a training algorithm based on memory (Liu et al. 2023)",
    "history": "History-based active object detection network (Ye et al.)",
    "GERMS": "Deep Q-learning for active object recognition on GERMS (Malmir et al. 2015)",
}
REPORT_SECTIONS = {"TAM": tam_section, "history": history_section, "GERMS": germs_section}


def _results(results_dir: Path) -> list[dict]:
    """Every results file of the folder; a damaged one is an error naming it (never a section without it)."""
    return [read_experiment(path) for path in sorted(results_dir.glob("*.json"))
            if path.name != "bench.json" and ".slice-" not in path.name]


def _bench(path: Path) -> dict:
    try:
        doc = json.loads(read_text(path))
    except json.JSONDecodeError as e:
        raise ResultsError(f"{path}: not JSON (line {e.lineno}, column {e.colno}: {e.msg}); truncated?") from None
    if not isinstance(doc, dict) or not isinstance(doc.get("entries"), list):
        raise ResultsError(f"{path}: not a bench file (no \"entries\" list)")
    return doc


def header(results_dir: Path, data_metas: dict[str, dict]) -> str:
    docs = _results(results_dir)
    lines = [
        "# aodjax results",
        "",
        f"Generated {datetime.datetime.now(datetime.timezone.utc):%Y-%m-%d %H:%M UTC}. Every number is a mean "
        "over independently trained seeds with the half-width of its 95% Student-t interval; published "
        "numbers are quoted from the papers for reference only (they come from the real datasets).",
        "",
        "| item | value |",
        "|---|---|",
    ]
    for name, meta in data_metas.items():
        synthetic = "synthetic, rendered by this project" if meta.get("synthetic", True) else "real dataset"
        backbone = meta.get("backbone", {})
        if isinstance(backbone, dict):
            backbone = ", ".join(f"{k} {v}" for k, v in backbone.items())
        dataset = meta.get("dataset", {})
        summary = meta.get("summary") or (f"{len(dataset.get('scans', []))} scans, {dataset.get('views', '?')} views "
                                          f"from {dataset.get('root', '?')}" if dataset else "")
        lines.append(f"| data `{name}` | {synthetic}; {summary} |")
        if backbone:
            lines.append(f"| backbone (`{name}`) | {backbone} |")
    for d in docs:
        if d.get("partial"):
            lines.append(f"| partial | `{d['experiment']}` holds seed slices {d['partial']['slices']} of "
                         f"{d['partial']['of']} only (`aodjax merge --allow-partial`) |")
    seeds = sorted({int(d.get("seeds", 0)) for d in docs if d.get("seeds")})
    if seeds:
        lines.append(f"| seeds per experiment | {', '.join(map(str, seeds))} |")
    lines.append(f"| versions | {', '.join(f'{k} {v}' for k, v in versions().items())} |")
    m = machine()
    lines.append(f"| machine | {m['cpu']}, {m['cores']} cores, {m['devices']} XLA device(s) ({m['platform']}) |")
    lines.append("")
    return "\n".join(lines)


def write_report(results_dir: str | Path = "results", data_metas: dict[str, dict] | None = None) -> Path:
    results_dir = Path(results_dir)
    bench = results_dir / "bench.json"
    bench_doc = _bench(bench) if bench.is_file() else None
    parts = [header(results_dir, data_metas or {})]
    for paper, section in REPORT_SECTIONS.items():
        parts.append(f"## {PAPER_TITLES[paper]}\n")
        parts.append(section(results_dir).rstrip() + "\n")
    if bench_doc is not None:
        parts.append("## Benchmarks\n\n" + bench_table(bench_doc) + "\n")
    out = results_dir / "report.md"
    write_text_atomic(out, "\n".join(parts))
    return out


def bench_table(doc: dict) -> str:
    m = doc.get("machine", {})
    lines = [f"Machine: {m.get('cpu', '?')}, {m.get('cores', '?')} cores, {m.get('devices', '?')} XLA device(s). "
             "Ratios are ours / reference measured side by side in the same run (higher is better).", "",
             "| benchmark | ours | reference | unit | reference is | ratio | target |",
             "|---|---|---|---|---|---|---|"]
    for e in doc.get("entries", []):
        fmt = lambda v: "-" if v is None else f"{v:.4g}"  # noqa: E731
        target = e.get("target")
        ratio = e.get("ratio")
        met = "" if ratio is None or target is None else (" (met)" if ratio >= target else " (not met)")
        target_cell = fmt(target)
        if "budget_seconds" in e and "sweep_total_seconds" in e:   # a time budget, not a ratio target
            target_cell = (f"budget {e['budget_seconds']:.0f} s: {e['sweep_total_seconds']:.1f} s "
                           f"({'met' if e.get('within_budget') else 'not met'})")
        if "ceiling_ratio" in e:   # the ratio the entry's own matmuls alone reach (bench/tam.py, dots_alone)
            target_cell += f" (its matmuls alone: {e['ceiling_ratio']:.2f})"
        lines.append(f"| {e['name']} | {fmt(e.get('ours'))} | {fmt(e.get('reference'))} | {e.get('unit', '')} | "
                     f"{e.get('reference_is', '')} | {fmt(ratio)}{met} | {target_cell} |")
    return "\n".join(lines)
