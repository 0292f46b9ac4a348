"""`aodjax calibrate`: does a bundle pose the real AVD's problem? The history paper's floors (Random and
Forward: T = 16 moves, a task succeeds when the target's detector score passes 0.8, the test without the
revisit rule) on each of the nine test scans of the official splits, beside the published Table I of the
real AVD, and what makes them what they are: the grid, the share of views that show a target, and the
shortest paths to a good view.

The data is calibrated when the nine-scan average of each floor is within AVERAGE_TOLERANCE of the
published one and every scan within SCAN_TOLERANCE of its own. Only floors are looked at: no learned
method's result chooses a setting of the data (docs/decisions.md D8).

With `temperatures`, the detector's score model is one of the settings chosen here: the floors are measured
at each candidate temperature (the bundle's detector_probabilities.npy, precompute.detector.at_temperature),
the one that passes the most checks is kept (choice_key), and `apply` writes its scores into the bundle.

With `edge_keeps` (synthetic homes only), so is the layout's share of captured moves (HomeScale.edge_keep):
the scans' layouts are rebuilt from the render's settings at each candidate (precompute.synth.avd_render
.rendered_layouts; the images do not depend on it, the moves do), and every (edge_keep, temperature) pair is
measured, each candidate given to every home; then, at each temperature, each home with test scans takes
the candidate best for its own scans (home_edge_keeps) and the temperature is chosen on that mix. A render
setting cannot be written into a bundle: the chosen edge keeps are the ones HOME_SCALES holds
(HomeScale.edge_keep, edge_keep_by_home), which tests/test_calibrate.py checks against the committed search.
"""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path

import jax
import numpy as np

from aodjax import oracle
from aodjax.agents import history
from aodjax.agents.history_data import aod_tasks
from aodjax.bundle import DETECTOR_PROBABILITIES_FILE, load_avd_bundle
from aodjax.gmes import GMESResult, graph_gmes, task_pairs
from aodjax.graph import BundleError, ViewGraph
from aodjax.envs import aod
from aodjax.sweep import run_keys
from aodjax.results import RESULTS_DIR, row, write_experiment
from experiments.history.runners import floor_episodes
from experiments.history.settings import METHODS, PUBLISHED_TABLE1, SPLITS, SUCCESS_SCORE, TABLE1_MOVES
from precompute.detector import at_temperature, true_class_scores
from precompute.pipeline import held_out_views, set_detector_temperature

FLOORS = ("Random", "Forward")
TEMPERATURES = tuple(np.round(np.arange(1.0, 4.01, 0.25), 2).tolist())   # the candidates of choose_temperature
EDGE_KEEPS = tuple(np.round(np.arange(0.0, 1.01, 0.1), 2).tolist())      # the candidates of choose_edge_keep
EDGE_KEEP_FILE = "calibration_edge_keep"                                # what choose_edge_keep writes
AVERAGE_TOLERANCE, SCAN_TOLERANCE = 0.05, 0.12
TEST_SCANS = tuple(scan for split in sorted(SPLITS) for scan in SPLITS[split])
TEST_ENV = history.env_configs(history.Config())[1]      # the history paper's test (no revisit ending)


def floor_success(graph, scores: np.ndarray, method: str, keys: jax.Array, scans=TEST_SCANS) -> dict[str, np.ndarray]:
    """Per scan of `scans`, per seed (one key each): the share of the scan's tasks (history_data.aod_tasks,
    all of them) that `method` brings to a view scoring above SUCCESS_SCORE within TABLE1_MOVES moves; NaN
    for a scan without tasks. The tasks of all scans run as one batch, padded to the scans' labelled
    (view, target) pairs (every task is one), so that every score table of a graph runs one compiled program."""
    views, targets = aod_tasks(graph, scores, scans, SUCCESS_SCORE)
    in_scans = np.isin(graph.scan_of_view, [graph.scan_names.index(s) for s in scans])
    success = np.zeros((len(keys), 0), bool)
    if views.size:
        bound = int(graph.labelled()[in_scans].sum())
        env = aod.make_env_params(graph, scores, success_score=SUCCESS_SCORE)
        padded_views, padded_targets = np.resize(views, bound), np.resize(targets, bound)
        episodes = floor_episodes(method, keys, env, TEST_ENV, padded_views, padded_targets)
        visited = np.asarray(episodes.views)[:, :views.size]
        success = (scores[visited[:, :, 1:], targets[None, :, None]] > SUCCESS_SCORE).any(-1)
    scan_of_task = graph.scan_of_view[views]
    return {scan: success[:, scan_of_task == graph.scan_names.index(scan)].mean(-1)
            if (scan_of_task == graph.scan_names.index(scan)).any() else np.full(len(keys), np.nan) for scan in scans}


