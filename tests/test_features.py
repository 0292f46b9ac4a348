"""View features and the whole bundle on a tiny AVD root: shapes, resumability, bad input."""

import json

import cv2
import numpy as np
import pytest

from aodjax.bundle import DETECTOR_PROBABILITIES_FILE, META_FILE, load_avd_bundle
from aodjax.graph import BundleError
from precompute import features
from precompute.avd_io import depth_name
from precompute.avd_write import ScanRecord, write_avd_scan, write_instance_map
from precompute.backbones import BackboneError
from precompute.detector import true_class_scores
from precompute.pipeline import precompute_avd

WIDTH, HEIGHT = 64, 48
INSTANCE_COLOURS = {1: (220, 30, 30), 2: (30, 200, 40), 3: (40, 60, 230)}
SMALL = dict(image_size=32, crop_size=32, batch_size=4, chunk_views=3, progress=False, weights="seeded-init")


def object_patch(rng, instance_id, h, w):
    """An instance's look: its colour with noise (what the detector must tell apart)."""
    return np.clip(np.array(INSTANCE_COLOURS[instance_id]) + rng.normal(0, 12, (h, w, 3)), 0, 255).astype(np.uint8)


def tiny_scan(rng, views=8) -> ScanRecord:
    names = [f"00011{i + 1:06d}0101.jpg" for i in range(views)]  # Home 001 scan 1, camera 01, RGB
    moves = np.full((views, 6), -1, np.int32)
    moves[:, 0] = (np.arange(views) + 1) % views  # rotate_cw around one ring
    moves[:, 1] = (np.arange(views) - 1) % views
    rgb, boxes = [], []
    for v in range(views):
        image = rng.integers(60, 120, (HEIGHT, WIDTH, 3), dtype=np.uint8)
        view_boxes = []
        for k in rng.choice([1, 2, 3], size=1 + v % 2, replace=False):
            x0, y0 = int(rng.integers(0, WIDTH - 24)), int(rng.integers(0, HEIGHT - 20))
            x1, y1 = x0 + int(rng.integers(12, 24)), y0 + int(rng.integers(10, 20))
            image[y0:y1, x0:x1] = object_patch(rng, k, y1 - y0, x1 - x0)
            view_boxes.append((x0, y0, x1, y1, int(k), 3))
        rgb.append(image)
        boxes.append(view_boxes)
    angles = np.arange(views) * 2 * np.pi / views
    R = np.stack([np.array([[np.cos(a), 0, -np.sin(a)], [0, 1, 0], [np.sin(a), 0, np.cos(a)]]) for a in angles])
    return ScanRecord(
        name="Home_001_1", image_names=names, rgb=rgb,
        depth=[np.full((HEIGHT, WIDTH), 800 + 100 * v, np.uint16) for v in range(views)],
        moves=moves, boxes=boxes, world_pos=np.zeros((views, 3)),
        direction=np.stack([np.sin(angles), np.zeros(views), np.cos(angles)], -1), R=R, t=np.zeros((views, 3)),
        cluster_id=np.zeros(views, int), scale=1000.0, present_instances=["advil_liqui_gels", "red_bull", "red_cup"])


def write_tiny_avd(base):
    """A one-scan AVD root (base/avd) and its object images with annotations.json (base/objects)."""
    rng = np.random.default_rng(0)
    root = base / "avd"
    write_instance_map(root, {0: "background", 1: "advil_liqui_gels", 2: "red_bull", 3: "red_cup"})
    write_avd_scan(root, tiny_scan(rng))
    objects = base / "objects"
    annotations = {}
    for k in INSTANCE_COLOURS:
        (objects / f"object{k}").mkdir(parents=True)
        for i in range(4):
            image = rng.integers(60, 120, (40, 40, 3), dtype=np.uint8)
            image[8:32, 10:30] = object_patch(rng, k, 24, 20)
            cv2.imwrite(str(objects / f"object{k}/{i}.jpg"), image[..., ::-1])
            annotations[f"object{k}/{i}.jpg"] = {"instance_id": k, "box": [10, 8, 30, 32]}
    (objects / "annotations.json").write_text(json.dumps(annotations))
    return root, objects


