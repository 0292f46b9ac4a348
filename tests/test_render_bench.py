"""bench/render: the ray caster core sees the scene the render draws, and both sides are timed and recorded."""

import json

import numpy as np

from experiments.bench import render as bench_render
from experiments.report import bench_table
from precompute.synth import avd_homes, avd_render, scene


def test_a_wall_ahead_is_at_its_distance_on_every_pixel_it_covers():
    vertices, indices, _, _ = scene.box_mesh((0.2, 40.0, 40.0))          # a wall 2 m ahead, face at x = 2
    triangles = (np.asarray(vertices) + (2.1, 0.0, 0.0))[np.asarray(indices).reshape(-1, 3)].astype(np.float32)
    caster = bench_render.RayCaster(triangles, np.full(len(triangles), 7), (64, 36), avd_render.VERTICAL_FOV_DEG)
    grey, depth, instance = caster.view((0.0, 0.0, 0.0), (1.0, 0.0, 0.0), (-1.0, 0.0, 0.0))
    np.testing.assert_allclose(depth, 2.0, rtol=1e-5)                       # depth along the axis, not the ray
    assert (instance == 7).all() and (grey == 240).all()                     # lit head-on: full Lambert
    _, depth, instance = caster.view((0.0, 0.0, 0.0), (-1.0, 0.0, 0.0), (0.0, 0.0, 1.0))   # looking away
    assert np.isinf(depth).all() and (instance == -1).all()


def test_the_ray_caster_sees_the_depth_the_render_draws():
    layout = avd_homes.dataset_layout(0)[bench_render.SCAN]
    client, triangles, instances = bench_render.build_scene(layout)
    try:
        caster = bench_render.RayCaster(triangles, instances, bench_render.IMAGE_SIZE, avd_render.VERTICAL_FOV_DEG)
        projection = avd_render._projection(bench_render.IMAGE_SIZE)
        for view in (0, layout.num_views // 2):
            eye, forward = layout.camera(view)
            _, theirs, _ = avd_render.render_rgbd_seg(client, eye, forward, bench_render.IMAGE_SIZE, layout.light,
                                                      projection)
            _, ours, _ = caster.view(eye, forward, layout.light.direction)
            both = np.isfinite(theirs) & np.isfinite(ours)
            assert both.mean() > 0.9
            # The same surfaces within 1%, up to the rasteriser's depth buffer and the boxes of the loaded models.
            assert (np.abs(ours[both] - theirs[both]) < 0.01 * theirs[both]).mean() > 0.95
    finally:
        import pybullet as p
        p.disconnect(client)


def test_both_sides_are_timed_per_view_and_recorded(tmp_path):
    entry = bench_render.main(quick=True, results_dir=tmp_path)
    assert set(entry["seconds_per_view"]) == {"tiny_renderer", "ray_caster_core"}
    for cost in entry["seconds_per_view"].values():
        assert cost["wall_s"] > 0 and cost["cpu_s"] > 0
    assert entry["ratio"] == entry["ours"] / entry["reference"] and entry["views"] > 0 and entry["triangles"] > 0
    doc = json.loads((tmp_path / "bench.json").read_text())
    assert "| render_candidates |" in bench_table(doc)