def floor_reach(graph, keys: jax.Array, scans) -> dict[str, dict[str, float | None]]:
    """Per scan of `scans`, per floor: the grid points (graph.cluster) a walk of TABLE1_MOVES moves visits, its
    start included, from every view of the scan, mean over the views and the seeds (one key each); None
    where the views have no grid points. No view is good to these walks, so none ends early: it measures
    the layout alone, how far each floor gets."""
    env = aod.make_env_params(graph, np.zeros(graph.visible.shape, np.float32), success_score=SUCCESS_SCORE)
    views = np.arange(graph.num_views, dtype=np.int32)
    out = {scan: {} for scan in scans}
    for method in FLOORS:
        visited = np.asarray(floor_episodes(method, keys, env, TEST_ENV, views, np.zeros_like(views)).views)
        points = np.sort(graph.cluster[visited], -1)
        distinct = 1 + (np.diff(points, axis=-1) != 0).sum(-1)                       # [seeds, views]
        for scan in scans:
            of_scan = graph.scan_of_view == graph.scan_names.index(scan)
            out[scan][method] = float(distinct[:, of_scan].mean()) if (graph.cluster[of_scan] >= 0).all() else None
    return out


def _median_p90(values: np.ndarray) -> dict:
    return {"median": float(np.median(values)) if values.size else None,
            "p90": float(np.percentile(values, 90)) if values.size else None}


def scan_card(graph, scores: np.ndarray, scan: str, walks: GMESResult) -> dict:
    """What a scan is made of: grid points, views, instances, the labelled boxes per view and every box's
    difficulty (1-5), the share of its views that show each of its instances (a labelled box), the moves from
    each history task's start to the nearest good view, and TAM's tasks: the GMES walk (walks: graph_gmes
    of the graph) from each labelled box that has an end state, and the shortest path to that end state.
    The detector's part: the share of the labelled boxes that score above SUCCESS_SCORE, and the share of the
    tasks with such a view within TABLE1_MOVES moves (what any policy can reach at most at T = TABLE1_MOVES)."""
    views = graph.views_of_scan(scan)
    labelled = graph.labelled()[views]
    present = labelled.any(0)
    present[0] = False                                             # the background id
    share = labelled[:, present].mean(0)
    task_views, task_targets = aod_tasks(graph, scores, [scan], SUCCESS_SCORE)
    moves = oracle.distances_to_score(graph.next, scores, SUCCESS_SCORE)[task_views, task_targets]
    good_boxes = np.asarray(scores)[views][labelled] > SUCCESS_SCORE
    difficulty = graph.difficulty[views][graph.visible[views]]
    gmes_views, gmes_targets = task_pairs(walks)
    mine = graph.scan_of_view[gmes_views] == graph.scan_names.index(scan)
    gmes_views, gmes_targets = gmes_views[mine], gmes_targets[mine]
    walk_length = np.asarray(walks.walk_length)[gmes_views, gmes_targets]
    end_view = np.asarray(walks.end_view)[gmes_views, gmes_targets]
    shortest = oracle.optimal_steps(graph.next, gmes_views, end_view, walk_length)
    return {"grid_points": int(np.unique(graph.cluster[views]).size) if (graph.cluster[views] >= 0).all() else None,
            "views": int(views.size), "instances": int(present.sum()), "tasks": int(task_views.size),
            "labelled_boxes_per_view": float(labelled.sum(1).mean()) if views.size else None,
            "boxes_by_difficulty": {str(d): int((difficulty == d).sum()) for d in range(1, 6)},
            "share_of_views_showing_target": {"median": float(np.median(share)) if share.size else None,
                                              "mean": float(share.mean()) if share.size else None},
            "moves_to_good_view": _median_p90(moves[moves >= 0]),
            "labelled_boxes_scoring_good": float(good_boxes.mean()) if good_boxes.size else None,
            "tasks_with_good_view_within_moves": float(((moves >= 0) & (moves <= TABLE1_MOVES)).mean())
            if moves.size else None,
            "gmes_tasks": int(gmes_views.size), "gmes_walk_length": _median_p90(walk_length),
            "shortest_path_to_end_state": _median_p90(shortest[shortest >= 0])}


