"""Synthetic AVD: layout rules on the full dataset, and one home (two scans) rendered small and read back."""

import dataclasses
import json
import warnings

import cv2
import numpy as np
import pytest

from aodjax.actions import BACKWARD, FORWARD, INVERSE, LEFT, RIGHT, ROTATE_CCW, ROTATE_CW
from aodjax.gmes import NOT_LABELLED, OK, graph_gmes
from precompute import avd_io
from precompute.synth import avd_homes, avd_layout, catalog
from precompute.synth.avd_render import CONTACT_SHEET_FILE, render_synthetic_avd, rendered_layouts

PUBLIC_SCANS = ["Home_001_1", "Home_001_2", "Home_002_1", "Home_003_1", "Home_003_2", "Home_004_1", "Home_004_2",
                "Home_005_1", "Home_005_2", "Home_006_1", "Home_008_1", "Home_014_1", "Home_014_2", "Office_001_1"]
SMALL = (128, 72)
HOME = ["Home_005_1", "Home_005_2"]
SMALL_POINTS = 36  # a reduced grid keeps the rendering tests short
RENDERED_HOMES = "small"  # the rendering tests' scale: a reduced grid covers its homes (the layout tests take both)


@pytest.fixture(scope="module", params=sorted(avd_layout.HOME_SCALES))
def layouts(request):
    return avd_homes.dataset_layout(0, homes=request.param)


@pytest.fixture(scope="module")
def small_layouts():
    return avd_homes.dataset_layout(0, max_points=SMALL_POINTS, homes=RENDERED_HOMES)


@pytest.fixture(scope="module")
def rendered(tmp_path_factory):
    """One home, both scans, on a reduced grid at 128x72 (+ 2 object images per instance)."""
    base = tmp_path_factory.mktemp("synth")
    root, objects = base / "avd", base / "objects"
    stats = render_synthetic_avd(root, objects, image_size=SMALL, seed=0, scans=HOME, workers=2,
                                 max_points=SMALL_POINTS, objects_per_instance=2, homes=RENDERED_HOMES)
    return root, objects, stats


# ---------------------------------------------------------------- layout (no rendering)
def scale_of(layouts) -> avd_layout.HomeScale:
    (name,) = [n for n, scale in avd_layout.HOME_SCALES.items()
               if all(scale.min_points <= len(s.points) <= scale.max_points for s in layouts.values())]
    return avd_layout.HOME_SCALES[name]


def test_scans_are_the_public_ones_with_enough_points_and_targets(layouts):
    assert list(layouts) == PUBLIC_SCANS
    scale = scale_of(layouts)
    room_counts = (*scale.home_rooms, *scale.office_rooms)
    for scan in layouts.values():
        assert scale.min_targets <= len(scan.targets) <= scale.max_targets, scan.name
        assert min(room_counts) <= len(scan.home.rooms) <= max(room_counts)
        assert len({p.surface for p in scan.targets}) >= 2, f"{scan.name}: targets on one kind of surface only"
        assert max(p.z for p in scan.targets) - min(p.z for p in scan.targets) > 0.3


def test_the_avd_scale_spreads_its_grids_over_the_real_range_and_over_rooms():
    scale = avd_layout.HOME_SCALES["avd"]
    layouts = avd_homes.dataset_layout(0, homes="avd")
    points = np.array([len(s.points) for s in layouts.values()])
    assert (points >= scale.min_points).all() and (points <= scale.max_points).all()
    assert 80 <= points.mean() <= 130 and points.max() - points.min() > 60     # the real AVD: 58-201, mean ~100
    for scan in layouts.values():
        # a door joins rooms: the grid reaches more than one of them
        x, y = scan.points[:, 0, None], scan.points[:, 1, None]
        rooms = np.array([[r.x0, r.y0, r.x1, r.y1] for r in scan.home.rooms])
        inside = (x > rooms[:, 0]) & (x < rooms[:, 2]) & (y > rooms[:, 1]) & (y < rooms[:, 3])
        assert (inside.sum(0) > 0).sum() >= 2, scan.name


def test_a_layout_is_decided_by_its_seed():
    first, again = avd_homes.dataset_layout(3, homes="small"), avd_homes.dataset_layout(3, homes="small")
    other = avd_homes.dataset_layout(4, homes="small")
    for name in PUBLIC_SCANS:
        assert np.array_equal(first[name].points, again[name].points) and first[name].targets == again[name].targets
        assert np.array_equal(first[name].moves, again[name].moves)
    assert any(len(first[n].points) != len(other[n].points) or first[n].targets != other[n].targets
               for n in PUBLIC_SCANS)


