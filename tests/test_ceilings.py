"""The TAM ceilings: the oracle state from depth and box (precompute/target_position.py) against plain NumPy,
the a_max imitation (the classifier of aodjax/ceilings.py) reproducible from its seed, the GMES walk's sanity row, and
tabular Q-learning (aodjax/agents/tabular.py) on a graph whose answer is known."""

import dataclasses
import json

import jax
import numpy as np
import pytest

from aodjax import ceilings
from aodjax.actions import BACKWARD, FORWARD, ROTATE_CCW, ROTATE_CW
from aodjax.agents import dqn, dqn_data, tabular
from aodjax.bundle import META_FILE, load_avd_bundle
from aodjax.graph import BundleError
from aodjax.sweep import run_sweep
from aodjax.synthetic_graphs import random_graph
from precompute.avd_io import read_avd
from precompute.avd_write import write_avd_scan, write_instance_map
from precompute.target_position import (CAMERAS_FILE, PUBLISHED_INTRINSICS, CameraError, read_intrinsics,
                                        target_positions)
from tests.test_features import SMALL, avd, tiny_scan  # noqa: F401 (the fixture)
from tests.test_views_gmes import centred_box, tiny_graph


# ------------------------------------------------------------------------------------- oracle state
def numpy_position(depth, box, fx, fy, cx, cy):
    """Plain NumPy: median of the non-zero depth over the pixels whose index lies in the central half of the
    box (else the whole box), the box centre back-projected."""
    x0, y0, x1, y1 = box
    rows, cols = np.indices(depth.shape)
    for shrink in (0.25, 0.0):
        inside = ((cols >= np.floor(x0 + shrink * (x1 - x0))) & (cols < np.ceil(x1 - shrink * (x1 - x0)))
                  & (rows >= np.floor(y0 + shrink * (y1 - y0))) & (rows < np.ceil(y1 - shrink * (y1 - y0))))
        values = depth[inside & (depth > 0)]
        if values.size:
            z = np.median(values)
            u, v = (x0 + x1) / 2, (y0 + y1) / 2
            return np.array([(u - cx) * z / fx, (v - cy) * z / fy, z])
    return np.zeros(3)


def test_oracle_state_matches_numpy_from_depth_and_box(tmp_path):
    rng = np.random.default_rng(3)
    scan = tiny_scan(rng, views=6)
    depth = [rng.integers(500, 4000, (48, 64)).astype(np.uint16) for _ in range(6)]
    for d in depth:
        d[rng.random(d.shape) < 0.3] = 0                    # missing depth pixels
    depth[2][:] = 0                                          # a view without any depth: zeros
    scan = dataclasses.replace(scan, depth=depth)
    root = tmp_path / "avd"
    write_instance_map(root, {0: "background", 1: "advil_liqui_gels", 2: "red_bull", 3: "red_cup"})
    write_avd_scan(root, scan)
    graph = read_avd(root)

    positions, intrinsics = target_positions(root, graph)     # no cameras.txt: the published set, scaled
    scale = 64 / 1920, 48 / 1080
    fx, fy = PUBLISHED_INTRINSICS["fx"] * scale[0], PUBLISHED_INTRINSICS["fy"] * scale[1]
    cx, cy = PUBLISHED_INTRINSICS["cx"] * scale[0], PUBLISHED_INTRINSICS["cy"] * scale[1]
    assert intrinsics["Home_001_1"]["fx"] == pytest.approx(fx)
    assert positions.shape == graph.visible.shape + (3,)
    for view in range(graph.num_views):
        for k in range(graph.num_instances):
            expected = numpy_position(depth[view].astype(np.float64), graph.boxes[view, k], fx, fy, cx, cy) \
                if graph.visible[view, k] else np.zeros(3)
            np.testing.assert_allclose(positions[view, k], expected, rtol=1e-5, atol=1e-3, err_msg=f"{view}, {k}")
    assert (positions[2] == 0).all() and (positions[graph.visible][:, 2] > 0).sum() > 0

    (root / "Home_001_1" / CAMERAS_FILE).write_text("# COLMAP\n1 PINHOLE 640 480 500 510 320 240\n")
    camera = read_intrinsics(root / "Home_001_1", (64, 48))
    assert (camera["fx"], camera["fy"], camera["cx"], camera["cy"]) == pytest.approx((50, 51, 32, 24))
    (root / "Home_001_1" / CAMERAS_FILE).write_text("1 FISHEYE 640 480 500\n")
    with pytest.raises(CameraError, match="cameras.txt: line 1"):
        read_intrinsics(root / "Home_001_1", (64, 48))


def test_bundle_has_target_positions_and_an_old_bundle_says_rerun_precompute(avd, tmp_path):  # noqa: F811
    from precompute.pipeline import precompute_avd
    root, objects = avd
    precompute_avd(root, tmp_path / "bundle", objects_root=objects, **SMALL)
    bundle = load_avd_bundle(tmp_path / "bundle", verify_checksums=True)
    positions, _ = target_positions(root, bundle.graph)
    np.testing.assert_array_equal(bundle.require_target_position(), positions)
    assert "target_position.npy" in bundle.meta["files"]
    meta = json.loads((tmp_path / "bundle" / META_FILE).read_text())
    del meta["target_position"]
    (tmp_path / "bundle" / META_FILE).write_text(json.dumps(meta))
    with pytest.raises(BundleError, match="rerun `make precompute`") as err:
        load_avd_bundle(tmp_path / "bundle").require_target_position()
    assert "\n" not in str(err.value)


