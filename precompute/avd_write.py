"""Write scans in the Active Vision Dataset's real on-disk layout (what precompute/avd_io.py reads): the
synthetic renderer's output and the round-trip tests' input. Every file is written atomically."""

from __future__ import annotations

import dataclasses
import io
import json
import os
from pathlib import Path
from typing import Callable

import cv2
import numpy as np
import scipy.io
from scipy.spatial.transform import Rotation

from aodjax.actions import MOVES, NUM_MOVES
from aodjax.atomic import atomic_directory, write_text_atomic
from precompute.avd_io import (ANNOTATIONS_FILE, DEPTH_DIR, IMAGE_STRUCTS_FILE, INSTANCE_MAP_FILE, MAT_MOVE_FIELD,
                               MAT_STRUCT_FIELDS, PRESENT_INSTANCES_FILE, RGB_DIR, RGB_NAME, depth_name)


@dataclasses.dataclass
class ScanRecord:
    """One scan to write. A view whose R holds NaN is written as not reconstructed (empty R, t, poses)."""
    name: str                                # "Home_001_1"
    image_names: list[str]                   # RGB names "000110000010101.jpg", index order = view order
    rgb: list[np.ndarray] | Callable[[int], np.ndarray]    # uint8 [H, W, 3] RGB
    depth: list[np.ndarray] | Callable[[int], np.ndarray]  # uint16 [H, W] millimetres, 0 = missing
    moves: np.ndarray                        # int32 [n, 6] local view index per move (aodjax.actions order), -1 impossible
    boxes: list[list[tuple[int, int, int, int, int, int]]]  # per view: (xmin, ymin, xmax, ymax, instance_id, difficulty)
    world_pos: np.ndarray                    # float [n, 3] (.mat units; world_pos * scale = mm)
    direction: np.ndarray                    # float [n, 3]
    R: np.ndarray                            # float [n, 3, 3]
    t: np.ndarray                            # float [n, 3]
    cluster_id: np.ndarray                   # int [n]
    scale: float
    present_instances: list[str]


def write_instance_map(root: str | os.PathLike, names_by_id: dict[int, str]) -> None:
    """instance_id_map.txt, "name id" per line in id order, written atomically."""
    root = Path(root)
    root.mkdir(parents=True, exist_ok=True)
    text = "".join(f"{names_by_id[i]} {i}\n" for i in sorted(names_by_id))
    write_text_atomic(root / INSTANCE_MAP_FILE, text)


def _write_mat(path: Path, contents: dict) -> None:
    """savemat with a fixed header text: scipy stamps the creation time there, and the same scan
    should give the same bytes."""
    buffer = io.BytesIO()
    scipy.io.savemat(buffer, contents)
    data = bytearray(buffer.getvalue())
    header = b"MATLAB 5.0 MAT-file, written by aodjax precompute.avd_io"
    data[:116] = header.ljust(116, b" ")  # the MAT v5 header is 116 bytes of text
    path.write_bytes(bytes(data))


def write_avd_scan(root: str | os.PathLike, scan: ScanRecord) -> None:
    """Write one scan folder in the real AVD layout, atomically: a failed write leaves no half scan.

    Everything goes into a hidden temporary folder beside the scan (aodjax.atomic.atomic_directory),
    renamed into place at the end (replacing an older folder of the same name).
    """
    _check_record(scan)
    with atomic_directory(Path(root) / scan.name) as tmp:
        _write_images(tmp, scan)
        (tmp / ANNOTATIONS_FILE).write_text(json.dumps(_annotations(scan), indent=1) + "\n")
        _write_mat(tmp / IMAGE_STRUCTS_FILE, {"image_structs": _image_structs(scan), "scale": float(scan.scale)})
        (tmp / PRESENT_INSTANCES_FILE).write_text("".join(f"{name}\n" for name in scan.present_instances))