def lattice_table(width: int, height: int) -> np.ndarray:
    """The neighbour table of a full width x height lattice (the _NEIGHBOURS directions)."""
    index = np.arange(width * height).reshape(width, height)
    table = np.full((width * height, 8), -1)
    for (x, y), i in np.ndenumerate(index):
        for d, (dx, dy) in enumerate(avd_homes._NEIGHBOURS):
            if 0 <= x + dx < width and 0 <= y + dy < height:
                table[i, d] = index[x + dx, y + dy]
    return table


def edge_set(table: np.ndarray) -> set:
    return {(i, int(j)) for i, row in enumerate(table) for j in row if j >= 0}


def connected(table: np.ndarray) -> bool:
    seen, stack = {0}, [0]
    while stack:
        for j in table[stack.pop()]:
            if j >= 0 and int(j) not in seen:
                seen.add(int(j))
                stack.append(int(j))
    return len(seen) == len(table)


def test_captured_edges_keep_a_share_of_the_paths_both_ways_and_the_lattice_connected():
    table = lattice_table(9, 7)
    every = edge_set(table)
    assert avd_homes.captured_edges(table, 1.0, None) is table            # keep 1: nothing drawn
    for keep in (0.0, 0.3, 0.7):
        kept = avd_homes.captured_edges(table, keep, np.random.default_rng(1))
        edges = edge_set(kept)
        assert edges <= every and {(j, i) for i, j in edges} == edges       # both directions together
        assert connected(kept)
        # the direction of a kept path is its lattice direction
        assert all(kept[i, d] in (-1, table[i, d]) for i in range(len(table)) for d in range(8))
        if keep == 0.0:
            assert len(edges) // 2 == len(table) - 1                        # a spanning tree alone
        else:   # about keep of the paths, and never fewer than a spanning tree
            assert len(edges) // 2 >= max(len(table) - 1, 0.6 * keep * len(every) // 2)
        again = avd_homes.captured_edges(table, keep, np.random.default_rng(1))
        assert np.array_equal(kept, again)