@pytest.fixture
def avd(tmp_path):
    return write_tiny_avd(tmp_path)


def bundle_arrays(out):
    bundle = load_avd_bundle(out, verify_checksums=True)
    return bundle, {"rgb": bundle.features["rgb"], "depth": bundle.features["depth"],
                    "spatial": np.asarray(bundle.spatial), "scores": bundle.scores}


def test_bundle_then_resume_after_interruption_is_identical(avd, tmp_path, monkeypatch):
    root, objects = avd
    precompute_avd(root, tmp_path / "full", objects_root=objects, **SMALL)
    bundle, full = bundle_arrays(tmp_path / "full")
    n = bundle.graph.num_views
    assert full["rgb"].shape == full["depth"].shape == (n, 512) and full["rgb"].dtype == np.float16
    assert full["spatial"].shape == (n, 4, 4, 128) and full["spatial"].dtype == np.float16
    visible_scores = full["scores"][bundle.graph.visible]
    assert (full["scores"][~bundle.graph.visible] == 0).all() and ((visible_scores >= 0) & (visible_scores <= 1)).all()
    assert not np.array_equal(full["rgb"], full["depth"])
    # the detector's probabilities on every visible crop are kept; at temperature 1 they are the scores
    probabilities = np.load(tmp_path / "full" / DETECTOR_PROBABILITIES_FILE)
    assert probabilities.shape == (int(bundle.graph.visible.sum()), bundle.graph.num_instances)
    np.testing.assert_array_equal(true_class_scores(probabilities, bundle.graph.visible), full["scores"])
    meta = bundle.meta
    assert meta["backbone"]["weights"] == "seeded-init" and meta["image_size"] == 32
    assert 0 <= meta["detector"]["accuracy"] <= 1 and meta["timings"]["total_s"] > 0
    assert not (tmp_path / "full" / features.PARTIAL_DIR).exists()

    calls = {"n": 0}
    original = features.Extractor.chunk_arrays

    def killed_after_one_chunk(self, inputs):
        calls["n"] += 1
        if calls["n"] == 2:
            raise KeyboardInterrupt
        return original(self, inputs)

    monkeypatch.setattr(features.Extractor, "chunk_arrays", killed_after_one_chunk)
    with pytest.raises(KeyboardInterrupt):
        precompute_avd(root, tmp_path / "resumed", objects_root=objects, **SMALL)
    assert not (tmp_path / "resumed").exists()   # built beside it; the kill leaves the chunks done
    assert list((tmp_path / ".resumed.building" / features.PARTIAL_DIR).glob("*/chunk_*.npz"))
    with pytest.raises(BundleError, match="no bundle here"):
        load_avd_bundle(tmp_path / "resumed")

    monkeypatch.setattr(features.Extractor, "chunk_arrays", original)
    precompute_avd(root, tmp_path / "resumed", objects_root=objects, **SMALL)
    _, resumed = bundle_arrays(tmp_path / "resumed")
    assert sorted(p.name for p in tmp_path.iterdir() if "resumed" in p.name) == ["resumed"]
    for key in full:
        np.testing.assert_array_equal(resumed[key], full[key], err_msg=key)


