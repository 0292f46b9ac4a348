"""AVD reader/writer: round trips through the real layout, and one test per malformed input."""

import json
import shutil

import cv2
import numpy as np
import pytest
import scipy.io

from aodjax.actions import BACKWARD, FORWARD, LEFT, RIGHT, ROTATE_CCW, ROTATE_CW
from aodjax.graph import GRAPH_FORMAT_VERSION, BundleError, ViewGraph
from precompute.avd_io import (AVDFormatError, MAT_STRUCT_FIELDS, depth_name, difficulty_of_box, read_avd,
                               read_instance_map)
from precompute.avd_write import ScanRecord, write_avd_scan, write_instance_map

WIDTH, HEIGHT = 32, 24
INSTANCES = {0: "background", 1: "advil_liqui_gels", 2: "red_bull", 3: "red_cup"}


def tiny_scan(name="Home_001_1", points=2, headings=4, seed=0) -> ScanRecord:
    """points grid points on a line x headings views each; forward/backward along heading 0."""
    rng = np.random.default_rng(seed)
    scene, scan_number = int(name.split("_")[1]), int(name.split("_")[2])
    prefix = f"{0 if name.startswith('Home') else 1}{scene:03d}{scan_number}"
    n = points * headings
    image_names = [f"{prefix}{i + 1:06d}0101.jpg" for i in range(n)]
    moves = np.full((n, 6), -1, np.int32)
    for v in range(n):
        point, heading = divmod(v, headings)
        moves[v, ROTATE_CW] = point * headings + (heading + 1) % headings
        moves[v, ROTATE_CCW] = point * headings + (heading - 1) % headings
        if heading == 0 and point + 1 < points:
            moves[v, FORWARD] = v + headings
        if heading == 0 and point > 0:
            moves[v, BACKWARD] = v - headings
        if heading == 1 and point + 1 < points:
            moves[v, LEFT] = v + headings
        if heading == 1 and point > 0:
            moves[v, RIGHT] = v - headings
    boxes = []
    for v in range(n):
        view_boxes = []
        for instance_id in rng.choice([1, 2, 3], size=rng.integers(0, 3), replace=False):
            x0, y0 = int(rng.integers(0, WIDTH - 8)), int(rng.integers(0, HEIGHT - 8))
            x1, y1 = x0 + int(rng.integers(2, 8)), y0 + int(rng.integers(2, 8))
            view_boxes.append((x0, y0, x1, y1, int(instance_id), difficulty_of_box(x1 - x0, y1 - y0, WIDTH, HEIGHT)))
        boxes.append(view_boxes)
    angles = np.arange(n) % headings * 2 * np.pi / headings
    direction = np.stack([np.sin(angles), np.zeros(n), np.cos(angles)], -1)
    world_pos = np.stack([np.arange(n) // headings * 0.3, np.full(n, 1.2), np.zeros(n)], -1)
    R = np.stack([np.array([[np.cos(a), 0, -np.sin(a)], [0, 1, 0], [np.sin(a), 0, np.cos(a)]]) for a in angles])
    R[-1] = np.nan  # one view the reconstruction missed
    t = -np.einsum("nij,nj->ni", R, world_pos)
    return ScanRecord(
        name=name, image_names=image_names,
        rgb=[rng.integers(0, 256, (HEIGHT, WIDTH, 3), dtype=np.uint8) for _ in range(n)],
        depth=lambda i: np.full((HEIGHT, WIDTH), 1000 + i, np.uint16),  # callables stream, as a renderer would
        moves=moves, boxes=boxes, world_pos=world_pos, direction=direction, R=R, t=t,
        cluster_id=np.arange(n) // headings, scale=1000.0, present_instances=["advil_liqui_gels", "red_bull", "red_cup"])


def write_root(tmp_path, *scans):
    write_instance_map(tmp_path, INSTANCES)
    for scan in scans:
        write_avd_scan(tmp_path, scan)
    return tmp_path


def assert_graph_matches(graph, scan: ScanRecord, views, cluster_offset=0):
    offset = views[0]
    assert graph.image_names[views[0]:views[-1] + 1] == tuple(scan.image_names)
    np.testing.assert_array_equal(graph.next[views], np.where(scan.moves >= 0, scan.moves + offset, -1))
    expected_visible = np.zeros((len(views), len(INSTANCES)), bool)
    for v, view_boxes in enumerate(scan.boxes):
        for x0, y0, x1, y1, k, d in view_boxes:
            expected_visible[v, k] = True
            np.testing.assert_array_equal(graph.boxes[views[v], k], [x0, y0, x1, y1])
            assert graph.difficulty[views[v], k] == d
    np.testing.assert_array_equal(graph.visible[views], expected_visible)
    assert (graph.difficulty[views][~expected_visible] == 0).all()
    reconstructed = np.isfinite(scan.R).all(axis=(1, 2))
    np.testing.assert_allclose(graph.position[views][reconstructed], scan.world_pos[reconstructed] * scan.scale,
                               rtol=1e-6)
    np.testing.assert_allclose(graph.direction[views][reconstructed], scan.direction[reconstructed], atol=1e-6)
    assert np.isnan(graph.position[views][~reconstructed]).all()
    assert np.isnan(graph.direction[views][~reconstructed]).all()
    np.testing.assert_array_equal(graph.cluster[views], scan.cluster_id + cluster_offset)


# ====================================================================== round trips
def test_round_trip_one_scan(tmp_path):
    scan = tiny_scan()
    graph = read_avd(write_root(tmp_path, scan))
    assert graph.num_views == 8 and graph.image_size == (WIDTH, HEIGHT)
    assert graph.scan_names == ("Home_001_1",) and graph.instance_names == tuple(INSTANCES.values())
    assert_graph_matches(graph, scan, np.arange(8))
    assert read_instance_map(tmp_path) == {name: k for k, name in INSTANCES.items()}


def test_same_scan_gives_the_same_bytes(tmp_path):
    for run in ("a", "b"):
        write_avd_scan(tmp_path / run, tiny_scan())
    for path in sorted((tmp_path / "a" / "Home_001_1").rglob("*")):
        if path.is_file():
            twin = tmp_path / "b" / path.relative_to(tmp_path / "a")
            assert path.read_bytes() == twin.read_bytes(), path.name


def test_written_layout_is_the_real_one(tmp_path):
    scan = tiny_scan()
    write_root(tmp_path, scan)
    folder = tmp_path / scan.name
    assert sorted(p.name for p in tmp_path.iterdir()) == ["Home_001_1", "instance_id_map.txt"]  # no temp left
    annotations = json.loads((folder / "annotations.json").read_text())
    entry = annotations[scan.image_names[0]]
    assert set(entry) == {"bounding_boxes", "rotate_cw", "rotate_ccw", "left", "right", "forward", "backward"}
    assert entry["backward"] == "" and entry["forward"] == scan.image_names[4]
    structs = scipy.io.loadmat(str(folder / "image_structs.mat"))["image_structs"][0]
    assert structs.dtype.names == MAT_STRUCT_FIELDS
    assert structs[0]["image_name"][0] == scan.image_names[0] and structs[-1]["R"].size == 0
    assert (folder / "high_res_depth" / depth_name(scan.image_names[0])).is_file()
    assert (folder / "present_instance_names.txt").read_text().split() == scan.present_instances


def test_two_scans_concatenate(tmp_path):
    first, second = tiny_scan("Home_001_1", seed=1), tiny_scan("Office_001_1", points=3, headings=2, seed=2)
    write_root(tmp_path, first, second)
    graph = read_avd(tmp_path, ["Office_001_1", "Home_001_1"])  # the given order numbers the views
    assert graph.scan_names == ("Office_001_1", "Home_001_1") and graph.num_views == 6 + 8
    np.testing.assert_array_equal(graph.scan_of_view, [0] * 6 + [1] * 8)
    assert_graph_matches(graph, second, np.arange(6))
    assert_graph_matches(graph, first, np.arange(6, 14), cluster_offset=3)  # grid point ids unique over scans
    np.testing.assert_array_equal(graph.views_of_scan("Home_001_1"), np.arange(6, 14))


def test_mat_names_without_extension_are_accepted(tmp_path):
    write_root(tmp_path, tiny_scan())
    path = tmp_path / "Home_001_1" / "image_structs.mat"
    mat = scipy.io.loadmat(str(path))
    for s in mat["image_structs"][0]:
        s["image_name"] = np.array([s["image_name"][0].removesuffix(".jpg")])
    scipy.io.savemat(str(path), {"image_structs": mat["image_structs"], "scale": mat["scale"]})
    assert read_avd(tmp_path).num_views == 8


def test_rewriting_a_scan_replaces_it(tmp_path):
    write_root(tmp_path, tiny_scan(points=3))
    write_avd_scan(tmp_path, tiny_scan(points=2))
    assert read_avd(tmp_path).num_views == 8


def test_failed_write_leaves_no_half_scan(tmp_path):
    scan = tiny_scan()
    scan.depth = lambda i: np.zeros((HEIGHT, WIDTH), np.float32)  # wrong dtype, found while writing
    with pytest.raises(ValueError, match="depth must be uint16"):
        write_avd_scan(tmp_path, scan)
    assert list(tmp_path.iterdir()) == []


# ====================================================================== difficulty
def test_difficulty_of_box_buckets():
    assert difficulty_of_box(300, 100, 1920, 1080) == 1
    assert difficulty_of_box(100, 300, 1920, 1080) == 1   # larger side, smaller side
    assert difficulty_of_box(299, 100, 1920, 1080) == 2
    assert difficulty_of_box(200, 75, 1920, 1080) == 2
    assert difficulty_of_box(100, 50, 1920, 1080) == 3
    assert difficulty_of_box(50, 30, 1920, 1080) == 4
    assert difficulty_of_box(49, 30, 1920, 1080) == 5
    assert difficulty_of_box(150, 50, 960, 540) == 1      # thresholds scale with the image
    assert difficulty_of_box(25, 15, 960, 540) == 4


# ====================================================================== validation
def edit_annotations(root, edit, scan="Home_001_1"):
    path = root / scan / "annotations.json"
    annotations = json.loads(path.read_text())
    edit(annotations)
    path.write_text(json.dumps(annotations))


def assert_read_fails(root, message, tmp_path):
    """read_avd raises one line containing message, and a read-then-save pipeline writes no bundle."""
    bundle = tmp_path / "bundle" / "graph.npz"
    with pytest.raises(AVDFormatError) as error:
        read_avd(root).save(bundle)
    assert message in str(error.value) and "\n" not in str(error.value)
    assert not bundle.parent.exists()
    return str(error.value)


@pytest.fixture
def root(tmp_path):
    return write_root(tmp_path / "avd", tiny_scan())


def test_malformed_json(root, tmp_path):
    (root / "Home_001_1" / "annotations.json").write_text('{"000110000010101.jpg": {')
    assert_read_fails(root, "Home_001_1/annotations.json: malformed JSON (line 1", tmp_path)


def test_move_to_missing_image(root, tmp_path):
    edit_annotations(root, lambda a: a["000110000010101.jpg"].update(forward="000110000990101.jpg"))
    assert_read_fails(root, "Home_001_1/annotations.json: image 000110000010101.jpg: forward: "
                            "points to 000110000990101.jpg, which is not an image of this scan", tmp_path)


def test_box_with_xmin_not_below_xmax(root, tmp_path):
    edit_annotations(root, lambda a: a["000110000010101.jpg"].update(bounding_boxes=[[20, 2, 10, 8, 1, 5]]))
    assert_read_fails(root, "Home_001_1/annotations.json: image 000110000010101.jpg: bounding_boxes[0]: "
                            "xmin 20 >= xmax 10", tmp_path)


def test_box_with_ymin_not_below_ymax(root, tmp_path):
    edit_annotations(root, lambda a: a["000110000010101.jpg"].update(bounding_boxes=[[2, 9, 10, 9, 1, 5]]))
    assert_read_fails(root, "bounding_boxes[0]: ymin 9 >= ymax 9", tmp_path)


def test_box_outside_the_image(root, tmp_path):
    edit_annotations(root, lambda a: a["000110000020101.jpg"].update(
        bounding_boxes=[[1, 1, 5, 5, 2, 5], [20, 10, 33, 20, 1, 5]]))
    assert_read_fails(root, "Home_001_1/annotations.json: image 000110000020101.jpg: bounding_boxes[1]: "
                            "box (20, 10, 33, 20) outside the 32x24 image", tmp_path)


def test_unknown_instance_id(root, tmp_path):
    edit_annotations(root, lambda a: a["000110000010101.jpg"].update(bounding_boxes=[[1, 1, 5, 5, 7, 5]]))
    assert_read_fails(root, "image 000110000010101.jpg: bounding_boxes[0]: unknown instance id 7", tmp_path)


def test_image_size_from_the_first_view_whose_images_read(root):
    """A missing or damaged image is left to precompute's integrity pass (tests/test_integrity.py), which
    lists them all; read_avd takes the scan's size from the first view whose RGB and depth images read."""
    scan = root / "Home_001_1"
    (scan / "jpg_rgb" / "000110000010101.jpg").unlink()
    cv2.imwrite(str(scan / "high_res_depth" / "000110000020103.png"), np.zeros((5, 7), np.uint16))  # wrong size
    (scan / "high_res_depth" / "000110000030103.png").write_bytes(b"")
    graph = read_avd(root)
    assert graph.image_size == (WIDTH, HEIGHT) and graph.num_views == 8


def test_missing_image_folder(root, tmp_path):
    shutil.rmtree(root / "Home_001_1" / "high_res_depth")
    assert_read_fails(root, "Home_001_1/high_res_depth: folder not found", tmp_path)


def test_no_view_with_readable_images(root, tmp_path):
    for depth in (root / "Home_001_1" / "high_res_depth").iterdir():
        depth.write_bytes(b"")
    assert_read_fails(root, "Home_001_1: no view has a readable RGB image (jpg_rgb) and a readable 16-bit", tmp_path)


def test_mat_names_disagree_with_json(root, tmp_path):
    path = root / "Home_001_1" / "image_structs.mat"
    mat = scipy.io.loadmat(str(path))
    mat["image_structs"][0][2]["image_name"] = np.array(["000110000770101.jpg"])
    scipy.io.savemat(str(path), {"image_structs": mat["image_structs"], "scale": mat["scale"]})
    assert_read_fails(root, "Home_001_1/image_structs.mat: image 000110000770101.jpg: image_name: "
                            "not in annotations.json", tmp_path)


def test_mat_lacking_an_image_of_the_json(root, tmp_path):
    path = root / "Home_001_1" / "image_structs.mat"
    mat = scipy.io.loadmat(str(path))
    scipy.io.savemat(str(path), {"image_structs": mat["image_structs"][:, :-1], "scale": mat["scale"]})
    assert_read_fails(root, "Home_001_1/image_structs.mat: image 000110000080101.jpg: image_name: "
                            "in annotations.json but not in image_structs", tmp_path)


def test_empty_scan(root, tmp_path):
    (root / "Home_001_1" / "annotations.json").write_text("{}")
    assert_read_fails(root, "Home_001_1/annotations.json: empty scan (no images)", tmp_path)


def test_missing_scan_folder(root):
    with pytest.raises(AVDFormatError, match="Home_009_1: scan folder not found"):
        read_avd(root, ["Home_001_1", "Home_009_1"])


def test_scan_listed_twice(root):
    with pytest.raises(AVDFormatError, match="Home_001_1: scan listed twice"):
        read_avd(root, ["Home_001_1", "Home_001_1"])


def test_missing_move_key(root, tmp_path):
    edit_annotations(root, lambda a: a["000110000020101.jpg"].pop("rotate_cw"))
    assert_read_fails(root, "image 000110000020101.jpg: rotate_cw: move missing", tmp_path)


def test_missing_root(tmp_path):
    with pytest.raises(AVDFormatError, match="AVD root folder not found"):
        read_avd(tmp_path / "nowhere")


def test_root_without_scans(tmp_path):
    write_instance_map(tmp_path, INSTANCES)
    with pytest.raises(AVDFormatError, match="no scan folders"):
        read_avd(tmp_path)
    with pytest.raises(AVDFormatError, match="no scans given"):
        read_avd(tmp_path, [])


# ====================================================================== ViewGraph bundle
def test_view_graph_save_load_round_trip(root, tmp_path):
    graph = read_avd(root)
    graph.save(tmp_path / "graph.npz")
    loaded = ViewGraph.load(tmp_path / "graph.npz")
    for field in ("next", "boxes", "visible", "difficulty", "scan_of_view", "position", "direction", "cluster"):
        np.testing.assert_array_equal(getattr(loaded, field), getattr(graph, field))
    for field in ("image_size", "scan_names", "image_names", "instance_names"):
        assert getattr(loaded, field) == getattr(graph, field)


def test_view_graph_load_rejects_truncated_and_other_versions(root, tmp_path):
    path = tmp_path / "graph.npz"
    read_avd(root).save(path)
    with np.load(path) as z:
        arrays = {name: z[name] for name in z.files}
    arrays["format_version"] = np.asarray(GRAPH_FORMAT_VERSION + 1)
    np.savez(tmp_path / "newer.npz", **arrays)
    with pytest.raises(BundleError, match="format version"):
        ViewGraph.load(tmp_path / "newer.npz")
    path.write_bytes(path.read_bytes()[:200])
    with pytest.raises(BundleError, match="unreadable view graph bundle"):
        ViewGraph.load(path)
