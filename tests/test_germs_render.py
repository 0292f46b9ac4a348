"""Synthetic GERMS end to end on a tiny config: deterministic frames, beliefs the public-format reader loads."""

import json

import numpy as np

from precompute.germs_io import read_germs
from precompute.synth.germs_render import RenderConfig, precompute_beliefs, render


def test_render_is_deterministic_and_beliefs_load(tmp_path):
    config = RenderConfig(seed=3, families=1, frames=4, image_size=64, crop_size=64)
    first = render(tmp_path / "a", config, workers=1)
    second = render(tmp_path / "b", config, workers=1)
    plan = json.loads((first / "tracks.json").read_text())
    assert len(plan) == 3 * (6 + 2 + 4)            # 3 look-alikes x (6 train poses, 1 val + 2 test per arm)
    for spec in plan[:: 7]:
        a, b = np.load(first / spec["file"]), np.load(second / spec["file"])
        for key in ("images", "poses", "boxes"):
            np.testing.assert_array_equal(a[key], b[key])
        assert a["images"].shape == (4, 64, 64, 3) and np.all(np.diff(a["poses"]) >= 0)
        assert np.all(a["poses"][-1] - a["poses"][0] >= 2000)          # a 180-degree sweep (2048 ticks)
        x0, y0, x1, y1 = a["boxes"].T
        assert np.all((0 <= x0) & (x0 < x1) & (x1 <= 64) & (0 <= y0) & (y0 < y1) & (y1 <= 64))
    beliefs = precompute_beliefs(first, tmp_path / "beliefs", batch=64)
    for arm in ("left", "right"):
        sets = read_germs(beliefs, arm)
        assert sets["train"].num_tracks == 9 and sets["test"].num_tracks == 6 and sets["val"].num_tracks == 3
        assert sets["test"].class_names == ("germ00-plain", "germ00-spot", "germ00-back")
    meta = json.loads((beliefs / "meta.json").read_text())
    assert meta["backbone"]["name"] == "alexnet" and meta["synthetic"]
