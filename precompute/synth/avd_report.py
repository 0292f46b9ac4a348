"""How good a synthetic AVD render is: the dataset-level numbers of render_report.json (per-instance view
counts, GMES end states read back through the AVD reader) and a contact sheet of annotated views."""

from __future__ import annotations

import json
from pathlib import Path

import cv2
import numpy as np

from aodjax.atomic import write_bytes_atomic
from precompute import avd_io


def summarise(info: dict, scans: list[str]) -> dict:
    """Dataset-level quality numbers from the per-scan statistics of render_info.json."""
    per_scan = {s: info["scans"][s] for s in scans if s in info.get("scans", {})}
    instances: dict[str, dict] = {}
    for scan in per_scan.values():
        for name, counts in scan["instances"].items():
            total = instances.setdefault(name, {"scans": 0, "views": 0, "labelled": 0, "small": 0,
                                                "truncated": 0, "occluded": 0})
            total["scans"] += 1
            for key in ("views", "labelled", "small", "truncated", "occluded"):
                total[key] += counts[key]
    return {"scans": len(per_scan), "views": sum(s["views"] for s in per_scan.values()),
            "points_per_scan": {s: v["points"] for s, v in per_scan.items()},
            "present_per_scan": {s: v["present"] for s, v in per_scan.items()},
            "forward_box_grows": {s: v["forward_box_grows"] for s, v in per_scan.items()},
            "instances": dict(sorted(instances.items()))}


def gmes_end_states(root: Path, scans: list[str]) -> dict:
    """Read the scans back with the AVD reader (warnings are errors) and run GMES: per scan, the fraction
    of (start view, target) pairs with a labelled target whose end state differs from the start."""
    import warnings

    from aodjax.gmes import NOT_LABELLED, OK, exclusion_counts, graph_gmes  # jax: only when asked

    with warnings.catch_warnings():
        warnings.simplefilter("error")
        graph = avd_io.read_avd(root, scans)
    result = graph_gmes(graph)
    status = np.asarray(result.status)
    starts = status != NOT_LABELLED
    per_scan = {}
    for index, scan in enumerate(graph.scan_names):
        in_scan = starts & (graph.scan_of_view == index)[:, None]
        per_scan[scan] = round(float((status[in_scan] == OK).mean()), 3) if in_scan.any() else 0.0
    return {"fraction_with_end_state": round(float((status[starts] == OK).mean()), 3), "starts": int(starts.sum()),
            "per_scan": per_scan, "counts": exclusion_counts(result)}


def write_contact_sheet(root: Path, scans: list[str], objects_root: Path, path: Path, columns: int = 6) -> None:
    """A grid of sample views with their boxes: per scan its busiest view and a view half-way through,
    then a row of object images."""
    tiles = []
    for scan in scans:
        annotations_path = root / scan / avd_io.ANNOTATIONS_FILE
        if not annotations_path.is_file():
            continue
        annotations = json.loads(annotations_path.read_text())
        names = sorted(annotations)
        busiest = max(names, key=lambda n: len(annotations[n]["bounding_boxes"]))
        for name in (busiest, names[len(names) // 2]):
            image = cv2.imread(str(root / scan / avd_io.RGB_DIR / name))
            tiles.append(_draw(image, [b[:5] for b in annotations[name]["bounding_boxes"]], f"{scan} {name[5:11]}"))
    objects_file = objects_root / "annotations.json"
    if objects_file.is_file():
        objects = json.loads(objects_file.read_text())
        for name in sorted(objects)[::max(1, len(objects) // columns)][:columns]:
            image = cv2.imread(str(objects_root / name))
            tiles.append(_draw(image, [objects[name]["box"] + [objects[name]["instance_id"]]], name.split("/")[0]))
    if not tiles:
        return
    h, w = tiles[0].shape[:2]
    tiles = [cv2.resize(t, (w, h)) for t in tiles]
    tiles += [np.zeros_like(tiles[0])] * (-len(tiles) % columns)
    rows = [np.hstack(tiles[i:i + columns]) for i in range(0, len(tiles), columns)]
    write_bytes_atomic(path, cv2.imencode(".png", np.vstack(rows))[1].tobytes())


def _draw(image: np.ndarray, boxes, caption: str) -> np.ndarray:
    image = image.copy()
    for x0, y0, x1, y1, instance_id in boxes:
        cv2.rectangle(image, (x0, y0), (x1 - 1, y1 - 1), (0, 255, 0), 1)
        cv2.putText(image, str(instance_id), (x0, max(y0 - 2, 8)), cv2.FONT_HERSHEY_SIMPLEX, 0.3, (0, 255, 255), 1)
    cv2.putText(image, caption, (3, image.shape[0] - 4), cv2.FONT_HERSHEY_SIMPLEX, 0.35, (255, 255, 255), 1)
    return image
