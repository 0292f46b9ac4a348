"""The oracle state's raw part: where each visible target is in the camera frame, from the depth image at
its box (docs/interfaces.md, "Target positions").

For view n and visible target k with box (x0, y0, x1, y1) in pixels of the stored image:

    Z = median of the valid (non-zero) depth pixels in the central half of the box (the middle half of its
        width and of its height: the object, not the background around it), millimetres
    (u, v) = the box centre;  X = (u - cx) Z / fx,  Y = (v - cy) Z / fy

x right, y down, z along the optical axis (the pinhole model of the depth image registered to the RGB).
A box whose central half has no valid depth falls back to the whole box; with none there either (or a
target not visible), the entry is (0, 0, 0), which no real position has (Z >= the sensor's near limit).

Intrinsics, per scan: the scan folder's `cameras.txt` (COLMAP's text format, `CAMERA_ID MODEL WIDTH HEIGHT
PARAMS...`, the first camera line) where the folder has one; otherwise AVD's published set for 1920x1080
(PUBLISHED_INTRINSICS). Either is scaled to the stored image size.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from aodjax.graph import ViewGraph
from precompute.avd_io import DEPTH_DIR, depth_name
from precompute.features import read_image_file

CAMERAS_FILE = "cameras.txt"
# fx, fy, cx, cy of a 1920x1080 AVD image (the dataset's published camera, avd-format notes)
PUBLISHED_INTRINSICS = {"size": (1920, 1080), "fx": 1070.00, "fy": 1069.12, "cx": 927.269, "cy": 545.760}
# COLMAP camera models: the parameter positions of fx, fy, cx, cy (one focal length: f at 0 for both)
_COLMAP_MODELS = {"SIMPLE_PINHOLE": (0, 0, 1, 2), "SIMPLE_RADIAL": (0, 0, 1, 2), "RADIAL": (0, 0, 1, 2),
                  "PINHOLE": (0, 1, 2, 3), "OPENCV": (0, 1, 2, 3), "FULL_OPENCV": (0, 1, 2, 3)}


class CameraError(ValueError):
    """A cameras.txt that cannot be read (one line, naming the file and the line)."""


def read_intrinsics(scan_dir: Path, image_size: tuple[int, int]) -> dict:
    """{"fx", "fy", "cx", "cy", "source"} in pixels of image_size (W, H)."""
    path = Path(scan_dir) / CAMERAS_FILE
    camera, source = PUBLISHED_INTRINSICS, "published AVD intrinsics (fx 1070.00, fy 1069.12, cx 927.269, cy 545.760 at 1920x1080)"
    if path.is_file():
        camera, source = _read_colmap_camera(path), str(path)
    sx, sy = image_size[0] / camera["size"][0], image_size[1] / camera["size"][1]
    return {"fx": camera["fx"] * sx, "fy": camera["fy"] * sy, "cx": camera["cx"] * sx, "cy": camera["cy"] * sy,
            "source": source}


def _read_colmap_camera(path: Path) -> dict:
    for number, line in enumerate(path.read_text().splitlines(), 1):
        fields = line.split()
        if not fields or fields[0].startswith("#"):
            continue
        if len(fields) < 5 or fields[1] not in _COLMAP_MODELS:
            raise CameraError(f"{path}: line {number}: expected 'CAMERA_ID MODEL WIDTH HEIGHT PARAMS...' with a "
                              f"model of {', '.join(_COLMAP_MODELS)}")
        try:
            width, height = int(fields[2]), int(fields[3])
            params = [float(v) for v in fields[4:]]
            fx, fy, cx, cy = (params[i] for i in _COLMAP_MODELS[fields[1]])
        except (ValueError, IndexError):
            raise CameraError(f"{path}: line {number}: unreadable size or too few parameters for {fields[1]}") from None
        return {"size": (width, height), "fx": fx, "fy": fy, "cx": cx, "cy": cy}
    raise CameraError(f"{path}: no camera line")


def box_depth(depth_mm: np.ndarray, box) -> float:
    """Median valid depth (mm) in the central half of the box, else in the whole box; 0 with none."""
    h, w = depth_mm.shape
    x0, y0, x1, y1 = (float(v) for v in box)
    for shrink in (0.25, 0.0):
        mx, my = shrink * (x1 - x0), shrink * (y1 - y0)
        c0, c1 = int(np.floor(x0 + mx)), int(np.ceil(x1 - mx))
        r0, r1 = int(np.floor(y0 + my)), int(np.ceil(y1 - my))
        c0, r0 = min(max(c0, 0), w - 1), min(max(r0, 0), h - 1)
        patch = depth_mm[r0:min(max(r1, r0 + 1), h), c0:min(max(c1, c0 + 1), w)]
        valid = patch[patch > 0]
        if valid.size:
            return float(np.median(valid))
    return 0.0


def view_target_positions(depth_mm: np.ndarray, boxes: np.ndarray, visible: np.ndarray, intrinsics: dict
                          ) -> np.ndarray:
    """float32 [K, 3]: (X, Y, Z) mm of every visible target of one view (module docstring), zeros elsewhere."""
    out = np.zeros((boxes.shape[0], 3), np.float32)
    for k in np.flatnonzero(visible):
        z = box_depth(depth_mm, boxes[k])
        if z > 0:
            u, v = (boxes[k, 0] + boxes[k, 2]) / 2, (boxes[k, 1] + boxes[k, 3]) / 2
            out[k] = ((u - intrinsics["cx"]) * z / intrinsics["fx"], (v - intrinsics["cy"]) * z / intrinsics["fy"], z)
    return out


def target_positions(root, graph: ViewGraph) -> tuple[np.ndarray, dict]:
    """float32 [N, K, 3] (X, Y, Z) mm for every view of the graph, read from the depth images under root,
    and the intrinsics used per scan."""
    root = Path(root)
    intrinsics = {scan: read_intrinsics(root / scan, graph.image_size) for scan in graph.scan_names}
    out = np.zeros(graph.visible.shape + (3,), np.float32)
    for view in np.flatnonzero(graph.visible.any(1)):
        scan = graph.scan_names[graph.scan_of_view[view]]
        depth = read_image_file(root / scan / DEPTH_DIR / depth_name(graph.image_names[view]), "depth")
        out[view] = view_target_positions(depth, graph.boxes[view], graph.visible[view], intrinsics[scan])
    return out, intrinsics
