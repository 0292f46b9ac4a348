"""`aodjax calibrate`: does a bundle pose the real AVD's problem? The history paper's floors (Random and
Forward: T = 16 moves, a task succeeds when the target's detector score passes 0.8, the test without the
revisit rule) on each of the nine test scans of the official splits, beside the published Table I of the
real AVD, and what makes them what they are: the grid, the share of views that show a target, and the
shortest paths to a good view.

The data is calibrated when the nine-scan average of each floor is within AVERAGE_TOLERANCE of the
published one and every scan within SCAN_TOLERANCE of its own. Only floors are looked at: no learned
method's result chooses a setting of the data (docs/decisions.md D8).
"""

from __future__ import annotations

import json
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np

from aodjax import evaluation, oracle
from aodjax.agents import baselines, history
from aodjax.agents.history_data import aod_tasks
from aodjax.bundle import load_avd_bundle
from aodjax.envs import aod
from aodjax.sweep import run_keys
from aodjax.results import row, write_experiment
from experiments.history.settings import METHODS, PUBLISHED_TABLE1, SPLITS, SUCCESS_SCORE, TABLE1_MOVES

FLOORS = ("Random", "Forward")
AVERAGE_TOLERANCE, SCAN_TOLERANCE = 0.05, 0.12
TEST_SCANS = tuple(scan for split in sorted(SPLITS) for scan in SPLITS[split])


def floor_success(graph, scores: np.ndarray, scan: str, method: str, keys: jax.Array) -> np.ndarray:
    """Per seed (one key each): the share of the scan's tasks (history_data.aod_tasks, all of them) that
    `method` brings to a view scoring above SUCCESS_SCORE within TABLE1_MOVES moves."""
    views, targets = aod_tasks(graph, scores, [scan], SUCCESS_SCORE)
    if views.size == 0:
        return np.full(len(keys), np.nan)
    env = aod.make_env_params(graph, scores, success_score=SUCCESS_SCORE).replace(
        max_steps=jnp.asarray(TABLE1_MOVES, jnp.int32))
    _, test_env = history.env_configs(history.Config())
    policy = baselines.floor_policy(method, env.next)
    visited = jax.jit(jax.vmap(lambda key: evaluation.run_tasks(policy, key, env, test_env, views, targets,
                                                                TABLE1_MOVES).views))(keys)
    reached = scores[np.asarray(visited)[:, :, 1:], targets[None, :, None]] > SUCCESS_SCORE
    return reached.any(-1).mean(-1)


def scan_card(graph, scores: np.ndarray, scan: str) -> dict:
    """What a scan is made of: grid points, views, instances, the share of its views that show each of its
    instances (a labelled box), and the moves from each task's start to the nearest good view."""
    views = graph.views_of_scan(scan)
    labelled = graph.labelled()[views]
    present = labelled.any(0)
    present[0] = False                                             # the background id
    share = labelled[:, present].mean(0)
    task_views, task_targets = aod_tasks(graph, scores, [scan], SUCCESS_SCORE)
    moves = oracle.distances_to_score(graph.next, scores, SUCCESS_SCORE)[task_views, task_targets]
    reachable = moves[moves >= 0]
    return {"grid_points": int(np.unique(graph.cluster[views]).size) if (graph.cluster[views] >= 0).all() else None,
            "views": int(views.size), "instances": int(present.sum()), "tasks": int(task_views.size),
            "share_of_views_showing_target": {"median": float(np.median(share)) if share.size else None,
                                              "mean": float(share.mean()) if share.size else None},
            "moves_to_good_view": {"median": float(np.median(reachable)) if reachable.size else None,
                                   "p90": float(np.percentile(reachable, 90)) if reachable.size else None}}


def check(method: str, scan: str, per_seed) -> dict:
    """Our mean SR of a floor on a scan (or "average") against Table I's, within its tolerance?"""
    published = PUBLISHED_TABLE1[scan][METHODS.index(method)]
    tolerance = AVERAGE_TOLERANCE if scan == "average" else SCAN_TOLERANCE
    gap = float(np.mean(per_seed)) - published
    return {"method": method, "scan": scan, "ours": float(np.mean(per_seed)), "published": published,
            "gap": gap, "tolerance": tolerance, "within": bool(abs(gap) <= tolerance)}