# ------------------------------------------------------------------------------------- classifier
def split_graph(seed=0):
    """An AVD-like graph in three 'scans' (position groups): training, validation, test."""
    graph = random_graph(seed, num_positions=45, headings=12, num_instances=5)
    scan = (np.arange(graph.num_views) // 12 % 3).astype(np.int32)
    return dataclasses.replace(graph, scan_of_view=scan, scan_names=("Home_001_1", "Home_002_1", "Home_003_1"))


def ceiling_data(graph, state_space="box"):
    data, _ = dqn_data.make_data(graph, {}, state_space, ["Home_001_1", "Home_002_1"], ["Home_003_1"])
    return data, ceilings.make_ceiling_data(data, graph.scan_of_view, graph.scan_names, ["Home_001_1", "Home_002_1"],
                                            ["Home_002_1"], ["Home_003_1"])


def test_classifier_ceiling_is_reproducible_from_its_seed():
    _, data = ceiling_data(split_graph())
    config = ceilings.ClassifierConfig(rounds=3, eval_every=40)
    keys = jax.random.split(jax.random.key(7), 2)
    first = ceilings.classifier_ceilings(keys, data, config, (25, 100), 1)
    again = ceilings.classifier_ceilings(keys, data, config, (25, 100), 1)
    jax.tree.map(np.testing.assert_array_equal, first, again)
    assert first["accuracy"]["validation"][0] != first["accuracy"]["validation"][1] or \
        not np.array_equal(first["validation_accuracy"][0], first["validation_accuracy"][1])
    chance = 1 / 6
    assert (np.asarray(first["accuracy"]["train"]) > chance).all()
    best = np.asarray(first["best_round"])
    np.testing.assert_array_equal(np.asarray(first["accuracy"]["validation"]),
                                  np.asarray(first["validation_accuracy"])[np.arange(2), best])


def test_gmes_walk_is_the_sanity_row_and_a_max_labels_match_the_env():
    graph = split_graph(1)
    data, cdata = ceiling_data(graph)
    a_max = np.asarray(data.env.a_max)
    assert (np.asarray(cdata.train.label) == a_max[cdata.train.view, cdata.train.target]).all()
    assert not set(np.asarray(cdata.train.view)) & set(np.asarray(cdata.validation.view))
    scores = ceilings.gmes_scores(data.env, graph.image_size, graph.boxes)
    walk = ceilings.test_metrics(ceilings.gmes_policy(scores, "argmax_no_undo"), jax.random.key(0), data, (100,), 1)
    assert float(walk["SR"][0, 0]) == 1.0
    np.testing.assert_array_equal(np.argmax(np.asarray(scores), -1)[a_max >= 0], a_max[a_max >= 0])


# ------------------------------------------------------------------------------------------ tabular
def corridor_with_turns(length=6):
    """Views 2i (facing the target) and 2i + 1 (turned away, target not visible) at points 0..length-1 of a
    corridor: forward 2i -> 2i + 2, backward back, rotations between the pair. The target's box grows
    forward, so a_max is forward everywhere, every walk ends at the far end: the answer is known."""
    n = 2 * length
    next_view = np.full((n, 6), -1)
    facing = np.arange(0, n, 2)
    next_view[facing[:-1], FORWARD] = facing[1:]
    next_view[facing[1:], BACKWARD] = facing[:-1]
    next_view[facing, ROTATE_CW] = next_view[facing, ROTATE_CCW] = facing + 1
    next_view[facing + 1, ROTATE_CW] = next_view[facing + 1, ROTATE_CCW] = facing
    boxes = np.zeros((n, 1, 4), np.float32)
    boxes[facing, 0] = [centred_box(4 + 4 * i, cx=60.0) for i in range(length)]
    visible = np.zeros((n, 1), bool)
    visible[facing] = True
    return tiny_graph(next_view, boxes, visible)


@pytest.mark.parametrize("test_policy", dqn.TEST_POLICIES)
def test_tabular_q_learning_solves_a_graph_with_a_known_answer(test_policy):
    graph = corridor_with_turns()
    data, _ = dqn_data.make_data(graph, {}, "box", ["Tiny_001_1"], ["Tiny_001_1"])
    assert np.asarray(data.env.a_max)[::2][:-1, 0].tolist() == [FORWARD] * 5
    config = tabular.Config(num_envs=16, chunk_steps=200, num_chunks=2, test_policy=test_policy)
    result = run_sweep(tabular.make_train(config), data, [tabular.hparams()], [0, 1])
    sr = np.asarray(result.evaluations["SR"])[:, -1, 0, -1]
    assert (sr >= 0.95).all(), sr
    q = np.asarray(result.state.q)[0]
    assert (np.argmax(q[0:-2:2, 0], -1) == FORWARD).all()
