"""Read the Active Vision Dataset (AVD) in its real on-disk layout.

`read_avd` turns scan folders into one `aodjax.graph.ViewGraph`, checking everything it reads;
precompute/avd_write.py writes the same layout (synthetic data, round-trip tests).
The layout and the readings it takes are in docs/decisions.md D1 (and docs/interfaces.md).
"""

from __future__ import annotations

import dataclasses
import json
import os
import re
from pathlib import Path

import cv2
import numpy as np
import scipy.io

from aodjax.actions import MAT_FIELDS, MOVES, NUM_MOVES
from aodjax.graph import ViewGraph
from aodjax.textfile import read_text

INSTANCE_MAP_FILE = "instance_id_map.txt"
ANNOTATIONS_FILE = "annotations.json"
IMAGE_STRUCTS_FILE = "image_structs.mat"
PRESENT_INSTANCES_FILE = "present_instance_names.txt"
RGB_DIR = "jpg_rgb"
DEPTH_DIR = "high_res_depth"

# Fields of one element of the real image_structs struct array, in the real order.
MAT_STRUCT_FIELDS = ("image_name", "t", "R", "world_pos", "direction", "quat", "scaled_world_pos",
                     "image_id", "camera_id", "cluster_id", "rotate_cw", "rotate_ccw",
                     "translate_forward", "translate_backward", "translate_right", "translate_left")
MAT_MOVE_FIELD = dict(zip(MOVES, MAT_FIELDS))  # aodjax move name -> its field name in the .mat

SCAN_NAME = re.compile(r"^(Home|Office)_\d{3}_\d+$")
# 15 digits: scene type, scene number (3), scan, image index (6), camera (2), image type (01 = RGB).
RGB_NAME = re.compile(r"^\d{13}01\.jpg$")

# Difficulty buckets (docs/decisions.md D1.2): (min larger side, min smaller side) at 1920x1080, best first.
DIFFICULTY_THRESHOLDS = ((300, 100), (200, 75), (100, 50), (50, 30))
REFERENCE_IMAGE_SIZE = (1920, 1080)


class AVDFormatError(ValueError):
    """AVD data on disk that cannot be read; the message is one line naming scan, file, image and field."""


def _error(where: str, problem: str, image: str | None = None, field: str | None = None) -> AVDFormatError:
    parts = [where] + ([f"image {image}"] if image else []) + ([field] if field else []) + [problem]
    return AVDFormatError(": ".join(parts))


def difficulty_of_box(w: float, h: float, image_w: int, image_h: int) -> int:
    """AVD difficulty 1..5 of a w x h box in an image_w x image_h image (buckets defined at 1920x1080)."""
    w_ref = w * REFERENCE_IMAGE_SIZE[0] / image_w
    h_ref = h * REFERENCE_IMAGE_SIZE[1] / image_h
    larger, smaller = max(w_ref, h_ref), min(w_ref, h_ref)
    for difficulty, (min_larger, min_smaller) in enumerate(DIFFICULTY_THRESHOLDS, start=1):
        if larger >= min_larger and smaller >= min_smaller:
            return difficulty
    return len(DIFFICULTY_THRESHOLDS) + 1


def depth_name(rgb_name: str) -> str:
    """High-resolution depth file of an RGB image: image type 01 -> 03, .png."""
    return rgb_name[:13] + "03.png"


# ====================================================================== reading
def read_instance_map(root: str | os.PathLike) -> dict[str, int]:
    """instance_id_map.txt ("name id" per line) as {name: id}."""
    path = Path(root) / INSTANCE_MAP_FILE
    if not path.is_file():
        raise _error(str(path), "instance map not found")
    ids: dict[str, int] = {}
    for line_number, line in enumerate(read_text(path).splitlines(), start=1):
        if not line.strip():
            continue
        parts = line.split()
        if len(parts) != 2 or not parts[1].isdigit():
            raise _error(INSTANCE_MAP_FILE, f"expected 'name id', got {line.strip()!r}", field=f"line {line_number}")
        name, instance_id = parts[0], int(parts[1])
        if name in ids or instance_id in ids.values():
            raise _error(INSTANCE_MAP_FILE, f"duplicate name or id in {line.strip()!r}", field=f"line {line_number}")
        ids[name] = instance_id
    if sorted(ids.values()) != list(range(len(ids))):
        raise _error(INSTANCE_MAP_FILE, f"ids must be 0..{len(ids) - 1} without gaps")
    return ids


