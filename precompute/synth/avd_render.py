"""Render the synthetic AVD (14 scans in the real layout) and the detector's object images.

    python -m precompute.synth.avd_render [--root data/synthetic-avd] [--objects-root ...]
                                          [--size 384x216] [--seed 0] [--workers 2] [--scans A B ...]

pybullet's software renderer (ER_TINY_RENDERER, one DIRECT client per process) draws every view once:
its RGB, depth buffer and segmentation mask give the JPEG, the 16-bit depth PNG in millimetres and the
boxes (tight boxes of the visible pixels of each instance, so occlusion and the image border shrink
them). Scans go to processes whole (each builds its home once); object images are split per instance.
Everything random is seeded by (seed, scan or instance, view), so results do not depend on the number
of processes or their order. A scan already rendered with the same settings is skipped.

Camera: the published AVD intrinsics (fx 1070 at 1920x1080: 53.6 degrees vertical field of view), the
principal point at the image centre, 1.1 m high, 15 degrees down (avd_layout.CAMERA_PITCH).
Depth: z along the optical axis; 0 (missing) below 0.4 m (the Kinect's near limit), beyond 10 m, and on
about half of the pixels at depth edges, as a structured-light sensor loses them.
RGB: exposure per scan and view, a slight blur (the renderer has no anti-aliasing) and sensor noise.
Boxes: difficulty by avd_io.difficulty_of_box (the 1920x1080 buckets scaled to the image size); boxes
under MIN_BOX_REFERENCE (25x15 at 1920x1080, half the labelled minimum) are left out.
Object images (data/synthetic-avd-objects/<instance>/NNNN.jpg + annotations.json, docs/interfaces.md):
each instance alone, alternately on a plain colour and among clutter before textured floor and wall,
from random azimuths, elevations of 6-52 degrees, distances and lights; boxes of at least the labelled size.
"""

from __future__ import annotations

import argparse
import json
import multiprocessing as mp
import os
import shutil
import time
from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait
from concurrent.futures.process import BrokenProcessPool
from pathlib import Path

import cv2
import numpy as np
import pybullet as p
from tqdm import tqdm

from aodjax.atomic import write_json_atomic
from precompute import avd_io, avd_write
from precompute.synth import avd_homes, avd_layout, catalog
from precompute.synth.avd_layout import Placement, Rect, ScanLayout
from precompute.synth.avd_report import gmes_end_states, summarise, write_contact_sheet
from precompute.synth.scene import SceneBuilder
from precompute.synth.workers import exit_with_parent

RENDER_VERSION = 1
VERTICAL_FOV_DEG = float(np.rad2deg(2 * np.arctan(540 / 1069.12)))
NEAR, FAR = 0.05, 20.0
DEPTH_RANGE_M = (0.4, 10.0)
# Boxes smaller than this at 1920x1080 (half the difficulty-4 minimum of 50x30) are left out.
MIN_BOX_REFERENCE = (25, 15)
OBJECT_IMAGES_PER_INSTANCE = 36
RENDER_INFO_FILE = "render_info.json"      # settings and per-scan statistics (what makes a scan skippable)
REPORT_FILE = "render_report.json"         # the dataset-level quality summary of the last run
CONTACT_SHEET_FILE = "contact_sheet.png"
_PROGRESS_EVERY = 12


# ====================================================================== one view
def _projection(image_size) -> list[float]:
    w, h = image_size
    return p.computeProjectionMatrixFOV(VERTICAL_FOV_DEG, w / h, NEAR, FAR)


def render_rgbd_seg(client: int, eye, forward, image_size, light: avd_layout.Light, projection):
    """(rgb uint8 [H, W, 3] as rendered, depth metres [H, W] (inf where nothing), segmentation int [H, W])."""
    w, h = image_size
    view = p.computeViewMatrix(list(eye), list(np.asarray(eye) + forward), [0, 0, 1], physicsClientId=client)
    _, _, rgba, depth_buffer, seg = p.getCameraImage(
        w, h, view, projection, renderer=p.ER_TINY_RENDERER, shadow=0,
        lightDirection=list(light.direction), lightColor=list(light.color), lightAmbientCoeff=light.ambient,
        lightDiffuseCoeff=light.diffuse, lightSpecularCoeff=light.specular, physicsClientId=client)
    rgb = np.asarray(rgba, np.uint8).reshape(h, w, 4)[..., :3]
    buffer = np.asarray(depth_buffer, np.float64).reshape(h, w)
    depth = np.where(buffer < 1.0, FAR * NEAR / (FAR - (FAR - NEAR) * buffer), np.inf)  # linearised z
    return rgb, depth, np.asarray(seg, np.int64).reshape(h, w)