def test_edge_keep_thins_the_moves_alone_and_keeps_each_scan_connected():
    every, thinned = avd_homes.dataset_layout(0, homes="small"), avd_homes.dataset_layout(0, homes="small",
                                                                                           edge_keep=0.4)
    for name in PUBLIC_SCANS:
        a, b = every[name], thinned[name]
        assert np.array_equal(a.points, b.points) and a.targets == b.targets and a.clutter == b.clutter
        assert a.light == b.light
        kept, all_moves = b.moves[:, LEFT:] >= 0, a.moves[:, LEFT:] >= 0
        assert (~kept | all_moves).all() and np.array_equal(b.moves[:, :LEFT], a.moves[:, :LEFT])
        assert np.array_equal(b.moves[:, LEFT:][kept], a.moves[:, LEFT:][kept])
        assert 0.3 < kept.sum() / all_moves.sum() < 0.75, name
        translations = np.concatenate([b.moves[k::12, LEFT:] // 12 for k in range(12)], 1)   # grid point -> points
        assert connected(translations), name
    with pytest.raises(ValueError, match="edge_keep = 1.5: a chance"):
        avd_homes.dataset_layout(0, homes="small", edge_keep=1.5)


def test_a_home_of_its_own_edge_keep_thins_its_scans_moves_and_no_others():
    every = avd_homes.dataset_layout(0, homes="small")
    own = avd_homes.dataset_layout(0, homes="small", edge_keep={"Home_014": 0.4})
    thinned = avd_homes.dataset_layout(0, homes="small", edge_keep=0.4)
    for name in PUBLIC_SCANS:
        expected = thinned[name] if name.startswith("Home_014_") else every[name]
        assert np.array_equal(own[name].moves, expected.moves), name
    scale = dataclasses.replace(avd_layout.HOME_SCALES["small"], edge_keep_by_home={"Home_014": 0.4})
    assert scale.edge_keeps() == {home: 0.4 if home == "Home_014" else 1.0 for home in avd_layout.HOMES}
    assert scale.edge_keeps(0.2) == dict.fromkeys(avd_layout.HOMES, 0.2)            # one value: every home
    with pytest.raises(ValueError, match="edge_keep of 'Home_099': not a home of the synthetic scans"):
        avd_homes.dataset_layout(0, homes="small", edge_keep={"Home_099": 0.5})


def test_an_unknown_home_scale_is_refused_by_name():
    with pytest.raises(ValueError, match="homes = 'huge': one of"):
        avd_homes.dataset_layout(0, homes="huge")


def test_every_instance_is_used_and_look_alikes_share_a_shape(layouts):
    scans_of = {i: sum(i in s.present_ids for s in layouts.values()) for i in range(1, 34)}
    assert min(scans_of.values()) >= 2, scans_of
    shape_of = {inst.id: inst.shape for inst in catalog.INSTANCES}
    for group in catalog.LOOK_ALIKE_GROUPS:
        shapes = {(shape_of[i].kind, shape_of[i].size, shape_of[i].source, shape_of[i].texture) for i in group}
        assert len(shapes) == 1 and len({shape_of[i].rgba for i in group}) == len(group)


def test_second_scan_has_instances_moved_removed_and_added(layouts):
    for name in PUBLIC_SCANS:
        if not name.endswith("_2"):
            continue
        first, second = layouts[name[:-1] + "1"], layouts[name]
        assert first.home is second.home  # the same rooms and furniture
        pose1 = {p.instance_id: (p.x, p.y, p.z) for p in first.targets}
        pose2 = {p.instance_id: (p.x, p.y, p.z) for p in second.targets}
        assert set(pose1) - set(pose2), f"{name}: nothing removed"
        assert set(pose2) - set(pose1), f"{name}: nothing added"
        assert any(pose1[i] != pose2[i] for i in set(pose1) & set(pose2)), f"{name}: nothing moved"
        assert any(pose1[i] == pose2[i] for i in set(pose1) & set(pose2)), f"{name}: nothing kept"


def test_moves_follow_the_lattice_and_invert(layouts):
    for scan in layouts.values():
        moves, n = scan.moves, scan.num_views
        views = np.arange(n)
        assert (moves[:, ROTATE_CW] >= 0).all() and (moves[:, ROTATE_CCW] >= 0).all()
        assert (moves[moves[:, ROTATE_CCW], ROTATE_CW] == views).all()
        for move in (LEFT, RIGHT, FORWARD, BACKWARD):
            ok = moves[:, move] >= 0
            assert ok.any()
            # the inverse move leads back; a translation keeps the heading
            assert (moves[moves[ok, move], INVERSE[move]] == views[ok]).all()
            assert (moves[ok, move] % 12 == views[ok] % 12).all()
            step = scan.points[moves[ok, move] // 12] - scan.points[views[ok] // 12]
            assert np.allclose(np.round(np.abs(step) / avd_layout.GRID_STEP), np.abs(step) / avd_layout.GRID_STEP)
            assert np.abs(step).max() < 0.31 and np.linalg.norm(step, axis=1).min() > 0.29
        # forward goes to the neighbour closest to the heading: never more than 15 degrees off
        ok = moves[:, FORWARD] >= 0
        step = scan.points[moves[ok, FORWARD] // 12] - scan.points[views[ok] // 12]
        heading = np.deg2rad(30 * (views[ok] % 12))
        cosine = (step * np.stack([np.cos(heading), np.sin(heading)], 1)).sum(1)
        assert (cosine / np.linalg.norm(step, axis=1) > np.cos(np.deg2rad(15.1))).all()


def test_poses_follow_the_mat_conventions(layouts):
    poses = layouts["Home_001_1"].avd_poses()
    R, t = poses["R"], poses["t"]
    assert np.allclose(R @ np.transpose(R, (0, 2, 1)), np.eye(3), atol=1e-9)
    assert np.allclose(np.einsum("nji,nj->ni", R, -t), poses["world_pos"])
    assert np.allclose(R[:, 2], poses["direction"])
    assert np.allclose(poses["world_pos"][:, 1], avd_layout.CAMERA_HEIGHT)  # y is up, one camera height
    assert (poses["direction"][:, 1] < 0).all()  # aimed slightly down
    assert (poses["cluster_id"] == np.arange(len(t)) // 12).all()


# ---------------------------------------------------------------- one home rendered
def test_reader_loads_without_warning_and_round_trips(rendered, small_layouts):
    root, _, stats = rendered
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        graph = avd_io.read_avd(root)
    assert graph.scan_names == tuple(HOME) and graph.image_size == SMALL
    assert avd_io.read_instance_map(root) == {name: i for i, name in catalog.NAMES_BY_ID.items()}
    for name in HOME:
        layout, views = small_layouts[name], graph.views_of_scan(name)
        assert len(views) == layout.num_views == stats["points_per_scan"][name] * 12
        assert list(graph.image_names[v] for v in views) == layout.image_names()
        local = np.where(graph.next[views] >= 0, graph.next[views] - views[0], -1)
        assert (local == layout.moves).all()
        assert (rendered_layouts(root)[name].moves == layout.moves).all()    # render_info.json rebuilds it
        poses = layout.avd_poses()
        assert np.allclose(graph.position[views], poses["world_pos"] * avd_layout.SCALE, atol=1e-2)
        present = (root / name / avd_io.PRESENT_INSTANCES_FILE).read_text().split()
        seen = sorted(set(np.flatnonzero(graph.visible[views].any(0))))
        assert present == [catalog.NAMES_BY_ID[i] for i in seen] and set(seen) <= set(layout.present_ids)
        assert len(seen) >= avd_layout.HOME_SCALES[RENDERED_HOMES].min_targets
        annotations = json.loads((root / name / avd_io.ANNOTATIONS_FILE).read_text())
        for v in views[::37]:
            for x0, y0, x1, y1, k, difficulty in annotations[graph.image_names[v]]["bounding_boxes"]:
                assert graph.visible[v, k] and tuple(graph.boxes[v, k]) == (x0, y0, x1, y1)
                assert difficulty == avd_io.difficulty_of_box(x1 - x0, y1 - y0, *SMALL)
                assert k in layout.present_ids


def test_images_and_depth_are_real_pictures(rendered):
    root, _, _ = rendered
    names = sorted((root / HOME[0] / avd_io.RGB_DIR).iterdir())[::23]
    rgb = np.stack([cv2.imread(str(name)) for name in names])
    depth = np.stack([cv2.imread(str(root / HOME[0] / avd_io.DEPTH_DIR / avd_io.depth_name(name.name)),
                                 cv2.IMREAD_UNCHANGED) for name in names])
    contrast = rgb.std(axis=(1, 2, 3))  # a view close to a bare wall is nearly flat, but never blank
    assert rgb.shape[1:] == (SMALL[1], SMALL[0], 3) and contrast.min() > 1 and np.median(contrast) > 15
    assert depth.dtype == np.uint16 and depth.shape == rgb.shape[:3]
    valid = depth[depth > 0]  # 0 = missing: nearer than the sensor's range, depth edges
    assert valid.size > 0.7 * depth.size and 500 <= np.median(valid) <= 6000  # millimetres inside a room
    assert (root / CONTACT_SHEET_FILE).is_file()


def test_instances_are_seen_often_small_truncated_and_occluded(rendered):
    _, _, stats = rendered
    instances = stats["instances"]
    assert len(instances) >= avd_layout.HOME_SCALES[RENDERED_HOMES].min_targets
    totals = {key: sum(c[key] for c in instances.values()) for key in ("small", "truncated", "occluded")}
    assert all(v > 0 for v in totals.values()), totals
    for name, counts in instances.items():  # on the reduced grid; the full set has hundreds per instance
        assert counts["views"] >= 5, (name, counts)
        assert counts["labelled"] >= 3, (name, counts)
    assert np.median([c["views"] for c in instances.values()]) >= 30


def test_gmes_finds_end_states_for_most_tasks(rendered):
    root, _, stats = rendered
    graph = avd_io.read_avd(root)
    status = np.asarray(graph_gmes(graph).status)
    starts = status != NOT_LABELLED
    assert starts.sum() > 100
    assert (status[starts] == OK).mean() >= 0.7
    assert stats["gmes"]["fraction_with_end_state"] == pytest.approx((status[starts] == OK).mean(), abs=1e-3)


def test_object_images_have_boxes(rendered):
    _, objects, _ = rendered
    annotations = json.loads((objects / "annotations.json").read_text())
    assert len(annotations) == 33 * 2
    assert {a["instance_id"] for a in annotations.values()} == set(range(1, 34))
    for name, entry in list(annotations.items())[::7]:
        assert name.split("/")[0] == catalog.NAMES_BY_ID[entry["instance_id"]]
        image = cv2.imread(str(objects / name))
        x0, y0, x1, y1 = entry["box"]
        assert image.shape == (SMALL[1], SMALL[0], 3) and 0 <= x0 < x1 <= SMALL[0] and 0 <= y0 < y1 <= SMALL[1]


def test_rerun_skips_and_same_seed_gives_identical_data(rendered, tmp_path):
    root, objects, _ = rendered
    again = render_synthetic_avd(root, objects, image_size=SMALL, seed=0, scans=HOME, workers=2,
                                 max_points=SMALL_POINTS, objects_per_instance=2, gmes=False, homes=RENDERED_HOMES)
    assert again["skipped_scans"] == HOME and again["object_images_skipped"] and again["rendered_images"] == 0
    fresh = render_synthetic_avd(tmp_path / "avd", tmp_path / "objects", image_size=SMALL, seed=0, scans=HOME[:1],
                                 workers=2, max_points=SMALL_POINTS, objects_per_instance=2, gmes=False,
                                 homes=RENDERED_HOMES)
    assert fresh["rendered_images"] > 0
    for path in ("annotations.json", "present_instance_names.txt"):
        assert (root / HOME[0] / path).read_bytes() == (tmp_path / "avd" / HOME[0] / path).read_bytes()
    for folder in (avd_io.RGB_DIR, avd_io.DEPTH_DIR):
        for file in sorted((root / HOME[0] / folder).iterdir())[::50]:
            assert file.read_bytes() == (tmp_path / "avd" / HOME[0] / folder / file.name).read_bytes()
    assert (objects / "annotations.json").read_bytes() == (tmp_path / "objects" / "annotations.json").read_bytes()
