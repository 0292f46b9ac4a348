"""aodjax calibrate: the floors per scan against a plain-Python count on a chain, the scan card, the checks, the
detector temperature's search and its writing into the bundle."""

import dataclasses
import json
from pathlib import Path

import numpy as np
import pytest

from aodjax.actions import FORWARD, LEFT
from aodjax.atomic import write_json_atomic
from aodjax.bundle import (BUNDLE_FORMAT, BUNDLE_FORMAT_VERSION, DETECTOR_PROBABILITIES_FILE, GRAPH_FILE, META_FILE,
                           SCORES_FILE, file_record, load_avd_bundle)
from aodjax.gmes import graph_gmes
from aodjax.graph import BundleError, ViewGraph
from aodjax.sweep import run_keys
from experiments import calibrate
from experiments.history.settings import TABLE1_MOVES
from precompute.detector import at_temperature, true_class_scores
from precompute.synth import avd_homes, avd_layout, avd_render
from precompute.synth.avd_render import RENDER_INFO_FILE


def chain(num_views: int, good_view: int) -> tuple[ViewGraph, np.ndarray]:
    """Views 0 -> 1 -> ... by forward only (every other move impossible, so the test's replacement of an
    impossible move makes Random walk forward too); instance 1 labelled everywhere, scoring 0.9 at good_view."""
    next_view = np.full((num_views, 6), -1, np.int32)
    next_view[:-1, FORWARD] = np.arange(1, num_views)
    visible = np.zeros((num_views, 2), bool)
    visible[:, 1] = True
    boxes = np.zeros((num_views, 2, 4), np.float32)
    boxes[..., :2], boxes[..., 2:] = 100.0, 300.0
    graph = ViewGraph(next=next_view, boxes=boxes, visible=visible, difficulty=np.where(visible, 1, 0).astype(np.int8),
                      image_size=(384, 216), scan_of_view=np.zeros(num_views, np.int32), scan_names=("Home_001_1",),
                      image_names=tuple(f"{i:015d}.jpg" for i in range(num_views)), instance_names=("background", "a"),
                      position=np.zeros((num_views, 3), np.float32), direction=np.zeros((num_views, 3), np.float32),
                      cluster=np.arange(num_views, dtype=np.int32))
    scores = np.where(visible, 0.1, 0.0).astype(np.float32)
    scores[good_view, 1] = 0.9
    return graph, scores


@pytest.mark.parametrize("method", calibrate.FLOORS)
def test_floor_success_counts_the_tasks_within_sixteen_moves(method):
    graph, scores = chain(24, good_view=20)
    starts = [v for v in range(24) if v != 20]
    expected = np.mean([0 <= 20 - v <= TABLE1_MOVES for v in starts])   # views past the good one never reach it
    sr = calibrate.floor_success(graph, scores, method, run_keys(0, [0, 1]), scans=("Home_001_1",))["Home_001_1"]
    np.testing.assert_allclose(sr, [expected, expected])


def test_scan_card_counts_views_instances_and_moves():
    graph, scores = chain(24, good_view=20)
    growing = graph.boxes.copy()
    growing[:, 1, 2:] += 4.0 * np.arange(24)[:, None]                 # the box grows along the chain
    graph = dataclasses.replace(graph, boxes=growing)
    card = calibrate.scan_card(graph, scores, "Home_001_1", graph_gmes(graph))
    starts = [v for v in range(24) if v != 20]
    assert (card["views"], card["instances"], card["tasks"], card["grid_points"]) == (24, 1, 23, 24)
    assert card["share_of_views_showing_target"]["median"] == 1.0
    moves = [20 - v for v in range(20)]                                # views after 20 cannot reach it
    assert card["moves_to_good_view"]["median"] == np.median(moves)
    assert card["labelled_boxes_scoring_good"] == 1 / 24                # only view 20 scores above 0.8
    # a good view within 16 moves: the starts 4..19 of the 23 tasks
    assert card["tasks_with_good_view_within_moves"] == np.mean([0 <= 20 - v <= TABLE1_MOVES for v in starts])
    assert card["labelled_boxes_per_view"] == 1.0
    assert card["boxes_by_difficulty"] == {"1": 24, "2": 0, "3": 0, "4": 0, "5": 0}
    # GMES walks forward to the largest box, view 23: from each earlier view, 23 - v moves, the shortest too
    walks = [23 - v for v in range(23)]
    assert card["gmes_tasks"] == 23
    for key in ("gmes_walk_length", "shortest_path_to_end_state"):
        assert card[key] == {"median": np.median(walks), "p90": np.percentile(walks, 90)}