def write_scan_maps(bundle, graph, folder: Path) -> dict[str, str]:
    """A top-down map PNG of every scan of the graph (episode_plots.draw_scan_map: the synthetic layout's
    walls, furniture and targets where the bundle's AVD root rebuilds it, its grid points and moves) into
    folder; {scan: path relative to folder's parent}."""
    from experiments.episode_plots import bundle_root, draw_scan_map
    return {scan: str(draw_scan_map(bundle_root(bundle), graph, scan, folder / f"{scan}.png")
                      .relative_to(folder.parent)) for scan in graph.scan_names}


def check(method: str, scan: str, per_seed) -> dict:
    """Our mean SR of a floor on a scan (or "average") against Table I's, within its tolerance?"""
    published = PUBLISHED_TABLE1[scan][METHODS.index(method)]
    tolerance = AVERAGE_TOLERANCE if scan == "average" else SCAN_TOLERANCE
    gap = float(np.mean(per_seed)) - published
    return {"method": method, "scan": scan, "ours": float(np.mean(per_seed)), "published": published,
            "gap": gap, "tolerance": tolerance, "within": bool(abs(gap) <= tolerance)}


def floors(graph, scores: np.ndarray, keys: jax.Array) -> tuple[list[dict], list[dict]]:
    """(rows, checks): each floor's SR per test scan and on their average, and its check against Table I."""
    rows, checks = [], []
    for method in FLOORS:
        per_scan = floor_success(graph, scores, method, keys)
        for scan, sr in [*per_scan.items(), ("average", np.mean(list(per_scan.values()), 0))]:
            rows.append(row(method, "SR", sr, scan=scan))
            checks.append(check(method, scan, sr))
    return rows, checks


def worst_gap(checks: list[dict]) -> float:
    """The largest |gap| / tolerance over the checks: at most 1 exactly when the data is calibrated (inf where
    a scan has no task at all)."""
    return max(abs(c["gap"]) / c["tolerance"] if np.isfinite(c["gap"]) else np.inf for c in checks)


def detector_probabilities(bundle) -> np.ndarray:
    """float32 [M, K]: the detector's probabilities on every visible crop, from the bundle."""
    path = bundle.path / DETECTOR_PROBABILITIES_FILE
    if not path.is_file():
        raise BundleError(f"{path}: missing (a bundle made before the detector's probabilities were kept); "
                          f"rerun `aodjax precompute --force` to choose a temperature")
    probabilities = np.load(path)
    if probabilities.shape != (int(bundle.graph.visible.sum()), bundle.graph.num_instances):
        raise BundleError(f"{path}: shape {probabilities.shape}, expected one row per visible (view, instance) "
                          f"{(int(bundle.graph.visible.sum()), bundle.graph.num_instances)}")
    return probabilities


def choice_key(search_entry: dict) -> tuple:
    """Which candidate calibrates best: the most checks within tolerance, then the smallest worst gap."""
    return -search_entry["checks_within"], search_entry["worst_gap"]


def with_layout_moves(graph: ViewGraph, layouts: dict) -> ViewGraph:
    """The graph with every scan's moves replaced by its synthetic layout's (precompute.synth.avd_homes
    moves, in aodjax.actions order, local to the scan); the scan's image names must be the layout's."""
    moves = graph.next.copy()
    for scan in graph.scan_names:
        views = graph.views_of_scan(scan)
        layout = layouts.get(scan)
        if layout is None or [graph.image_names[v] for v in views] != layout.image_names():
            raise ValueError(f"scan {scan}: its views are not those of the synthetic layout the render "
                             f"settings rebuild (was the bundle made from this render?)")
        moves[views] = np.where(layout.moves >= 0, views[np.maximum(layout.moves, 0)], -1)
    return dataclasses.replace(graph, next=moves)