@dataclasses.dataclass
class _Scan:
    """One scan read and checked, with view indices local to the scan."""
    image_names: list[str]
    next: np.ndarray        # int32 [n, 6], local indices
    boxes: np.ndarray       # float32 [n, K, 4]
    visible: np.ndarray     # bool [n, K]
    difficulty: np.ndarray  # int8 [n, K]
    image_size: tuple[int, int]
    position: np.ndarray    # float32 [n, 3] mm
    direction: np.ndarray   # float32 [n, 3]
    cluster: np.ndarray     # int32 [n], ids of the .mat


def read_avd(root: str | os.PathLike, scans: list[str] | None = None) -> ViewGraph:
    """Read scans (default: every scan folder of root, sorted) into one ViewGraph.

    Views are numbered over the scans in the given order, within a scan by image name (= image index).
    Moves come from annotations.json (what every public loader steps on); poses and grid points from
    image_structs.mat. Cluster ids are offset per scan so that a grid point id is unique over all scans.
    Raises AVDFormatError (one line) on anything malformed; never writes.
    """
    root = Path(root)
    if not root.is_dir():
        raise _error(str(root), "AVD root folder not found")
    instance_ids = read_instance_map(root)
    if scans is None:
        scans = sorted(p.name for p in root.iterdir() if p.is_dir() and SCAN_NAME.match(p.name))
    if not scans:
        raise _error(str(root), "no scans given, or no scan folders (<Home|Office>_NNN_N) in the AVD root")
    duplicates = sorted({scan for scan in scans if scans.count(scan) > 1})
    if duplicates:
        raise _error(duplicates[0], "scan listed twice")
    parsed = [_read_scan(root, scan, instance_ids) for scan in scans]

    sizes = {scan.image_size for scan in parsed}
    if len(sizes) > 1:
        raise _error(str(root), f"scans have different image sizes {sorted(sizes)}")

    offsets = np.cumsum([0] + [len(scan.image_names) for scan in parsed])
    cluster_offset = 0
    next_tables, clusters = [], []
    for scan, offset in zip(parsed, offsets):
        next_tables.append(np.where(scan.next >= 0, scan.next + offset, -1))
        clusters.append(np.where(scan.cluster >= 0, scan.cluster + cluster_offset, -1))
        cluster_offset += int(scan.cluster.max(initial=-1)) + 1

    graph = ViewGraph(
        next=np.concatenate(next_tables).astype(np.int32),
        boxes=np.concatenate([s.boxes for s in parsed]),
        visible=np.concatenate([s.visible for s in parsed]),
        difficulty=np.concatenate([s.difficulty for s in parsed]),
        image_size=parsed[0].image_size,
        scan_of_view=np.repeat(np.arange(len(parsed), dtype=np.int32), np.diff(offsets)),
        scan_names=tuple(scans),
        image_names=tuple(name for s in parsed for name in s.image_names),
        instance_names=tuple(sorted(instance_ids, key=instance_ids.get)),
        position=np.concatenate([s.position for s in parsed]),
        direction=np.concatenate([s.direction for s in parsed]),
        cluster=np.concatenate(clusters).astype(np.int32),
    )
    graph.validate(str(root))
    return graph


def _rgb_file_name(name: str) -> str:
    """Image names appear with and without '.jpg' (the .mat); use the RGB file name everywhere."""
    return name if name.endswith(".jpg") else name + ".jpg"


def _read_scan(root: Path, scan: str, instance_ids: dict[str, int]) -> _Scan:
    scan_dir = root / scan
    if not scan_dir.is_dir():
        raise _error(scan, f"scan folder not found in {root}")
    annotations = _read_annotations(scan_dir, scan)
    image_names = sorted(annotations)
    _check_image_folders(scan_dir, scan)
    image_size = _read_image_size(scan_dir, scan, image_names)
    next_table = _read_moves(scan, annotations, image_names)
    boxes, visible, difficulty = _read_boxes(scan, annotations, image_names, instance_ids, image_size)
    position, direction, cluster = _read_image_structs(scan_dir, scan, image_names)
    _check_present_instances(scan_dir, scan, instance_ids)
    return _Scan(image_names, next_table, boxes, visible, difficulty, image_size, position, direction, cluster)


