"""precompute's integrity pass: every damaged input image found before any backbone runs, all of them in
one run, the previous bundle untouched; --skip-integrity-check skips it and meta.json says so."""

import json
import shutil

import cv2
import numpy as np
import pytest

from experiments import cli
from precompute import features, pipeline
from precompute.avd_io import depth_name
from precompute.integrity import METHOD, SKIPPED, bad_files_list
from test_bad_inputs import precompute_args, run_cli, snapshot
from test_features import HEIGHT, SMALL, WIDTH, write_tiny_avd

VIEWS, OBJECT_IMAGES = 8, 12     # of write_tiny_avd
EXPENSIVE = ("object_crops", "train_on_synthetic", "load_backbone", "backbone_from_variables", "embed_in_batches",
             "extract_chunks")


@pytest.fixture(scope="module")
def good(tmp_path_factory):
    """A tiny AVD root, its object images and the complete bundle of them (built once)."""
    base = tmp_path_factory.mktemp("good")
    root, objects = write_tiny_avd(base)
    pipeline.precompute_avd(root, base / "bundles" / "avd", objects_root=objects, **SMALL)
    return base


@pytest.fixture
def work(good, tmp_path):
    shutil.copytree(good, tmp_path / "w")
    return tmp_path / "w"


def cli_main(argv) -> int:
    return cli.main([str(a) for a in argv])


def meta_of(w) -> dict:
    return json.loads((w / "bundles" / "avd" / "meta.json").read_text())


def test_every_damaged_file_is_listed_before_any_backbone_runs(work, capsys, monkeypatch):
    bundle, scan = work / "bundles" / "avd", work / "avd" / "Home_001_1"
    before = snapshot(bundle)
    pristine = work.parent / "pristine"
    shutil.copytree(work, pristine)
    names = sorted(p.name for p in (scan / "jpg_rgb").iterdir())
    missing = scan / "high_res_depth" / depth_name(names[0])    # the first view's: read_avd sizes the scan by the next
    missing.unlink()
    truncated = scan / "jpg_rgb" / names[2]
    truncated.write_bytes(truncated.read_bytes()[:len(truncated.read_bytes()) // 2])
    wrong_size = scan / "high_res_depth" / depth_name(names[5])
    cv2.imwrite(str(wrong_size), np.full((HEIGHT // 2, WIDTH // 2), 900, np.uint16))
    empty_object = work / "objects" / "object2" / "1.jpg"
    empty_object.write_bytes(b"")
    expected = [f"{missing}: missing depth file", f"{truncated}: truncated or corrupt JPEG",
                f"{wrong_size}: size {WIDTH // 2}x{HEIGHT // 2}, the scan's images are {WIDTH}x{HEIGHT}",
                f"{empty_object}: truncated or corrupt JPEG"]    # views in order, RGB before depth, then objects

    called = []

    def never(name):
        def expensive(*args, **kwargs):
            called.append(name)
            raise AssertionError(f"{name} ran before the integrity pass reported")
        return expensive

    for name in EXPENSIVE:
        monkeypatch.setattr(pipeline, name, never(name))
    monkeypatch.setattr(features.Extractor, "chunk_arrays", never("chunk_arrays"))
    err = run_cli(precompute_args(work, "--skip-germs", "--force", weights="trained-on-synthetic"), capsys)
    assert called == []
    listed = bad_files_list(bundle)
    assert listed.read_text().splitlines() == expected
    assert err == (f"aodjax precompute: error: 4 of {2 * VIEWS + OBJECT_IMAGES} input files missing or damaged: "
                   f"{'; '.join(expected[:3])}; ... (all 4 listed in {listed})")
    assert snapshot(bundle) == before                   # byte-identical, and no half-built folder beside it
    assert sorted(p.name for p in bundle.parent.iterdir()) == ["avd", "avd.bad-files.txt"]

    monkeypatch.undo()              # the files repaired: the check passes, records itself and drops the list
    for damaged in (missing, truncated, wrong_size, empty_object):
        shutil.copy(pristine / damaged.relative_to(work), damaged)
    assert cli_main(precompute_args(work, "--skip-germs", "--force")) == 0
    assert sorted(p.name for p in bundle.parent.iterdir()) == ["avd"]
    meta = meta_of(work)
    assert meta["integrity"] == {"checked": True, "files": 2 * VIEWS + OBJECT_IMAGES, "method": METHOD}
    assert 0 <= meta["timings"]["integrity_s"] <= meta["timings"]["total_s"]


def test_skipped_check_is_recorded_and_a_damaged_file_still_named_when_reached(work, capsys):
    bundle = work / "bundles" / "avd"
    before = snapshot(bundle)
    jpeg = sorted((work / "avd" / "Home_001_1" / "jpg_rgb").iterdir())[3]
    intact = jpeg.read_bytes()
    jpeg.write_bytes(intact[:200])
    err = run_cli(precompute_args(work, "--skip-germs", "--force", "--skip-integrity-check"), capsys)
    assert err == f"aodjax precompute: error: {jpeg}: truncated or corrupt JPEG"
    assert snapshot(bundle) == before and sorted(p.name for p in bundle.parent.iterdir()) == ["avd"]

    jpeg.write_bytes(intact)
    assert cli_main(precompute_args(work, "--skip-germs", "--force", "--skip-integrity-check")) == 0
    meta = meta_of(work)
    assert meta["integrity"] == SKIPPED and meta["integrity"]["checked"] is False