def camera_finish(rgb: np.ndarray, exposure: float, rng: np.random.Generator) -> np.ndarray:
    """Exposure, a slight blur (anti-aliasing), sensor noise (OpenCV's generator, seeded from rng)."""
    blurred = cv2.GaussianBlur(rgb, (3, 3), 0.6).astype(np.float32)
    cv2.setRNGSeed(int(rng.integers(2**31)))
    noise = np.empty(rgb.shape, np.float32)
    cv2.randn(noise, 0.0, 2.0)
    return cv2.convertScaleAbs(blurred * np.float32(exposure * rng.uniform(0.93, 1.07)) + noise)


def depth_sensor(depth_m: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    """uint16 millimetres with the sensor's gaps (out of range; about half of the depth-edge pixels)."""
    finite = np.where(np.isfinite(depth_m), depth_m, 0.0).astype(np.float32)
    kernel = np.ones((3, 3), np.uint8)
    spread = cv2.dilate(finite, kernel) - cv2.erode(finite, kernel)
    edge = (spread > 0.08 * np.maximum(finite, 1e-3)) & (rng.random(depth_m.shape, dtype=np.float32) < 0.5)
    valid = (finite >= DEPTH_RANGE_M[0]) & (finite <= DEPTH_RANGE_M[1]) & ~edge
    return np.where(valid, np.round(finite * 1000.0), 0).astype(np.uint16)


def instance_boxes(instance_map: np.ndarray, depth_m: np.ndarray, image_size) -> list[dict]:
    """Tight box of each instance's visible pixels, its difficulty, and whether it is truncated (touches
    the border) or occluded (something nearer borders its visible pixels); tiny boxes left out."""
    w, h = image_size
    min_w = MIN_BOX_REFERENCE[0] * w / avd_io.REFERENCE_IMAGE_SIZE[0]
    min_h = MIN_BOX_REFERENCE[1] * h / avd_io.REFERENCE_IMAGE_SIZE[1]
    boxes = []
    for instance_id in np.flatnonzero(np.bincount(instance_map.ravel())[1:]) + 1:
        mask = instance_map == instance_id
        rows, cols = np.flatnonzero(mask.any(1)), np.flatnonzero(mask.any(0))
        x0, y0, x1, y1 = int(cols[0]), int(rows[0]), int(cols[-1]) + 1, int(rows[-1]) + 1
        bw, bh = x1 - x0, y1 - y0
        if max(bw, bh) < max(min_w, min_h) or min(bw, bh) < min(min_w, min_h):
            continue
        # Occlusion: within the box grown by 2 px, pixels next to the instance that are clearly nearer.
        ys, xs = slice(max(y0 - 2, 0), min(y1 + 2, h)), slice(max(x0 - 2, 0), min(x1 + 2, w))
        crop = mask[ys, xs].astype(np.uint8)
        ring = (cv2.dilate(crop, np.ones((5, 5), np.uint8)) > 0) & (crop == 0)
        nearest = float(depth_m[ys, xs][crop > 0].min())
        occluded = bool(ring.any() and (depth_m[ys, xs][ring] < nearest - 0.03).mean() > 0.15)
        boxes.append({"box": (x0, y0, x1, y1, int(instance_id), avd_io.difficulty_of_box(bw, bh, w, h)),
                      "truncated": x0 == 0 or y0 == 0 or x1 == w or y1 == h, "occluded": occluded,
                      "pixels": int(crop.sum())})
    return boxes


# ====================================================================== one scan
def render_scan(layout: ScanLayout, root: str, image_size, seed: int, progress=None) -> dict:
    """Render and write one scan folder; returns its quality statistics."""
    started = time.perf_counter()
    client = p.connect(p.DIRECT)
    try:
        builder = SceneBuilder(client)
        builder.scan(layout)
        lut = builder.instance_lut()
        projection = _projection(image_size)
        n = layout.num_views
        w, h = image_size
        rgb_all = np.empty((n, h, w, 3), np.uint8)
        depth_all = np.empty((n, h, w), np.uint16)
        boxes, flags = [], []
        for view in range(n):
            eye, forward = layout.camera(view)
            rgb, depth_m, seg = render_rgbd_seg(client, eye, forward, image_size, layout.light, projection)
            rng = avd_layout.rng_for(seed, layout.name, str(view))
            rgb_all[view] = camera_finish(rgb, layout.light.exposure, rng)
            depth_all[view] = depth_sensor(depth_m, rng)
            found = instance_boxes(lut[seg + 1], depth_m, image_size)
            boxes.append([b["box"] for b in found])
            flags.append(found)
            if progress is not None and (view + 1) % _PROGRESS_EVERY == 0:
                progress.put(_PROGRESS_EVERY)
        if progress is not None and n % _PROGRESS_EVERY:
            progress.put(n % _PROGRESS_EVERY)
    finally:
        p.disconnect(client)
    render_seconds = time.perf_counter() - started
    poses = layout.avd_poses()
    record = avd_write.ScanRecord(
        name=layout.name, image_names=layout.image_names(), rgb=list(rgb_all), depth=list(depth_all),
        moves=layout.moves, boxes=boxes, world_pos=poses["world_pos"], direction=poses["direction"],
        R=poses["R"], t=poses["t"], cluster_id=poses["cluster_id"], scale=avd_layout.SCALE,
        present_instances=[catalog.NAMES_BY_ID[i] for i in _seen_instances(boxes)])
    avd_write.write_avd_scan(root, record)
    stats = _scan_stats(layout, flags, image_size)
    stats.update(render_seconds=round(render_seconds, 2), total_seconds=round(time.perf_counter() - started, 2))
    return stats


def _seen_instances(boxes: list[list[tuple]]) -> list[int]:
    """The scan's present instances: those with a box in some view (one placed where no grid point sees
    it, e.g. deep on a shelf, is not listed, as the real dataset lists annotated instances)."""
    return sorted({box[4] for view in boxes for box in view})


def _scan_stats(layout: ScanLayout, flags: list[list[dict]], image_size) -> dict:
    """Per instance seen: views with a box, labelled (difficulty <= 4), small (4-5), truncated, occluded,
    box heights; and the forward-move proxy (does the target's box grow one step forward?)."""
    per_instance = {}
    box_of = [{b["box"][4]: b for b in view} for view in flags]
    present = _seen_instances([[b["box"] for b in view] for view in flags])
    for instance_id in present:
        seen = [view[instance_id] for view in box_of if instance_id in view]
        heights = [b["box"][3] - b["box"][1] for b in seen]
        per_instance[catalog.NAMES_BY_ID[instance_id]] = {
            "views": len(seen), "labelled": sum(b["box"][5] <= 4 for b in seen),
            "small": sum(b["box"][5] >= 4 for b in seen), "truncated": sum(b["truncated"] for b in seen),
            "occluded": sum(b["occluded"] for b in seen),
            "box_height_px": [min(heights), max(heights)]}
    grows, forward_pairs = 0, 0
    for view, boxes in enumerate(box_of):
        ahead = layout.moves[view, 4]
        for instance_id, b in boxes.items():
            if ahead >= 0 and b["box"][5] <= 4 and instance_id in box_of[ahead]:
                forward_pairs += 1
                grows += _area(box_of[ahead][instance_id]["box"]) > _area(b["box"])
    return {"points": len(layout.points), "views": layout.num_views, "placed": len(layout.present_ids),
            "present": len(present),
            "instances": per_instance, "forward_box_grows": round(grows / max(forward_pairs, 1), 3),
            "translations_possible": round(float((layout.moves[:, 2:] >= 0).mean()), 3)}


def _area(box) -> int:
    return (box[2] - box[0]) * (box[3] - box[1])


# ====================================================================== object images
def render_object_images(instance_id: int, objects_root: str, image_size, seed: int, count: int,
                         progress=None) -> dict:
    """`count` images of one instance alone: half on a plain background, half among clutter on a
    textured floor before a textured wall; viewpoint, distance, yaw and light vary. Returns annotations."""
    instance = catalog.INSTANCES[instance_id - 1]
    rng = avd_layout.rng_for(seed, "objects", instance.name)
    folder = Path(objects_root) / instance.name
    folder.mkdir(parents=True, exist_ok=True)
    for stale in folder.glob("*.jpg"):  # from a run with other settings
        stale.unlink()
    client = p.connect(p.DIRECT)
    annotations = {}
    try:
        builder = SceneBuilder(client)
        floor = builder.box(Rect(0, 0, 3, 3), -0.02, 0.02, (1, 1, 1, 1), catalog.FLOOR_TEXTURES[0], 0.6)
        wall = builder.box(Rect(0, 1.5, 3, 0.05), 0.0, 2.5, (1, 1, 1, 1), catalog.WALL_TEXTURES[0], 1.2)
        target = builder.place(Placement(instance_id, instance.shape, 0.0, 0.0, 0.0, 0.0, "floor"))
        clutter = [builder.place(Placement(0, avd_homes.clutter_shape(rng, kind), 0, 0, 0, 0, "floor"))
                   for kind in ("blob", "blob", "book", "blob", "book")]
        target_position = p.getBasePositionAndOrientation(target, physicsClientId=client)[0]
        clutter_heights = [p.getBasePositionAndOrientation(b, physicsClientId=client)[0][2] for b in clutter]
        projection = _projection(image_size)
        height = catalog.height_of(instance.shape)
        extent = max(height, 2 * catalog.footprint_radius(instance.shape))
        index = 0
        for _ in range(50 * count):  # views where the object is too small are drawn again
            if index == count:
                break
            plain = index % 2 == 0
            yaw = rng.uniform(-np.pi, np.pi)
            p.resetBasePositionAndOrientation(target, target_position, p.getQuaternionFromEuler((0, 0, yaw)),
                                              physicsClientId=client)
            for body, base_z in zip(clutter, clutter_heights):  # around the target, or away for a plain background
                angle, radius = rng.uniform(-np.pi, np.pi), rng.uniform(0.12, 0.7)
                position = (0.0, 0.0, -50.0) if plain else (np.cos(angle) * radius, np.sin(angle) * radius, base_z)
                p.resetBasePositionAndOrientation(body, position, p.getQuaternionFromEuler((0, 0, angle)),
                                                  physicsClientId=client)
            if not plain:
                for body, textures in ((floor, catalog.FLOOR_TEXTURES), (wall, catalog.WALL_TEXTURES)):
                    texture = str(rng.choice([t for t in textures if t]))
                    p.changeVisualShape(body, -1, textureUniqueId=builder.texture(texture),
                                        rgbaColor=list(avd_layout.tint(rng, rng.uniform(0.6, 1.0))),
                                        physicsClientId=client)
            distance = rng.uniform(0.25, 1.4) * extent / 0.15
            elevation, azimuth = rng.uniform(0.1, 0.9), rng.uniform(-np.pi, np.pi)
            centre = np.array([0.0, 0.0, height / 2]) + rng.normal(0, 0.02 * distance, 3)
            eye = centre + distance * np.array([np.cos(azimuth) * np.cos(elevation),
                                                np.sin(azimuth) * np.cos(elevation), np.sin(elevation)])
            light = avd_homes.random_light(rng)
            rgb, depth_m, seg = render_rgbd_seg(client, eye, (centre - eye) / distance, image_size, light, projection)
            mask = seg == target
            found = instance_boxes(np.where(mask, instance_id, 0), depth_m, image_size)
            if not found or found[0]["box"][5] > 4:  # smaller than the labelled minimum (50x30 at 1920x1080)
                continue
            if plain:  # everything but the object becomes one plain colour
                rgb = np.where(mask[..., None], rgb, rng.integers(30, 230, 3).astype(np.uint8))
            image = camera_finish(rgb, light.exposure, rng)
            name = f"{instance.name}/{index:04d}.jpg"
            cv2.imwrite(str(Path(objects_root) / name), cv2.cvtColor(image, cv2.COLOR_RGB2BGR))
            annotations[name] = {"instance_id": instance_id, "box": list(found[0]["box"][:4])}
            index += 1
            if progress is not None:
                progress.put(1)
    finally:
        p.disconnect(client)
    if index < count:
        raise RuntimeError(f"{instance.name}: only {index} of {count} object images large enough")
    return annotations


# ====================================================================== the dataset
def _settings(image_size, seed, max_points, homes) -> dict:
    return {"version": RENDER_VERSION, "seed": seed, "image_size": list(image_size), "max_points": max_points,
            "homes": homes, "edge_keep": avd_layout.HOME_SCALES[homes].edge_keeps()}


def _render_info(root: Path) -> dict:
    """render_info.json of root ({} if none); a render from before the home scales was of the "small" homes,
    one from before edge_keep kept every free path."""
    try:
        info = json.loads((root / RENDER_INFO_FILE).read_text())
    except (OSError, json.JSONDecodeError):
        return {}
    return {"homes": "small", "edge_keep": 1.0, **info} if "version" in info else info


def layout_settings(root) -> dict | None:
    """seed, max_points, homes and edge_keep of a synthetic AVD root's render_info.json; None for a root
    without one (a real AVD) or of another RENDER_VERSION."""
    info = _render_info(Path(root))
    if info.get("version") != RENDER_VERSION or not {"seed", "max_points", "homes"} <= set(info):
        return None
    return {key: info[key] for key in ("seed", "max_points", "homes", "edge_keep")}


def rendered_layouts(root, edge_keep: float | dict[str, float] | None = None) -> dict[str, ScanLayout] | None:
    """The layouts a synthetic AVD root was rendered from, rebuilt from its layout_settings (the layout is
    deterministic), edge_keep replaced if given (for every home, or per home); None where there are no such
    settings."""
    settings = layout_settings(root)
    if settings is None:
        return None
    return avd_homes.dataset_layout(int(settings["seed"]), max_points=int(settings["max_points"]),
                                    homes=settings["homes"],
                                    edge_keep=settings["edge_keep"] if edge_keep is None else edge_keep)


def _scan_complete(root: Path, info: dict, settings: dict, layout: ScanLayout) -> bool:
    if {k: info.get(k) for k in settings} != settings or layout.name not in info.get("scans", {}):
        return False
    annotations = root / layout.name / avd_io.ANNOTATIONS_FILE
    return annotations.is_file() and (root / layout.name / avd_io.IMAGE_STRUCTS_FILE).is_file()


def _worker_init(progress_queue, parent_pid: int):
    global _PROGRESS
    _PROGRESS = progress_queue
    exit_with_parent(parent_pid)


def _run_task(task):
    kind, args = task
    if kind == "scan":
        return kind, args[0].name, render_scan(*args, progress=_PROGRESS)
    return kind, args[0], render_object_images(*args, progress=_PROGRESS)


def render_synthetic_avd(root="data/synthetic-avd", objects_root="data/synthetic-avd-objects",
                         image_size=(384, 216), seed=0, scans=None, workers=2, max_points=None,
                         objects_per_instance=OBJECT_IMAGES_PER_INSTANCE, gmes=True,
                         homes=avd_layout.DEFAULT_HOMES) -> dict:
    """Render the synthetic AVD root (scans skipped when already rendered with these settings) and the
    object images; write instance_id_map.txt, render_info.json (settings, per-scan quality), a contact
    sheet and render_report.json (the returned statistics; with gmes, also the fraction of tasks whose
    GMES end state differs from the start, read back through avd_io.read_avd). Prints time and images/s."""
    started = time.perf_counter()
    root, objects_root = Path(root), Path(objects_root)
    image_size = (int(image_size[0]), int(image_size[1]))
    layouts = avd_homes.dataset_layout(seed, max_points=max_points, homes=homes)
    max_points = avd_layout.HOME_SCALES[homes].max_points if max_points is None else max_points
    scans = list(avd_layout.SCANS if scans is None else scans)
    unknown = [s for s in scans if s not in layouts]
    if unknown:
        raise ValueError(f"unknown scan {unknown[0]!r}; the synthetic scans are {', '.join(avd_layout.SCANS)}")
    avd_write.write_instance_map(root, catalog.NAMES_BY_ID)
    for stale in root.glob(".*.tmp"):   # the half-written scan folders of a killed render
        shutil.rmtree(stale, ignore_errors=True)
    settings = _settings(image_size, seed, max_points, homes)
    info = _render_info(root)
    if {k: info.get(k) for k in settings} != settings:
        info = {**settings, "scans": {}}
    todo = [s for s in scans if not _scan_complete(root, info, settings, layouts[s])]
    # (the object images belong to no home)
    object_settings = {**{k: v for k, v in settings.items() if k != "homes"}, "per_instance": objects_per_instance}
    objects_info = _render_info(objects_root)
    objects_done = (objects_info.get("settings") == object_settings
                    and (objects_root / "annotations.json").is_file())
    # Largest scans first, object images (short tasks) last, so the processes finish together.
    tasks = [("scan", (layouts[s], str(root), image_size, seed)) for s in
             sorted(todo, key=lambda s: -layouts[s].num_views)]
    if not objects_done:
        tasks += [("objects", (inst.id, str(objects_root), image_size, seed, objects_per_instance))
                  for inst in catalog.INSTANCES]
    total = sum(layouts[s].num_views for s in todo) + (0 if objects_done else 33 * objects_per_instance)

    object_annotations = {}
    if tasks:
        context = mp.get_context("spawn")  # a fresh interpreter per process: no pybullet state inherited
        progress_queue = context.Queue()
        # ProcessPoolExecutor, not multiprocessing.Pool: a worker that dies (killed, out of memory) breaks
        # the pool with an error here instead of leaving its task waiting for ever.
        with ProcessPoolExecutor(max(1, min(workers, len(tasks))), mp_context=context, initializer=_worker_init,
                                 initargs=(progress_queue, os.getpid())) as pool, \
                tqdm(total=total, unit="img", desc="synthetic AVD", smoothing=0.1) as bar:
            pending = {pool.submit(_run_task, task) for task in tasks}
            while pending:
                done, pending = wait(pending, timeout=0.2, return_when=FIRST_COMPLETED)
                while not progress_queue.empty():
                    bar.update(progress_queue.get())
                for result in done:
                    try:
                        kind, name, value = result.result()  # re-raises a worker's exception here
                    except BrokenProcessPool:
                        raise ChildProcessError("synthetic AVD: a rendering process died (killed, or out of memory?); "
                                           "run again to continue from the finished scans") from None
                    if kind == "scan":
                        info["scans"][name] = value
                        write_json_atomic(root / RENDER_INFO_FILE, info)
                    else:
                        object_annotations.update(value)
    if not objects_done:
        write_json_atomic(objects_root / "annotations.json", dict(sorted(object_annotations.items())))
        write_json_atomic(objects_root / RENDER_INFO_FILE, {"settings": object_settings,
                                                            "images": len(object_annotations)})
    write_contact_sheet(root, scans, objects_root, root / CONTACT_SHEET_FILE)
    seconds = time.perf_counter() - started
    stats = summarise(info, scans)
    if gmes:
        stats["gmes"] = gmes_end_states(root, scans)
    stats.update(rendered_images=total, seconds=round(seconds, 1),
                 images_per_second=round(total / seconds, 1) if total else 0.0,
                 skipped_scans=[s for s in scans if s not in todo], object_images_skipped=objects_done,
                 root=str(root), objects_root=str(objects_root), contact_sheet=str(root / CONTACT_SHEET_FILE))
    write_json_atomic(root / REPORT_FILE, stats)
    print(f"synthetic AVD: {total} images in {seconds:.1f} s ({stats['images_per_second']} images/s, "
          f"{workers} processes); {len(stats['skipped_scans'])} scans already present")
    return stats


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--root", default="data/synthetic-avd")
    parser.add_argument("--objects-root", default="data/synthetic-avd-objects")
    parser.add_argument("--size", default="384x216", help="WxH of every image (default 0.2 of 1920x1080)")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--scans", nargs="*", default=None, help="default: all 14")
    args = parser.parse_args(argv)
    width, height = (int(v) for v in args.size.lower().split("x"))
    stats = render_synthetic_avd(args.root, args.objects_root, (width, height), args.seed, args.scans, args.workers)
    print(json.dumps({k: stats[k] for k in ("scans", "views", "points_per_scan", "present_per_scan", "gmes")}, indent=1))


if __name__ == "__main__":
    main()