def _read_annotations(scan_dir: Path, scan: str) -> dict:
    where = f"{scan}/{ANNOTATIONS_FILE}"
    path = scan_dir / ANNOTATIONS_FILE
    if not path.is_file():
        raise _error(where, "file not found")
    try:
        annotations = json.loads(read_text(path))
    except json.JSONDecodeError as e:
        raise _error(where, f"malformed JSON (line {e.lineno}, column {e.colno}: {e.msg})") from None
    if not isinstance(annotations, dict):
        raise _error(where, f"expected an object keyed by image name, got {type(annotations).__name__}")
    if not annotations:
        raise _error(where, "empty scan (no images)")
    for name, entry in annotations.items():
        if not RGB_NAME.match(name):
            raise _error(where, "not an AVD RGB image name (15 digits ending in 01, .jpg)", image=name)
        if not isinstance(entry, dict):
            raise _error(where, f"expected an object, got {type(entry).__name__}", image=name)
    return annotations


def _check_image_folders(scan_dir: Path, scan: str) -> None:
    """The RGB and depth folders exist; their files are checked by precompute's integrity pass
    (precompute/integrity.py), which lists every missing or damaged one at once."""
    for folder in (RGB_DIR, DEPTH_DIR):
        if not (scan_dir / folder).is_dir():
            raise _error(f"{scan}/{folder}", "folder not found")


def _read_image_size(scan_dir: Path, scan: str, image_names: list[str]) -> tuple[int, int]:
    """(W, H) of the scan: that of its first view whose RGB and 16-bit depth images read and agree in size
    (decoding all would dominate reading; the integrity pass checks every image against it)."""
    for name in image_names:
        rgb = cv2.imread(str(scan_dir / RGB_DIR / name), cv2.IMREAD_COLOR)
        depth = cv2.imread(str(scan_dir / DEPTH_DIR / depth_name(name)), cv2.IMREAD_UNCHANGED)
        if rgb is not None and depth is not None and depth.dtype == np.uint16 and depth.shape == rgb.shape[:2]:
            return int(rgb.shape[1]), int(rgb.shape[0])
    raise _error(scan, f"no view has a readable RGB image ({RGB_DIR}) and a readable 16-bit single-channel depth "
                       f"PNG ({DEPTH_DIR}) of the same size")


def _read_moves(scan: str, annotations: dict, image_names: list[str]) -> np.ndarray:
    where = f"{scan}/{ANNOTATIONS_FILE}"
    index = {name: i for i, name in enumerate(image_names)}
    next_table = np.full((len(image_names), NUM_MOVES), -1, np.int32)
    for i, name in enumerate(image_names):
        for move_index, move in enumerate(MOVES):
            if move not in annotations[name]:
                raise _error(where, "move missing (\"\" marks an impossible move)", image=name, field=move)
            target = annotations[name][move]
            if not isinstance(target, str):
                raise _error(where, f"expected an image name or \"\", got {target!r}", image=name, field=move)
            if target == "":  # impossible move
                continue
            target = _rgb_file_name(target)
            if target not in index:
                raise _error(where, f"points to {target}, which is not an image of this scan",
                             image=name, field=move)
            next_table[i, move_index] = index[target]
    return next_table


def _read_boxes(scan: str, annotations: dict, image_names: list[str], instance_ids: dict[str, int],
                image_size: tuple[int, int]) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    where = f"{scan}/{ANNOTATIONS_FILE}"
    width, height = image_size
    num_instances = len(instance_ids)
    boxes = np.zeros((len(image_names), num_instances, 4), np.float32)
    visible = np.zeros((len(image_names), num_instances), bool)
    difficulty = np.zeros((len(image_names), num_instances), np.int8)
    for i, name in enumerate(image_names):
        box_list = annotations[name].get("bounding_boxes")
        if not isinstance(box_list, list):
            raise _error(where, f"expected a list of boxes, got {box_list!r}", image=name, field="bounding_boxes")
        for b, box in enumerate(box_list):
            field = f"bounding_boxes[{b}]"
            if not (isinstance(box, list) and len(box) == 6
                    and all(isinstance(v, int) and not isinstance(v, bool) for v in box)):
                raise _error(where, f"expected 6 integers [xmin, ymin, xmax, ymax, instance_id, difficulty], got {box!r}",
                             image=name, field=field)
            xmin, ymin, xmax, ymax, instance_id, box_difficulty = box
            if instance_id not in range(1, num_instances):
                raise _error(where, f"unknown instance id {instance_id} (not an object of {INSTANCE_MAP_FILE})",
                             image=name, field=field)
            if box_difficulty not in range(1, len(DIFFICULTY_THRESHOLDS) + 2):
                raise _error(where, f"difficulty {box_difficulty} not in 1..5", image=name, field=field)
            if xmin >= xmax:
                raise _error(where, f"xmin {xmin} >= xmax {xmax}", image=name, field=field)
            if ymin >= ymax:
                raise _error(where, f"ymin {ymin} >= ymax {ymax}", image=name, field=field)
            if xmin < 0 or ymin < 0 or xmax > width or ymax > height:
                raise _error(where, f"box ({xmin}, {ymin}, {xmax}, {ymax}) outside the {width}x{height} image",
                             image=name, field=field)
            if visible[i, instance_id]:
                raise _error(where, f"a second box of instance {instance_id}", image=name, field=field)
            boxes[i, instance_id] = (xmin, ymin, xmax, ymax)
            visible[i, instance_id] = True
            difficulty[i, instance_id] = box_difficulty
    return boxes, visible, difficulty