def graphs_at_edge_keeps(bundle, edge_keeps) -> tuple[dict, dict, object]:
    """({edge_keep: the bundle's graph with the moves its render's layouts have at that edge_keep}, the
    render's layout settings, graph_at: edge_keep (one value, or {home: value}) -> that graph); checked first
    that the render's own edge_keep gives the bundle's moves."""
    from precompute.synth.avd_render import layout_settings, rendered_layouts
    root = Path(bundle.meta["dataset"]["root"])
    settings = layout_settings(root)
    if settings is None:
        raise ValueError(f"{root}: no render_info.json of this renderer (the edge_keep search needs the synthetic "
                         f"homes the bundle {bundle.path} was made from)")
    if not np.array_equal(with_layout_moves(bundle.graph, rendered_layouts(root)).next, bundle.graph.next):
        raise ValueError(f"{bundle.path}: its moves are not those of the render in {root} (rerun `aodjax precompute "
                         f"--force`)")

    def graph_at(edge_keep):
        return with_layout_moves(bundle.graph, rendered_layouts(root, edge_keep))
    return {keep: graph_at(keep) for keep in edge_keeps}, settings, graph_at


def home_of(scan: str) -> str:
    return scan.rsplit("_", 1)[0]


def home_edge_keeps(results: dict, edge_keeps, temperature) -> tuple[float, dict[str, float]]:
    """At one temperature, from the floors at every candidate edge keep given to all homes (results[keep,
    temperature] = (rows, checks)): the default, the candidate best by choice_key (what the homes without
    published floors get), and per home with test scans the candidate best by choice_key over its own scans'
    checks. A scan's floors depend on its own moves only, so each home's choice is its own."""
    def entry(checks):
        return {"checks_within": sum(c["within"] for c in checks), "worst_gap": worst_gap(checks)}

    default = min(edge_keeps, key=lambda keep: choice_key(entry(results[keep, temperature][1])))
    by_home = {}
    for home in dict.fromkeys(home_of(scan) for scan in TEST_SCANS):
        def of_home(keep):
            return [c for c in results[keep, temperature][1] if c["scan"] != "average" and home_of(c["scan"]) == home]
        by_home[home] = min(edge_keeps, key=lambda keep: choice_key(entry(of_home(keep))))
    return default, by_home


def _search_entry(checks: list[dict], **candidate) -> dict:
    return {**candidate, "worst_gap": worst_gap(checks), "checks_within": sum(c["within"] for c in checks),
            "checks": len(checks), "average": {c["method"]: c["ours"] for c in checks if c["scan"] == "average"}}