def test_damaged_images_met_by_the_feature_pass_and_bad_weights_are_one_line_errors(avd, tmp_path):
    """The integrity pass skipped (check_files=False; tests/test_integrity.py has it on): a damaged image
    stops the feature pass in one line when it is reached."""
    root, objects = avd
    unchecked = {**SMALL, "check_files": False}
    out = tmp_path / "bundle"
    out.mkdir()
    (out / META_FILE).write_text("{}")  # an older bundle survives a failed rebuild, and nothing is left beside it
    jpeg = sorted((root / "Home_001_1" / "jpg_rgb").iterdir())[4]
    intact = jpeg.read_bytes()
    jpeg.write_bytes(intact[: len(intact) // 2])
    with pytest.raises(features.ImageError) as error:
        precompute_avd(root, out, objects_root=objects, **unchecked)
    assert str(error.value) == f"{jpeg}: truncated or corrupt JPEG"
    assert (out / META_FILE).read_text() == "{}" and [p.name for p in out.iterdir()] == [META_FILE]
    assert sorted(p.name for p in tmp_path.iterdir()) == ["avd", "bundle", "objects"]

    weights = tmp_path / "resnet18.npz"
    np.savez(weights, **{"conv1.weight": np.zeros((64, 3, 7, 7), np.float32)})
    with pytest.raises(BackboneError, match="missing tensor 'bn1.running_mean'"):
        precompute_avd(root, out, objects_root=objects, **{**unchecked, "weights": weights})

    jpeg.write_bytes(intact)
    depth = root / "Home_001_1" / "high_res_depth" / depth_name(jpeg.name)
    depth.unlink()
    with pytest.raises(features.ImageError) as error:
        precompute_avd(root, out, objects_root=objects, **unchecked)
    assert str(error.value) == f"{depth}: missing depth file"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["avd", "bundle", "objects", "resnet18.npz"]


def test_read_image_file_checks_png_and_type(tmp_path):
    png = tmp_path / "d.png"
    cv2.imwrite(str(png), np.full((8, 8), 500, np.uint16))
    assert features.read_image_file(png, "depth").dtype == np.uint16
    png.write_bytes(png.read_bytes()[:-20])
    with pytest.raises(features.ImageError, match="truncated or corrupt PNG"):
        features.read_image_file(png, "depth")
    cv2.imwrite(str(png), np.zeros((8, 8), np.uint8))
    with pytest.raises(features.ImageError, match="16-bit"):
        features.read_image_file(png, "depth")


def test_bundle_loader_rejects_foreign_damaged_and_nan(avd, tmp_path):
    root, objects = avd
    out = tmp_path / "bundle"
    precompute_avd(root, out, objects_root=objects, **SMALL)
    meta = json.loads((out / META_FILE).read_text())
    rgb = out / meta["features"]["rgb"]

    (out / META_FILE).write_text(json.dumps({**meta, "format_version": 99}))
    with pytest.raises(BundleError, match="format version 99"):
        load_avd_bundle(out)
    (out / META_FILE).write_text(json.dumps({**meta, "format": "something-else"}))
    with pytest.raises(BundleError, match="not an aodjax AVD bundle"):
        load_avd_bundle(out)
    (out / META_FILE).write_text(json.dumps(meta))

    array = np.load(rgb)
    array[2, 5] = np.nan
    np.save(rgb, array)  # same size: only the NaN check can tell
    with pytest.raises(BundleError, match="NaN or inf in the features of view 2"):
        load_avd_bundle(out)
    rgb.write_bytes(rgb.read_bytes()[:-100])
    with pytest.raises(BundleError, match="truncated or overwritten"):
        load_avd_bundle(out)
    with pytest.raises(BundleError, match="no bundle here"):
        load_avd_bundle(tmp_path / "nowhere")


def test_a_bundle_counts_as_built_only_from_the_files_it_read(avd, tmp_path):
    """`aodjax precompute` skips a bundle made with the asked-for options from the AVD root's files as they
    are; a new render (another annotations.json) makes it build again."""
    from experiments.cli import _complete_bundle
    root, objects = avd
    out = tmp_path / "bundle"
    precompute_avd(root, out, objects_root=objects, **SMALL)
    options = {"backbone": "resnet18", "image_size": SMALL["image_size"], "weights": SMALL["weights"]}
    assert _complete_bundle(out, options, root)
    annotations = root / "Home_001_1" / "annotations.json"
    entries = json.loads(annotations.read_text())
    first = next(iter(entries))
    entries[first]["rotate_cw"] = ""                                  # one move less
    annotations.write_text(json.dumps(entries))
    assert not _complete_bundle(out, options, root)