def _mat_string(value) -> str:
    """A MATLAB string as loadmat returns it: nested 1-element arrays, empty where there is none."""
    while isinstance(value, np.ndarray):
        if value.size == 0:
            return ""
        value = value.flat[0]
    return value.decode() if isinstance(value, bytes) else str(value)


def _read_image_structs(scan_dir: Path, scan: str, image_names: list[str]
                        ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Camera centre (mm) and optical axis where the reconstruction has the image (R non-empty), grid points."""
    where = f"{scan}/{IMAGE_STRUCTS_FILE}"
    path = scan_dir / IMAGE_STRUCTS_FILE
    if not path.is_file():
        raise _error(where, "file not found")
    try:
        mat = scipy.io.loadmat(str(path))
        structs, scale = mat["image_structs"][0], float(mat["scale"][0][0])
    except Exception as e:  # not a .mat, truncated, or without the two variables
        raise _error(where, f"unreadable ({type(e).__name__}: {e})") from None
    if not np.isfinite(scale) or scale <= 0:
        raise _error(where, f"scale {scale} is not a positive number", field="scale")
    missing = [f for f in ("image_name", "R", "world_pos", "direction", "cluster_id") if f not in (structs.dtype.names or ())]
    if missing:
        raise _error(where, "image_structs lacks this field", field=missing[0])

    index = {name: i for i, name in enumerate(image_names)}
    position = np.full((len(image_names), 3), np.nan, np.float32)
    direction = np.full((len(image_names), 3), np.nan, np.float32)
    cluster = np.full(len(image_names), -1, np.int32)
    seen = set()
    for s in structs:
        name = _rgb_file_name(_mat_string(s["image_name"]))
        if name not in index:
            raise _error(where, f"not in {ANNOTATIONS_FILE}", image=name, field="image_name")
        if name in seen:
            raise _error(where, "listed twice", image=name, field="image_name")
        seen.add(name)
        i = index[name]
        if np.asarray(s["R"]).size == 9:  # empty R: the reconstruction missed this image
            for field in ("R", "world_pos", "direction"):
                value = np.asarray(s[field])
                if value.size != (9 if field == "R" else 3) or not np.issubdtype(value.dtype, np.number):
                    raise _error(where, f"expected {9 if field == 'R' else 3} numbers, got {value.size}",
                                 image=name, field=field)
                if not np.isfinite(value).all():
                    raise _error(where, "NaN or inf", image=name, field=field)
            position[i] = np.asarray(s["world_pos"], np.float64).reshape(3) * scale
            direction[i] = np.asarray(s["direction"], np.float64).reshape(3)
        cluster_id = np.asarray(s["cluster_id"])
        if cluster_id.size == 1:
            cluster[i] = int(cluster_id.item())
    unlisted = [name for name in image_names if name not in seen]
    if unlisted:
        raise _error(where, f"in {ANNOTATIONS_FILE} but not in image_structs", image=unlisted[0], field="image_name")
    return position, direction, cluster


def _check_present_instances(scan_dir: Path, scan: str, instance_ids: dict[str, int]) -> None:
    where = f"{scan}/{PRESENT_INSTANCES_FILE}"
    path = scan_dir / PRESENT_INSTANCES_FILE
    if not path.is_file():
        raise _error(where, "file not found")
    for name in read_text(path).split():
        if name not in instance_ids:
            raise _error(where, f"unknown instance name {name!r} (not in {INSTANCE_MAP_FILE})")