def calibrate(bundle_path, seeds: int = 5, base_seed: int = 0, out_dir=None, name: str = "calibration",
              temperatures=None, apply: bool = False, choose_temperature: bool = False, edge_keeps=None):
    """Writes results/<name>.json (rows: SR of each floor per scan and on average, with the published
    value, the gap and whether it is within tolerance; cards: scan_card per scan, with the floors' reach,
    floor_reach); returns (path, doc).
    temperatures: candidate detector temperatures; the floors are measured at each ("temperature_search")
    and the rows, checks and cards are those of the best by choice_key, which `apply` writes into the bundle
    (precompute.pipeline.set_detector_temperature); choose_temperature: TEMPERATURES, applied.
    edge_keeps: candidate HomeScale.edge_keep values, each searched with every temperature (or the
    bundle's); the rows, checks and cards are those of the best pair, the search in "edge_keep_search";
    nothing is applied."""
    if choose_temperature:
        temperatures, apply = TEMPERATURES, True
    if edge_keeps and apply:
        raise ValueError("the edge_keep search applies nothing (a render setting); leave out --apply")
    bundle = load_avd_bundle(bundle_path)
    graph, scores = bundle.graph, np.asarray(bundle.scores)
    missing = [s for s in TEST_SCANS if s not in graph.scan_names]
    if missing:
        raise ValueError(f"{bundle_path}: the bundle has no scan {missing[0]!r} (calibration needs the nine "
                         f"test scans of the official splits)")
    keys = run_keys(base_seed, list(range(seeds)))
    bundle_temperature = bundle.meta["detector"]["config"].get("temperature", 1.0)
    graphs, render, graph_at = graphs_at_edge_keeps(bundle, edge_keeps) if edge_keeps else ({None: graph}, None, None)
    probabilities = detector_probabilities(bundle) if temperatures else None
    score_tables = ({t: true_class_scores(at_temperature(probabilities, t), graph.visible) for t in temperatures}
                    if temperatures else {bundle_temperature: scores})
    search, results = [], {}
    for edge_keep, candidate_graph in graphs.items():
        for candidate, candidate_scores in score_tables.items():
            rows, checks = floors(candidate_graph, candidate_scores, keys)
            results[edge_keep, candidate] = rows, checks
            search.append(_search_entry(checks, **({} if edge_keep is None else {"edge_keep": edge_keep}),
                                        temperature=candidate))
    home_search = []
    if edge_keeps:                # each home with test scans its own edge keep, at every temperature (D8.6)
        for candidate, candidate_scores in score_tables.items():
            default, by_home = home_edge_keeps(results, edge_keeps, candidate)
            graphs["by_home", candidate] = graph_at({**{home_of(s): default for s in graph.scan_names}, **by_home})
            results[("by_home", candidate), candidate] = floors(graphs["by_home", candidate], candidate_scores, keys)
            home_search.append(_search_entry(results[("by_home", candidate), candidate][1], edge_keep=default,
                                             edge_keep_by_home=by_home, temperature=candidate))
    best = min(home_search or search, key=choice_key)
    edge_keep, temperature = best.get("edge_keep"), best["temperature"]
    chosen_graph = ("by_home", temperature) if home_search else edge_keep
    graph, scores = graphs[chosen_graph], score_tables[temperature]
    rows, checks = results[chosen_graph, temperature]
    walks = graph_gmes(graph)
    results_folder = Path(out_dir or RESULTS_DIR)
    if apply and temperature != bundle_temperature:
        held_out = held_out_views(graph, bundle.meta["detector"].get("trained_on", {}))
        set_detector_temperature(bundle.path, temperature, scores, f"aodjax calibrate ({name}.json)",
                                 graph.labelled() & held_out[:, None])
    doc = {"paper": "history", "reproduces": "the data's calibration against Table I's floors (not a table "
                                              "of the paper)",
           "dataset": {"name": bundle.path.name,
                       "synthetic": bool(bundle.meta.get("synthetic", True)),
                       **({} if render is None else {"render": render})},
           "seeds": seeds, "settings": {"moves": TABLE1_MOVES, "success_score": SUCCESS_SCORE,
                                        "average_tolerance": AVERAGE_TOLERANCE, "scan_tolerance": SCAN_TOLERANCE},
           "detector_temperature": temperature,
           **({"edge_keep": edge_keep, "edge_keep_by_home": best.get("edge_keep_by_home"), "edge_keep_search": search,
               "home_edge_keep_search": home_search, "temperature_search": []} if edge_keeps else
              {"temperature_search": search if temperatures else []}),
           "applied": bool(temperatures and apply),
           "rows": rows, "checks": checks, "calibrated": all(c["within"] for c in checks),
           "cards": {scan: {**scan_card(graph, scores, scan, walks), "grid_points_reached": reach}
                     for scan, reach in floor_reach(graph, keys, graph.scan_names).items()},
           "maps": write_scan_maps(bundle, graph, results_folder / f"{name}_maps")}
    return write_experiment(name, doc, out_dir), doc


