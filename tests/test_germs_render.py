"""Synthetic GERMS end to end on a tiny config: deterministic frames, marks seen only near the mark tick,
beliefs the public-format reader loads, render_and_precompute skipping what exists."""

import json

import numpy as np

from aodjax.germs_io import read_germs
from precompute.germs_beliefs import BeliefConfig
from precompute.synth.germs_build import precompute_beliefs, render_and_precompute
from precompute.synth.germs_render import (MARK_HALF_ANGLE_DEGREES, TICKS_PER_TURN, RenderConfig, Scene,
                                           object_catalog, render, track_plan)

TINY = RenderConfig(seed=3, families=1, frames=4, image_size=64, crop_size=64)


def test_look_alikes_differ_only_near_the_mark():
    config = RenderConfig(seed=3, families=1, frames=24, image_size=64)
    objects = object_catalog(config)
    plain, dark = objects[0], objects[1]
    spec = next(s for s in track_plan(config, objects) if s["split"] == "train" and s["object"] == plain["name"])
    scene = Scene(config)
    as_plain, as_dark = scene.render_track(plain, spec), scene.render_track(dark, spec)
    offset = np.abs(as_plain["poses"] - spec["mark_tick"]) * 360 / TICKS_PER_TURN      # degrees from head-on
    differs = np.abs(as_plain["images"].astype(int) - as_dark["images"]).sum(axis=(1, 2, 3)) > 0
    assert differs[offset < MARK_HALF_ANGLE_DEGREES / 2].all()
    assert not differs[offset > MARK_HALF_ANGLE_DEGREES + 10].any()


def test_render_is_deterministic_and_beliefs_load(tmp_path):
    first = render(tmp_path / "a", TINY, workers=1)
    second = render(tmp_path / "b", TINY, workers=1)
    plan = json.loads((first / "tracks.json").read_text())
    assert len(plan) == 3 * (6 + 2 + 8)            # 3 look-alikes x (6 train poses, 1 val + 4 test per arm)
    for spec in plan[:: 7]:
        a, b = np.load(first / spec["file"]), np.load(second / spec["file"])
        for key in ("images", "poses", "boxes", "masks"):
            np.testing.assert_array_equal(a[key], b[key])
        assert a["images"].shape == (4, 64, 64, 3) and np.all(np.diff(a["poses"]) >= 0)
        assert np.all(a["poses"][-1] - a["poses"][0] >= 2000)          # a 180-degree sweep (2048 ticks)
        assert a["poses"][0] < spec["mark_tick"] < a["poses"][-1]        # the mark faces the camera in the sweep
        x0, y0, x1, y1 = a["boxes"].T
        assert np.all((0 <= x0) & (x0 < x1) & (x1 <= 64) & (0 <= y0) & (y0 < y1) & (y1 <= 64))
    beliefs = precompute_beliefs(first, tmp_path / "beliefs",
                                 settings=BeliefConfig(augment=1, pca_dims=16, l2_grid=(1e-2,), steps=20, batch=64))
    for arm in ("left", "right"):
        sets = read_germs(beliefs, arm)
        assert sets["train"].num_tracks == 9 and sets["test"].num_tracks == 12 and sets["val"].num_tracks == 3
        assert sets["test"].class_names == ("germ00-plain", "germ00-dark", "germ00-light")
    meta = json.loads((beliefs / "meta.json").read_text())
    assert meta["backbone"] == {"name": "alexnet", "weights": "seeded-init", "feature": "fc7", "crop": 64}
    assert meta["synthetic"] and meta["summary"] and set(meta["single_frame_accuracy"]) == {
        f"{s}-{a}" for s in ("train", "val", "test") for a in ("left", "right")}
    # both outputs exist: nothing is redone, the timings of both stages come back
    stats = render_and_precompute(first, beliefs, workers=1)
    assert not stats["rendered"] and not stats["precomputed"]
    assert stats["render_seconds"] > 0 and stats["belief_seconds"] > 0 and stats["belief_cpu_seconds"] > 0