def _check_record(scan: ScanRecord) -> None:
    n = len(scan.image_names)
    if n == 0:
        raise ValueError(f"{scan.name}: a scan needs at least one image")
    bad_names = [name for name in scan.image_names if not RGB_NAME.match(name)]
    if bad_names:
        raise ValueError(f"{scan.name}: {bad_names[0]!r} is not an AVD RGB image name (15 digits ending in 01, .jpg)")
    shapes = {"moves": (np.shape(scan.moves), (n, NUM_MOVES)), "world_pos": (np.shape(scan.world_pos), (n, 3)),
              "direction": (np.shape(scan.direction), (n, 3)), "R": (np.shape(scan.R), (n, 3, 3)),
              "t": (np.shape(scan.t), (n, 3)), "cluster_id": (np.shape(scan.cluster_id), (n,))}
    for field, (shape, expected) in shapes.items():
        if shape != expected:
            raise ValueError(f"{scan.name}: {field} has shape {shape}, expected {expected}")
    if len(scan.boxes) != n:
        raise ValueError(f"{scan.name}: boxes has {len(scan.boxes)} views, expected {n}")
    if not ((np.asarray(scan.moves) >= -1) & (np.asarray(scan.moves) < n)).all():
        raise ValueError(f"{scan.name}: moves holds a view index outside -1..{n - 1}")


def _image(source, i: int) -> np.ndarray:
    return source(i) if callable(source) else source[i]


def _write_images(folder: Path, scan: ScanRecord) -> None:
    (folder / RGB_DIR).mkdir()
    (folder / DEPTH_DIR).mkdir()
    for i, name in enumerate(scan.image_names):
        rgb, depth = _image(scan.rgb, i), _image(scan.depth, i)
        if rgb.dtype != np.uint8 or rgb.ndim != 3 or rgb.shape[2] != 3:
            raise ValueError(f"{scan.name}: image {name}: rgb must be uint8 [H, W, 3], got {rgb.dtype} {rgb.shape}")
        if depth.dtype != np.uint16 or depth.shape != rgb.shape[:2]:
            raise ValueError(f"{scan.name}: image {name}: depth must be uint16 {rgb.shape[:2]}, "
                             f"got {depth.dtype} {depth.shape}")
        ok_rgb = cv2.imwrite(str(folder / RGB_DIR / name), cv2.cvtColor(rgb, cv2.COLOR_RGB2BGR))
        ok_depth = cv2.imwrite(str(folder / DEPTH_DIR / depth_name(name)), depth)
        if not (ok_rgb and ok_depth):
            raise OSError(f"{scan.name}: image {name}: cv2.imwrite failed")


def _annotations(scan: ScanRecord) -> dict:
    annotations = {}
    for i, name in enumerate(scan.image_names):
        entry = {"bounding_boxes": [[int(v) for v in box] for box in scan.boxes[i]]}
        for move_index, move in enumerate(MOVES):
            target = int(scan.moves[i][move_index])
            entry[move] = scan.image_names[target] if target >= 0 else ""
        annotations[name] = entry
    return annotations


def _image_structs(scan: ScanRecord) -> np.ndarray:
    """The 1 x n MATLAB struct array of the real image_structs.mat (every field, real order)."""
    structs = np.empty((1, len(scan.image_names)), dtype=[(field, object) for field in MAT_STRUCT_FIELDS])
    empty = np.zeros((0, 0))
    for i, name in enumerate(scan.image_names):
        R = np.asarray(scan.R[i], np.float64)
        reconstructed = bool(np.isfinite(R).all())
        world_pos = np.asarray(scan.world_pos[i], np.float64).reshape(3, 1)
        if reconstructed:
            qx, qy, qz, qw = Rotation.from_matrix(R).as_quat()
            pose = {"t": np.asarray(scan.t[i], np.float64).reshape(3, 1), "R": R, "world_pos": world_pos,
                    "direction": np.asarray(scan.direction[i], np.float64).reshape(3, 1),
                    "quat": np.array([[qw], [qx], [qy], [qz]]), "scaled_world_pos": world_pos * scan.scale}
        else:
            pose = dict.fromkeys(("t", "R", "world_pos", "direction", "quat", "scaled_world_pos"), empty)
        moves = {}
        for move_index, move in enumerate(MOVES):
            target = int(scan.moves[i][move_index])
            moves[MAT_MOVE_FIELD[move]] = scan.image_names[target] if target >= 0 else ""
        values = {"image_name": name, **pose, "image_id": int(name[5:11]), "camera_id": int(name[11:13]),
                  "cluster_id": int(scan.cluster_id[i]), **moves}
        structs[0, i] = tuple(values[field] for field in MAT_STRUCT_FIELDS)
    return structs