def test_floor_reach_counts_the_grid_points_a_walk_visits():
    """On a chain of distinct grid points both floors walk forward (every other move is impossible) and never
    stop early: from view v they visit min(16, 23 - v) + 1 points. A scan without grid points has none."""
    graph, _ = chain(24, good_view=20)
    reach = calibrate.floor_reach(graph, run_keys(0, [0, 1]), ("Home_001_1",))["Home_001_1"]
    expected = np.mean([min(TABLE1_MOVES, 23 - v) + 1 for v in range(24)])
    assert reach == pytest.approx({m: expected for m in calibrate.FLOORS})
    unknown = dataclasses.replace(graph, cluster=np.full(24, -1, np.int32))
    assert calibrate.floor_reach(unknown, run_keys(0, [0]), ("Home_001_1",))["Home_001_1"] == \
        {m: None for m in calibrate.FLOORS}


def test_checks_use_the_published_value_and_the_tolerance_of_a_scan_or_the_average():
    inside = calibrate.check("Random", "Home_001_1", [0.242 + 0.11, 0.242 + 0.13])
    assert inside["within"] and inside["published"] == 0.242 and inside["tolerance"] == calibrate.SCAN_TOLERANCE
    assert not calibrate.check("Random", "average", [0.298 + 0.06])["within"]
    assert calibrate.check("Forward", "average", [0.203 - 0.04])["within"]


def chain_bundle(folder, views_per_scan: int = 24):
    """A bundle of the nine test scans, each a forward chain whose instance 1 grows surer along it (the
    detector's probability of it rises from 0.5 to 0.95, instance 2 takes the rest): a temperature moves
    the good views, so the floors differ between temperatures."""
    scans = calibrate.TEST_SCANS
    n = views_per_scan * len(scans)
    next_view = np.full((n, 6), -1, np.int32)
    for s in range(len(scans)):
        start = s * views_per_scan
        next_view[start:start + views_per_scan - 1, FORWARD] = np.arange(start + 1, start + views_per_scan)
    visible = np.zeros((n, 3), bool)
    visible[:, 1] = True
    boxes = np.zeros((n, 3, 4), np.float32)
    boxes[..., :2], boxes[..., 2:] = 100.0, 300.0
    graph = ViewGraph(next=next_view, boxes=boxes, visible=visible, difficulty=np.where(visible, 1, 0).astype(np.int8),
                      image_size=(384, 216), scan_of_view=np.repeat(np.arange(len(scans)), views_per_scan).astype(np.int32),
                      scan_names=scans, image_names=tuple(f"{i:015d}.jpg" for i in range(n)),
                      instance_names=("background", "a", "b"), position=np.zeros((n, 3), np.float32),
                      direction=np.zeros((n, 3), np.float32), cluster=np.arange(n, dtype=np.int32))
    sure = np.tile(np.linspace(0.5, 0.95, views_per_scan), len(scans)).astype(np.float32)
    probabilities = np.stack([np.zeros(n), sure, 1 - sure], -1).astype(np.float32)
    write_bundle(folder, graph, probabilities)
    return graph, probabilities


def write_bundle(folder, graph: ViewGraph, probabilities: np.ndarray, **meta) -> None:
    """A bundle of graph and the detector's probabilities at temperature 1 (one row per visible pair)."""
    folder.mkdir()
    graph.save(folder / GRAPH_FILE)
    np.save(folder / SCORES_FILE, true_class_scores(probabilities, graph.visible))
    np.save(folder / DETECTOR_PROBABILITIES_FILE, probabilities)
    np.save(folder / "features_rgb_x.npy", np.ones((graph.num_views, 4), np.float16))
    files = (GRAPH_FILE, SCORES_FILE, DETECTOR_PROBABILITIES_FILE, "features_rgb_x.npy")
    meta = {"format": BUNDLE_FORMAT, "format_version": BUNDLE_FORMAT_VERSION, "features": {"rgb": "features_rgb_x.npy"},
            "detector": {"config": {"temperature": 1.0}}, "files": {f: file_record(folder / f) for f in files}, **meta}
    (folder / META_FILE).write_text(json.dumps(meta))


