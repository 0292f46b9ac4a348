"""The synthetic build at the real AVD's 1920x1080: a small home rendered, precomputed and trained on."""

import cv2
import jax
import numpy as np

from aodjax.agents import dqn, dqn_data
from aodjax.bundle import load_avd_bundle
from aodjax.graph import ViewGraph
from aodjax.sweep import run_sweep
from precompute import avd_io
from precompute.pipeline import precompute_avd
from precompute.synth.avd_render import render_synthetic_avd
from precompute.target_position import PUBLISHED_INTRINSICS

SCAN = "Home_002_1"


def test_a_full_resolution_home_renders_precomputes_and_trains(tmp_path):
    root, objects = tmp_path / "avd", tmp_path / "objects"
    # The detector's object images at a small size (they belong to no scan), then two grid points at 1920x1080.
    render_synthetic_avd(tmp_path / "unused", objects, image_size=(128, 72), scans=[], workers=2,
                         objects_per_instance=1, gmes=False)
    render_synthetic_avd(root, tmp_path / "unused-objects", image_size=PUBLISHED_INTRINSICS["size"], scans=[SCAN],
                         workers=2, max_points=2, objects_per_instance=0, gmes=False)
    image = cv2.imread(str(next((root / SCAN / avd_io.RGB_DIR).glob("*.jpg"))))
    depth = cv2.imread(str(next((root / SCAN / avd_io.DEPTH_DIR).glob("*.png"))), cv2.IMREAD_UNCHANGED)
    assert image.shape == (1080, 1920, 3) and depth.shape == (1080, 1920) and depth.dtype == np.uint16

    precompute_avd(root, tmp_path / "bundle", objects_root=objects, image_size=32, crop_size=32, batch_size=8,
                   progress=False, weights="seeded-init")
    bundle = load_avd_bundle(tmp_path / "bundle", verify_checksums=True)
    graph: ViewGraph = bundle.graph
    assert graph.image_size == (1920, 1080) and graph.num_views == 2 * 12

    data, summary = dqn_data.make_data(graph, bundle.features, "rgb+box", [SCAN], [SCAN],
                                       scores=bundle.scores, train_episode_steps=5)
    config = dqn.Config(batch_size=4, memory_size=16, random_steps=4, learning_starts=8, target_sync=8,
                        chunk_steps=8, num_chunks=2, budgets=(5,), num_test_groups=1)
    result = run_sweep(dqn.make_train(config), data, [dqn.hparams_for("TAM")], [0])
    assert np.isfinite(np.asarray(result.metrics["loss"])).all()
    assert np.asarray(jax.tree.leaves(result.evaluations)[0]).shape[0] == 1
