"""Benchmark: the render's rasteriser against the core of a ray caster, side by side on one synthetic scan.

Ours is what the synthetic render draws every view with: pybullet's TinyRenderer (ER_TINY_RENDERER,
precompute.synth.avd_render.render_rgbd_seg: colour, depth and segmentation of one view). The candidate
is the core a ray caster of the boxy homes would have: Intel Embree (the `embreex` binding, a dev extra
that `make setup` installs) casting one primary ray per pixel through the same scene, then NumPy turning the hits into
the depth image, the instance map and a Lambert shading of the face normals. It is a lower bound of such
a renderer's cost, not a replacement: it draws no texture, no specular light and no camera finish, and
the models pybullet loads from files (the tables and shelves of pybullet_data, the mesh objects) enter
it as their bounding boxes; the boxes and turned shapes the scene builds itself (rooms, most furniture,
most objects) enter it triangle for triangle. Both run in this process, the views alternating between
them in blocks, at the default image size; the entry's ratio is TinyRenderer's views per second over the
candidate's (below 1: the candidate is that many times faster), median of `repeats` blocks, CPU time
beside it (Embree may use every core; its threads' CPU time is in the process's).
"""

from __future__ import annotations

import statistics
import time

import numpy as np

SCAN = "Home_002_1"
VIEW_STEP = 7                       # every 7th view of the scan: all grid points, varied headings
IMAGE_SIZE = (384, 216)             # the synthetic build's default (docs/decisions.md D8.4)