def layout_bundle(tmp_path, points: int = 10):
    """A bundle whose graph is the synthetic layouts' (the small homes, `points` grid points a scan; instance 1
    seen from every view, surer at some) beside a render_info.json that rebuilds them, as a render leaves it."""
    layouts = avd_homes.dataset_layout(0, max_points=points, homes="small")
    root = tmp_path / "avd"
    root.mkdir()
    write_json_atomic(root / RENDER_INFO_FILE, {**avd_render._settings((96, 54), 0, points, "small"), "scans": {}})
    sizes = [layouts[s].num_views for s in layouts]
    offsets = np.cumsum([0, *sizes[:-1]])
    n = sum(sizes)
    next_view = np.concatenate([np.where(l.moves >= 0, l.moves + o, -1) for l, o in zip(layouts.values(), offsets)])
    visible = np.zeros((n, 3), bool)
    visible[:, 1] = True
    rng = np.random.default_rng(0)
    boxes = np.zeros((n, 3, 4), np.float32)
    boxes[..., :2], boxes[..., 2:] = 10.0, 10.0 + rng.uniform(20, 40, (n, 3, 1))    # GMES: larger boxes ahead
    graph = ViewGraph(next=next_view.astype(np.int32), boxes=boxes, visible=visible,
                      difficulty=np.where(visible, 1, 0).astype(np.int8), image_size=(96, 54),
                      scan_of_view=np.repeat(np.arange(len(sizes)), sizes).astype(np.int32),
                      scan_names=tuple(layouts), image_names=tuple(n for l in layouts.values() for n in l.image_names()),
                      instance_names=("background", "a", "b"), position=np.zeros((n, 3), np.float32),
                      direction=np.zeros((n, 3), np.float32), cluster=(np.arange(n) // 12).astype(np.int32))
    sure = rng.uniform(0.4, 0.95, n).astype(np.float32)
    write_bundle(tmp_path / "bundle", graph, np.stack([np.zeros(n), sure, 1 - sure], -1).astype(np.float32),
                 dataset={"root": str(root)})
    return graph, root


def test_the_edge_keep_search_chooses_each_homes_own_on_the_layouts_moves_and_applies_nothing(tmp_path):
    graph, root = layout_bundle(tmp_path)
    keys, temperatures, edge_keeps = run_keys(0, [0, 1]), [0.5, 1.0], [0.0, 0.3, 1.0]
    _, doc = calibrate.calibrate(tmp_path / "bundle", seeds=2, out_dir=tmp_path / "results", name="edge",
                                 temperatures=temperatures, edge_keeps=edge_keeps)
    assert [(s["edge_keep"], s["temperature"]) for s in doc["edge_keep_search"]] == [
        (k, t) for k in edge_keeps for t in temperatures]
    assert not doc["applied"] and load_avd_bundle(tmp_path / "bundle").meta["detector"]["config"]["temperature"] == 1.0
    probabilities = np.load(tmp_path / "bundle" / DETECTOR_PROBABILITIES_FILE)

    def layouts(edge_keep):
        return avd_homes.dataset_layout(0, max_points=10, homes="small", edge_keep=edge_keep)

    def within_and_gap(checks):
        return -sum(c["within"] for c in checks), calibrate.worst_gap(checks)

    # every temperature: the default is the best keep given to every home, each home with test scans the best
    # for its own scans' checks; a scan's floors are those of its own moves, whatever the other homes have
    for temperature, entry in zip(temperatures, doc["home_edge_keep_search"], strict=True):
        scores = true_class_scores(at_temperature(probabilities, temperature), graph.visible)
        uniform = {k: calibrate.floors(calibrate.with_layout_moves(graph, layouts(k)), scores, keys)[1]
                   for k in edge_keeps}
        assert entry["edge_keep"] == min(edge_keeps, key=lambda k: within_and_gap(uniform[k]))
        homes = list(dict.fromkeys(calibrate.home_of(scan) for scan in calibrate.TEST_SCANS))
        assert list(entry["edge_keep_by_home"]) == homes
        for home, keep in entry["edge_keep_by_home"].items():
            def of_home(k):
                return [c for c in uniform[k] if c["scan"] != "average" and calibrate.home_of(c["scan"]) == home]
            assert keep == min(edge_keeps, key=lambda k: within_and_gap(of_home(k)))
        mixed = calibrate.with_layout_moves(graph, layouts({home: entry["edge_keep"] for home in avd_layout.HOMES}
                                                           | entry["edge_keep_by_home"]))
        checks = calibrate.floors(mixed, scores, keys)[1]
        for check in checks:
            if check["scan"] != "average":
                home_keep = entry["edge_keep_by_home"][calibrate.home_of(check["scan"])]
                assert check == next(c for c in uniform[home_keep] if (c["method"], c["scan"]) == (check["method"],
                                                                                                   check["scan"]))
        assert entry["checks_within"] == sum(c["within"] for c in checks)
        if temperature == doc["detector_temperature"]:
            assert doc["checks"] == checks          # the chosen temperature's rows are the floors of its mix
    best = min(doc["home_edge_keep_search"], key=calibrate.choice_key)
    assert (doc["edge_keep"], doc["edge_keep_by_home"], doc["detector_temperature"]) == (
        best["edge_keep"], best["edge_keep_by_home"], best["temperature"])
    assert set(doc["edge_keep_by_home"].values()) != {doc["edge_keep"]}      # the homes chose apart here
    at_one = [s for s in doc["edge_keep_search"] if s["edge_keep"] == 1.0 and s["temperature"] == 1.0][0]
    _, plain = calibrate.calibrate(tmp_path / "bundle", seeds=2, out_dir=tmp_path / "results", temperatures=[1.0])
    assert plain["temperature_search"][0]["average"] == at_one["average"]    # keep 1: the bundle's own moves
    assert "edge_keep 0.3, detector temperature 0.5:" in calibrate.summary(doc)
    (tmp_path / "results" / "edge.json").rename(tmp_path / "results" / f"{calibrate.EDGE_KEEP_FILE}.json")
    section = calibrate.report_section(tmp_path / "results")
    assert f"Edge keep (the share of free paths between neighbouring grid points that are moves, D8.6) " \
           f"**{doc['edge_keep']:g}** for the homes without test scans and, each home with test scans its own, " \
           + ", ".join(f"{home} {keep:g}" for home, keep in doc["edge_keep_by_home"].items()) in section
    for keep in edge_keeps:     # each candidate's best temperature
        entry = min((s for s in doc["edge_keep_search"] if s["edge_keep"] == keep), key=calibrate.choice_key)
        mark = "**" if keep == doc["edge_keep"] else ""
        assert f"| {mark}{keep:g}{mark} | {entry['temperature']:g} | {entry['checks_within']} of 20 |" in section


def test_the_edge_keep_search_refuses_a_bundle_its_render_did_not_make(tmp_path):
    graph, root = layout_bundle(tmp_path)
    info = json.loads((root / RENDER_INFO_FILE).read_text())
    write_json_atomic(root / RENDER_INFO_FILE, {**info, "max_points": 9})      # other grids
    with pytest.raises(ValueError, match="scan Home_001_1: its views are not those of the synthetic layout"):
        calibrate.calibrate(tmp_path / "bundle", seeds=1, out_dir=tmp_path / "results", edge_keeps=[0.5])
    write_json_atomic(root / RENDER_INFO_FILE, {**info, "edge_keep": 0.5})     # the same views, other moves
    with pytest.raises(ValueError, match="bundle: its moves are not those of the render in"):
        calibrate.calibrate(tmp_path / "bundle", seeds=1, out_dir=tmp_path / "results", edge_keeps=[0.5])
    (root / RENDER_INFO_FILE).unlink()
    with pytest.raises(ValueError, match="no render_info.json of this renderer"):
        calibrate.calibrate(tmp_path / "bundle", seeds=1, out_dir=tmp_path / "results", edge_keeps=[0.5])
    with pytest.raises(ValueError, match="applies nothing"):
        calibrate.calibrate(tmp_path / "bundle", seeds=1, out_dir=tmp_path / "results", edge_keeps=[0.5],
                            temperatures=[1.0], apply=True)


def test_the_temperature_search_keeps_the_nearest_and_apply_writes_it_into_the_bundle(tmp_path):
    graph, probabilities = chain_bundle(tmp_path / "bundle")
    temperatures = [0.5, 1.0, 2.0, 4.0]                               # at 4 no view scores above 0.8: no task
    _, doc = calibrate.calibrate(tmp_path / "bundle", seeds=2, out_dir=tmp_path / "results", temperatures=temperatures)
    assert doc["temperature_search"][-1]["worst_gap"] == np.inf
    section = calibrate.report_section(tmp_path / "results")          # from the file, where NaN and inf are null
    assert f"| **{doc['detector_temperature']:g}** |" in section and "| 4 | 0 of 20 | - | - | - |" in section
    assert set(doc["maps"]) == set(graph.scan_names)                   # a top-down map of every scan
    assert all((tmp_path / "results" / path).is_file() for path in doc["maps"].values())
    assert "![Home_001_1](calibration_maps/Home_001_1.png)" in section
    walks = [23 - v for v in range(23)]                                # GMES walks forward to the chain's end
    assert f"| Home_001_1 | 1.00 | 24 / 0 / 0 / 0 / 0 | 23 | {np.median(walks):g}, {np.percentile(walks, 90):g} | " \
           f"{np.median(walks):g}, {np.percentile(walks, 90):g} | [png](calibration_maps/Home_001_1.png) |" in section
    _, untested = calibrate.calibrate(tmp_path / "bundle", seeds=1, out_dir=tmp_path / "none", temperatures=[4.0])
    assert "| Home_001_1 | 24 | 24 | 1 | 0 | 1.000 | - | 11.3, 11.3 | 0.000 | - | - (off) | 0.242 | - (off) | 0.169 |" \
        in calibrate.report_section(tmp_path / "none")                 # a scan without tasks at the chosen one
    assert [s["temperature"] for s in doc["temperature_search"]] == temperatures
    gaps = [s["worst_gap"] for s in doc["temperature_search"]]
    assert len(set(gaps)) > 1                                          # the temperature changes the floors
    ranked = sorted(doc["temperature_search"], key=lambda s: (-s["checks_within"], s["worst_gap"]))
    chosen = ranked[0]["temperature"]
    assert doc["detector_temperature"] == chosen and not doc["applied"]
    scores = true_class_scores(at_temperature(probabilities, chosen), graph.visible)
    rows, checks = calibrate.floors(graph, scores, run_keys(0, [0, 1]))
    assert doc["checks"] == checks and calibrate.worst_gap(checks) == ranked[0]["worst_gap"]
    assert ranked[0]["checks_within"] == sum(c["within"] for c in checks)
    assert load_avd_bundle(tmp_path / "bundle").meta["detector"]["config"]["temperature"] == 1.0   # not applied

    _, applied = calibrate.calibrate(tmp_path / "bundle", seeds=2, out_dir=tmp_path / "results",
                                     temperatures=temperatures, apply=True)
    bundle = load_avd_bundle(tmp_path / "bundle", verify_checksums=True)
    np.testing.assert_array_equal(bundle.scores, scores)
    assert bundle.meta["detector"]["config"]["temperature"] == chosen and applied["applied"]
    assert bundle.meta["detector"]["mean_score_labelled"] == pytest.approx(scores[:, 1].mean())
    _, again = calibrate.calibrate(tmp_path / "bundle", seeds=2, out_dir=tmp_path / "results")
    assert again["checks"] == checks and again["detector_temperature"] == chosen   # the bundle's own scores


def test_a_bundle_without_the_detector_probabilities_is_a_one_line_error(tmp_path):
    chain_bundle(tmp_path / "bundle")                                  # as a bundle made before the file was kept
    (tmp_path / "bundle" / DETECTOR_PROBABILITIES_FILE).unlink()
    meta = json.loads((tmp_path / "bundle" / META_FILE).read_text())
    del meta["files"][DETECTOR_PROBABILITIES_FILE]
    (tmp_path / "bundle" / META_FILE).write_text(json.dumps(meta))
    with pytest.raises(BundleError, match="detector_probabilities.npy: missing"):
        calibrate.calibrate(tmp_path / "bundle", seeds=1, out_dir=tmp_path / "results", temperatures=[1.0])


def test_the_home_scales_hold_the_edge_keep_the_committed_search_chose():
    path = Path(__file__).parents[1] / "results" / f"{calibrate.EDGE_KEEP_FILE}.json"
    doc = json.loads(path.read_text())
    homes = doc["dataset"]["render"]["homes"]
    scale = avd_layout.HOME_SCALES[homes]
    assert (scale.edge_keep, scale.edge_keep_by_home) == (doc["edge_keep"], doc["edge_keep_by_home"])
    best = min(doc["home_edge_keep_search"], key=calibrate.choice_key)
    assert (doc["edge_keep"], doc["edge_keep_by_home"]) == (best["edge_keep"], best["edge_keep_by_home"])
    assert sorted({s["edge_keep"] for s in doc["edge_keep_search"]}) == list(calibrate.EDGE_KEEPS)