def calibrate(bundle_path, seeds: int = 5, base_seed: int = 0, out_dir=None, name: str = "calibration"):
    """Writes results/<name>.json (rows: SR of each floor per scan and on average, with the published
    value, the gap and whether it is within tolerance; cards: scan_card per scan); returns (path, doc)."""
    bundle = load_avd_bundle(bundle_path)
    graph, scores = bundle.graph, np.asarray(bundle.scores)
    missing = [s for s in TEST_SCANS if s not in graph.scan_names]
    if missing:
        raise ValueError(f"{bundle_path}: the bundle has no scan {missing[0]!r} (calibration needs the nine "
                         f"test scans of the official splits)")
    keys = run_keys(base_seed, list(range(seeds)))
    rows, checks = [], []
    for method in FLOORS:
        per_scan = {scan: floor_success(graph, scores, scan, method, keys) for scan in TEST_SCANS}
        for scan, sr in [*per_scan.items(), ("average", np.mean(list(per_scan.values()), 0))]:
            rows.append(row(method, "SR", sr, scan=scan))
            checks.append(check(method, scan, sr))
    doc = {"paper": "history", "reproduces": "the data's calibration against Table I's floors (not a table "
                                              "of the paper)",
           "dataset": {"name": bundle.path.name,
                       "synthetic": bool(bundle.meta.get("synthetic", True))},
           "seeds": seeds, "settings": {"moves": TABLE1_MOVES, "success_score": SUCCESS_SCORE,
                                        "average_tolerance": AVERAGE_TOLERANCE, "scan_tolerance": SCAN_TOLERANCE},
           "rows": rows, "checks": checks, "calibrated": all(c["within"] for c in checks),
           "cards": {scan: scan_card(graph, scores, scan) for scan in graph.scan_names}}
    return write_experiment(name, doc, out_dir), doc


def summary(doc: dict) -> str:
    """The checks as a text table, one line per scan, and the verdict."""
    lines = [f"{'scan':<14} " + "  ".join(f"{m + ' ours':>12} {'real':>6} {'ok':>3}" for m in FLOORS)]
    by = {(c["method"], c["scan"]): c for c in doc["checks"]}
    for scan in (*TEST_SCANS, "average"):
        cells = [by[m, scan] for m in FLOORS]
        lines.append(f"{scan:<14} " + "  ".join(f"{c['ours']:>12.3f} {c['published']:>6.3f} "
                                                 f"{'yes' if c['within'] else 'no':>3}" for c in cells))
    lines.append("calibrated" if doc["calibrated"] else
                 f"not calibrated (average within {AVERAGE_TOLERANCE}, every scan within {SCAN_TOLERANCE})")
    return "\n".join(lines)


def report_section(results_dir) -> str:
    """The report's "Synthetic vs real AVD" section from results/calibration.json ("" without one)."""
    path = Path(results_dir) / "calibration.json"
    if not path.is_file():
        return ""
    doc = json.loads(path.read_text())
    by = {(c["method"], c["scan"]): c for c in doc["checks"]}
    lines = ["## Synthetic vs real AVD (`aodjax calibrate`, synthetic data)\n",
             f"The history paper's floors at T = {doc['settings']['moves']} on every task of each test scan "
             f"(mean of {doc['seeds']} seeds), beside Table I's on the real AVD; the data is calibrated when the "
             f"average is within {doc['settings']['average_tolerance']} and every scan within "
             f"{doc['settings']['scan_tolerance']} (docs/decisions.md D8). Bundle: {doc['dataset']['name']}. "
             f"Verdict: **{'calibrated' if doc['calibrated'] else 'not calibrated'}**.\n",
             "| scan | grid points | views | instances | tasks | views showing a target (median share) | "
             "moves to a good view (median, p90) | Random ours | Random real | Forward ours | Forward real |",
             "|---|---|---|---|---|---|---|---|---|---|---|"]
    for scan, card in doc["cards"].items():
        moves = card["moves_to_good_view"]
        moves_cell = "-" if moves["median"] is None else f"{moves['median']:g}, {moves['p90']:g}"
        share = card["share_of_views_showing_target"]["median"]
        cells = [f"{by[m, scan]['ours']:.3f}{'' if by[m, scan]['within'] else ' (off)'} | {by[m, scan]['published']:.3f}"
                 if (m, scan) in by else "- | -" for m in FLOORS]
        lines.append(f"| {scan} | {card['grid_points']} | {card['views']} | {card['instances']} | {card['tasks']} | "
                     f"{'-' if share is None else f'{share:.3f}'} | "
                     f"{moves_cell} | "
                     + " | ".join(cells) + " |")
    averages = [f"{by[m, 'average']['ours']:.3f}{'' if by[m, 'average']['within'] else ' (off)'} | "
                f"{by[m, 'average']['published']:.3f}" for m in FLOORS]
    lines.append("| average of the nine test scans | | | | | | | " + " | ".join(averages) + " |")
    return "\n".join(lines) + "\n"