def summary(doc: dict) -> str:
    """The search (if any) and the checks as text tables, one line per scan, and the verdict."""
    def keeps(c):
        if "edge_keep" not in c:
            return ""
        by_home = c.get("edge_keep_by_home")
        return f"edge_keep {c['edge_keep']:g}" + (f" ({_homes(by_home)})" if by_home else "") + ", "

    lines = [keeps(c) + f"detector temperature {c['temperature']:g}: {c['checks_within']} of {c['checks']} checks "
             f"within, worst gap / tolerance {c['worst_gap']:.2f}, averages "
             + ", ".join(f"{m} {v:.3f}" for m, v in c["average"].items())
             for c in [*doc.get("edge_keep_search", []), *doc.get("home_edge_keep_search", [])]
             or doc.get("temperature_search", [])]
    if lines:
        lines.append("chosen: " + keeps(doc)
                     + f"temperature {doc['detector_temperature']:g}"
                     + (" (written into the bundle)" if doc["applied"] else ""))
    lines += [f"{'scan':<14} " + "  ".join(f"{m + ' ours':>12} {'real':>6} {'ok':>3}" for m in FLOORS)]
    by = {(c["method"], c["scan"]): c for c in doc["checks"]}
    for scan in (*TEST_SCANS, "average"):
        cells = [by[m, scan] for m in FLOORS]
        lines.append(f"{scan:<14} " + "  ".join(f"{c['ours']:>12.3f} {c['published']:>6.3f} "
                                                 f"{'yes' if c['within'] else 'no':>3}" for c in cells))
    lines.append("calibrated" if doc["calibrated"] else
                 f"not calibrated (average within {AVERAGE_TOLERANCE}, every scan within {SCAN_TOLERANCE})")
    return "\n".join(lines)


def _homes(edge_keep_by_home: dict) -> str:
    return ", ".join(f"{home} {keep:g}" for home, keep in edge_keep_by_home.items())


def _number(value, spec: str) -> str:
    return "-" if value is None or not np.isfinite(value) else format(value, spec)


def _floor_cells(check: dict) -> str:
    """"ours | published" of a check; ours is "-" for a scan without tasks (null in the file)."""
    return f"{_number(check['ours'], '.3f')}{'' if check['within'] else ' (off)'} | {check['published']:.3f}"


def temperature_lines(doc: dict) -> list[str]:
    """The report's lines on the detector temperature: the one the scores are at, and the search if any."""
    temperature = doc.get("detector_temperature", 1.0)
    if not doc.get("temperature_search"):
        return [f"Detector temperature {temperature:g} (D8.5; none searched).\n"]
    lines = [f"Detector temperature **{temperature:g}**, chosen among {len(doc['temperature_search'])} candidates "
             f"by these checks only: the most within tolerance, then the smallest worst gap (D8.5).\n",
             "| temperature | checks within | worst gap / tolerance | Random (average) | Forward (average) |",
             "|---|---|---|---|---|"]
    for c in doc["temperature_search"]:     # a scan without tasks makes a gap NaN, written as null
        mark = "**" if c["temperature"] == temperature else ""
        lines.append(f"| {mark}{c['temperature']:g}{mark} | {c['checks_within']} of {c['checks']} | "
                     f"{_number(c['worst_gap'], '.2f')} | " + " | ".join(_number(c["average"][m], ".3f") for m in FLOORS) + " |")
    return lines + [""]