def build_scene(layout):
    """(pybullet client with the scan built by SceneBuilder, triangles float32 [T, 3, 3] in world metres,
    instance id per triangle [T]): each body SceneBuilder.mesh_body makes, exactly; each other body (the
    models loaded from files) as its axis-aligned bounding box."""
    import pybullet as p
    from scipy.spatial.transform import Rotation

    from precompute.synth import scene

    triangles, instances, exact = [], [], set()

    class RecordingBuilder(scene.SceneBuilder):
        def mesh_body(self, mesh, position, yaw, rgba, texture, instance_id=0, roll_pitch=(0.0, 0.0)):
            vertices, indices, _, _ = mesh
            rotation = Rotation.from_euler("xyz", (*roll_pitch, yaw)).as_matrix()
            world = np.asarray(vertices) @ rotation.T + np.asarray(position)
            triangles.append(world[np.asarray(indices).reshape(-1, 3)])
            instances.append(np.full(len(indices) // 3, instance_id))
            body = super().mesh_body(mesh, position, yaw, rgba, texture, instance_id, roll_pitch)
            exact.add(body)
            return body

    client = p.connect(p.DIRECT)
    builder = RecordingBuilder(client)
    builder.scan(layout)
    for body in range(p.getNumBodies(physicsClientId=client)):
        if body in exact:
            continue
        lo, hi = (np.asarray(v) for v in p.getAABB(body, physicsClientId=client))
        vertices, indices, _, _ = scene.box_mesh(hi - lo)
        triangles.append((np.asarray(vertices) + (lo + hi) / 2)[np.asarray(indices).reshape(-1, 3)])
        instances.append(np.full(len(indices) // 3, builder.body_instance.get(body, 0)))
    return client, np.concatenate(triangles).astype(np.float32), np.concatenate(instances)


class RayCaster:
    """Primary rays through every pixel of a pinhole camera with the render's vertical field of view."""

    def __init__(self, triangles: np.ndarray, instances: np.ndarray, image_size, vertical_fov_deg: float):
        from embreex import rtcore_scene
        from embreex.mesh_construction import TriangleMesh

        self.scene = rtcore_scene.EmbreeScene()
        TriangleMesh(self.scene, triangles)
        self.instances = instances
        self.width, self.height = image_size
        tan_y = np.tan(np.deg2rad(vertical_fov_deg) / 2)
        x = ((np.arange(self.width) + 0.5) / self.width * 2 - 1) * tan_y * self.width / self.height
        y = (1 - (np.arange(self.height) + 0.5) / self.height * 2) * tan_y
        self.pixel_x, self.pixel_y = (a.ravel().astype(np.float32) for a in np.meshgrid(x, y))

    def view(self, eye, forward, light_direction):
        """(shaded grey image uint8 [H, W, 3], depth along the optical axis in metres [H, W], inf where
        nothing is hit, instance id [H, W], -1 there)."""
        forward = np.asarray(forward, np.float32) / np.linalg.norm(forward)
        right = np.cross(forward, np.float32([0, 0, 1]))
        right /= np.linalg.norm(right)
        up = np.cross(right, forward)
        directions = forward + self.pixel_x[:, None] * right + self.pixel_y[:, None] * up
        axial = 1.0 / np.linalg.norm(directions, axis=1)                  # depth per unit of ray length
        directions = (directions * axial[:, None]).astype(np.float32)
        origins = np.broadcast_to(np.asarray(eye, np.float32), directions.shape).copy()
        hits = self.scene.run(origins, directions, output=1)
        triangle = hits["primID"]
        hit = triangle >= 0
        depth = np.where(hit, hits["tfar"] * axial, np.inf)
        instance = np.where(hit, self.instances[np.maximum(triangle, 0)], -1)
        normal = hits["Ng"] / (np.linalg.norm(hits["Ng"], axis=1, keepdims=True) + 1e-12)
        lambert = np.abs(normal @ np.asarray(light_direction, np.float32))
        grey = np.where(hit, 60 + 180 * lambert, 0).astype(np.uint8)
        shape = (self.height, self.width)
        return np.repeat(grey.reshape(shape)[..., None], 3, -1), depth.reshape(shape), instance.reshape(shape)


def measure(repeats: int, view_step: int = VIEW_STEP) -> dict:
    """Wall and CPU seconds per view of each side over `repeats` alternating blocks of the scan's views
    (one warm-up view each first), and the scene's size."""
    import pybullet as p

    from precompute.synth import avd_homes, avd_render

    layout = avd_homes.dataset_layout(0)[SCAN]
    client, triangles, instances = build_scene(layout)
    caster = RayCaster(triangles, instances, IMAGE_SIZE, avd_render.VERTICAL_FOV_DEG)
    projection = avd_render._projection(IMAGE_SIZE)
    cameras = [layout.camera(v) for v in range(0, layout.num_views, view_step)]
    sides = {"tiny_renderer": lambda eye, forward: avd_render.render_rgbd_seg(client, eye, forward, IMAGE_SIZE,
                                                                              layout.light, projection),
             "ray_caster_core": lambda eye, forward: caster.view(eye, forward, layout.light.direction)}
    runs = {name: [] for name in sides}
    try:
        for draw in sides.values():
            draw(*cameras[0])
        for _ in range(repeats):
            for name, draw in sides.items():
                wall, cpu = time.perf_counter(), time.process_time()
                for eye, forward in cameras:
                    draw(eye, forward)
                runs[name].append({"wall_s": (time.perf_counter() - wall) / len(cameras),
                                   "cpu_s": (time.process_time() - cpu) / len(cameras)})
    finally:
        p.disconnect(client)
    return {"runs": runs, "views": len(cameras), "triangles": int(len(triangles))}


def main(quick: bool = False, results_dir=None) -> dict:
    from aodjax.results import record_bench

    repeats = 1 if quick else 5
    measured = measure(repeats, view_step=VIEW_STEP * 6 if quick else VIEW_STEP)
    per_view = {name: {clock: statistics.median(r[clock] for r in runs) for clock in ("wall_s", "cpu_s")}
                for name, runs in measured["runs"].items()}
    ours, candidate = per_view["tiny_renderer"], per_view["ray_caster_core"]
    for name, cost in per_view.items():
        print(f"render {name}: {cost['wall_s'] * 1e3:.1f} ms per view ({cost['cpu_s'] * 1e3:.1f} CPU-ms), "
              f"{measured['views']} views of {SCAN} at {IMAGE_SIZE[0]}x{IMAGE_SIZE[1]}")
    entry = record_bench(
        "render_candidates", 1.0 / ours["wall_s"], 1.0 / candidate["wall_s"], "views / s",
        "the core of a ray caster on the same views: Embree (embreex) primary rays, NumPy depth, instance map "
        "and untextured Lambert shading; file-loaded models as their bounding boxes (a lower bound of a ray "
        "caster's cost)", None, results_dir, devices=0, reference_processes=1,
        ours_per_cpu_s=1.0 / ours["cpu_s"], reference_per_cpu_s=1.0 / candidate["cpu_s"],
        ratio_cpu_time=candidate["cpu_s"] / ours["cpu_s"], seconds_per_view=per_view,
        views=measured["views"], triangles=measured["triangles"], scan=SCAN, image_size=list(IMAGE_SIZE),
        median_of=repeats)
    print(f"render_candidates: TinyRenderer draws {entry['ratio']:.3f} of the ray caster core's views per second "
          f"(per CPU-second {entry['ratio_cpu_time']:.3f})")
    return entry