def edge_keep_lines(results_dir) -> list[str]:
    """The report's lines on the layout's edge_keep: results/calibration_edge_keep.json's search, the best
    temperature at each candidate ([] without the file)."""
    path = Path(results_dir) / f"{EDGE_KEEP_FILE}.json"
    if not path.is_file():
        return []
    doc = json.loads(path.read_text())
    best = {}
    for entry in doc["edge_keep_search"]:
        keep = entry["edge_keep"]
        if keep not in best or choice_key(entry) < choice_key(best[keep]):
            best[keep] = entry
    by_home = doc.get("edge_keep_by_home") or {}
    homes = _homes(by_home)
    lines = [f"Edge keep (the share of free paths between neighbouring grid points that are moves, D8.6) "
             f"**{doc['edge_keep']:g}**" + (f" for the homes without test scans and, each home with test scans its "
                                            f"own, {homes}" if by_home else "")
             + f", with temperature {doc['detector_temperature']:g}, chosen by the same checks on bundle "
             f"{doc['dataset']['name']} (`aodjax calibrate --choose-edge-keep`, results/{EDGE_KEEP_FILE}.json). "
             f"Each candidate given to every home, its best temperature:\n",
             "| edge keep | temperature | checks within | worst gap / tolerance | Random (average) | Forward (average) |",
             "|---|---|---|---|---|---|"]
    for keep, c in sorted(best.items()):
        mark = "**" if keep == doc["edge_keep"] else ""
        lines.append(f"| {mark}{keep:g}{mark} | {c['temperature']:g} | {c['checks_within']} of {c['checks']} | "
                     f"{_number(c['worst_gap'], '.2f')} | " + " | ".join(_number(c["average"][m], ".3f") for m in FLOORS)
                     + " |")
    if doc.get("home_edge_keep_search"):
        lines += ["", "Each home with test scans its own edge keep, the best for its scans at each temperature:\n",
                  "| temperature | edge keep per home | checks within | worst gap / tolerance | Random (average) | "
                  "Forward (average) |", "|---|---|---|---|---|---|"]
        for c in doc["home_edge_keep_search"]:
            mark = "**" if c["temperature"] == doc["detector_temperature"] else ""
            lines.append(f"| {mark}{c['temperature']:g}{mark} | "
                         + ", ".join(f"{keep:g}" for keep in c["edge_keep_by_home"].values())
                         + f" | {c['checks_within']} of {c['checks']} | {_number(c['worst_gap'], '.2f')} | "
                         + " | ".join(_number(c["average"][m], ".3f") for m in FLOORS) + " |")
    return lines + [""]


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
             *edge_keep_lines(results_dir),
             *temperature_lines(doc),
             "| scan | grid points | views | instances | tasks | views showing a target (median share) | "
             f"moves to a good view (median, p90) | grid points a walk of {doc['settings']['moves']} moves reaches "
             f"(Random, Forward) | labelled boxes scoring > {doc['settings']['success_score']:g} | tasks with a "
             f"good view within {doc['settings']['moves']} moves (any policy's most) | Random ours | Random real | "
             "Forward ours | Forward real |",
             "|---|---|---|---|---|---|---|---|---|---|---|---|---|---|"]
    for scan, card in doc["cards"].items():
        moves = card["moves_to_good_view"]
        moves_cell = "-" if moves["median"] is None else f"{moves['median']:g}, {moves['p90']:g}"
        share = card["share_of_views_showing_target"]["median"]
        cells = [_floor_cells(by[m, scan]) if (m, scan) in by else "- | -" for m in FLOORS]
        reach = card.get("grid_points_reached", {})
        reach_cell = ", ".join(_number(reach.get(m), ".1f") for m in FLOORS)
        lines.append(f"| {scan} | {card['grid_points']} | {card['views']} | {card['instances']} | {card['tasks']} | "
                     f"{'-' if share is None else f'{share:.3f}'} | "
                     f"{moves_cell} | {reach_cell} | {_number(card.get('labelled_boxes_scoring_good'), '.3f')} | "
                     f"{_number(card.get('tasks_with_good_view_within_moves'), '.3f')} | "
                     + " | ".join(cells) + " |")
    lines.append("| average of the nine test scans | | | | | | | | | | "
                 + " | ".join(_floor_cells(by[m, "average"]) for m in FLOORS) + " |")
    lines += ["", "TAM's tasks and the boxes, per scan (a GMES task: a labelled box whose GMES walk ends at another "
              "view; the shortest path: the fewest moves to that end state):", "",
              "| scan | labelled boxes per view | boxes by difficulty 1 / 2 / 3 / 4 / 5 | GMES tasks | "
              "GMES walk (median, p90) | shortest path (median, p90) | map |", "|---|---|---|---|---|---|---|"]
    for scan, card in doc["cards"].items():
        if "gmes_walk_length" not in card:           # a file written before these fields
            continue
        walk, shortest = card["gmes_walk_length"], card["shortest_path_to_end_state"]
        map_path = doc.get("maps", {}).get(scan)
        lines.append(f"| {scan} | {_number(card['labelled_boxes_per_view'], '.2f')} | "
                     + " / ".join(str(card["boxes_by_difficulty"][str(d)]) for d in range(1, 6))
                     + f" | {card['gmes_tasks']} | {_number(walk['median'], 'g')}, {_number(walk['p90'], 'g')} | "
                     f"{_number(shortest['median'], 'g')}, {_number(shortest['p90'], 'g')} | "
                     + (f"[png]({map_path})" if map_path else "-") + " |")
    if doc.get("maps"):
        lines += ["", " ".join(f"![{scan}]({path})" for scan, path in doc["maps"].items())]
    return "\n".join(lines) + "\n"
