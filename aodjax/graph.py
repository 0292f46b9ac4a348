"""ViewGraph: every view of a list of AVD scans as arrays, and its one-file bundle.

A ViewGraph is the output of the AVD reader (precompute/avd_io.py) and the input of everything in
aodjax/. Views are numbered 0..N-1 over all scans together; instances by their AVD instance id
(column k of the per-instance arrays is instance id k; column 0, the background, is never visible).
"""

from __future__ import annotations

import dataclasses
import os
from pathlib import Path

import numpy as np

from aodjax.actions import NUM_MOVES
from aodjax.atomic import save_npz_atomic

GRAPH_FORMAT_VERSION = 1


class BundleError(ValueError):
    """A bundle on disk that cannot be used (missing, truncated, another format version)."""


@dataclasses.dataclass(frozen=True)
class ViewGraph:
    next: np.ndarray            # int32 [N, 6]: view reached by each move (aodjax.actions order), -1 = impossible
    boxes: np.ndarray           # float32 [N, K, 4]: (xmin, ymin, xmax, ymax) in pixels of the stored images
    visible: np.ndarray         # bool [N, K]: the instance has a labelled box in the view
    difficulty: np.ndarray      # int8 [N, K]: AVD difficulty 1..5 where visible, 0 elsewhere
    image_size: tuple[int, int]  # (width, height) in pixels, the same for all views
    scan_of_view: np.ndarray    # int32 [N]: index into scan_names
    scan_names: tuple[str, ...]  # e.g. ("Home_001_1", ...)
    image_names: tuple[str, ...]  # RGB file name of each view, e.g. "000110000010101.jpg"
    instance_names: tuple[str, ...]  # [K]: name of instance id k ("background" at 0)
    position: np.ndarray        # float32 [N, 3]: camera centre in millimetres (world_pos * scale), NaN if unknown
    direction: np.ndarray       # float32 [N, 3]: optical axis, NaN if unknown
    cluster: np.ndarray         # int32 [N]: grid point id (views reachable by rotation only), -1 if unknown

    @property
    def num_views(self) -> int:
        return int(self.next.shape[0])

    @property
    def num_instances(self) -> int:
        return int(self.visible.shape[1])

    def views_of_scan(self, scan: str) -> np.ndarray:
        return np.flatnonzero(self.scan_of_view == self.scan_names.index(scan))

    def labelled(self, max_difficulty: int = 4) -> np.ndarray:
        """bool [N, K]: boxes the published experiments use (difficulty <= 4, i.e. at least 50x30 at 1920x1080)."""
        return self.visible & (self.difficulty <= max_difficulty)

    def normalised_boxes(self) -> np.ndarray:
        """float32 [N, K, 4]: (cx / W, cy / H, w / W, h / H), zeros where not visible."""
        w, h = self.image_size
        x0, y0, x1, y1 = np.moveaxis(self.boxes, -1, 0)
        out = np.stack([(x0 + x1) / 2 / w, (y0 + y1) / 2 / h, (x1 - x0) / w, (y1 - y0) / h], -1)
        return np.where(self.visible[..., None], out, 0).astype(np.float32)

    def validate(self, where: str = "ViewGraph") -> None:
        n = self.num_views
        k = len(self.instance_names)
        checks = [
            (self.next.shape == (n, NUM_MOVES) and self.next.dtype == np.int32, "next must be int32 [N, 6]"),
            (bool(((self.next >= -1) & (self.next < n)).all()), "next holds a view index out of range"),
            (self.boxes.shape == (n, k, 4), "boxes must be [N, K, 4]"),
            (self.visible.shape == (n, k) and self.difficulty.shape == (n, k), "visible/difficulty must be [N, K]"),
            (self.scan_of_view.shape == (n,) and len(self.image_names) == n, "one scan and image name per view"),
            (self.position.shape == (n, 3) and self.direction.shape == (n, 3), "position/direction must be [N, 3]"),
            (self.cluster.shape == (n,), "cluster must be [N]"),
        ]
        for ok, message in checks:
            if not ok:
                raise BundleError(f"{where}: {message}")

    # ---------------------------------------------------------------- bundle
    def save(self, path: str | os.PathLike) -> None:
        """Write the graph as one .npz, atomically."""
        path = Path(path)
        arrays = {f.name: getattr(self, f.name) for f in dataclasses.fields(self)}
        arrays["image_size"] = np.asarray(self.image_size, np.int32)
        for name in ("scan_names", "image_names", "instance_names"):
            arrays[name] = np.asarray(arrays[name], dtype=np.str_)
        arrays["format_version"] = np.asarray(GRAPH_FORMAT_VERSION)
        save_npz_atomic(path, **arrays)

    @classmethod
    def load(cls, path: str | os.PathLike) -> "ViewGraph":
        path = Path(path)
        if not path.is_file():
            raise BundleError(f"{path}: no view graph bundle here (run `make precompute`)")
        try:
            with np.load(path, allow_pickle=False) as z:
                data = {name: z[name] for name in z.files}
        except Exception as e:  # truncated zip, not an npz
            raise BundleError(f"{path}: unreadable view graph bundle ({type(e).__name__}: {e})") from None
        version = int(data.pop("format_version", -1))
        if version != GRAPH_FORMAT_VERSION:
            raise BundleError(f"{path}: view graph format version {version}, this aodjax reads "
                              f"{GRAPH_FORMAT_VERSION}; rerun `make precompute`")
        missing = [f.name for f in dataclasses.fields(cls) if f.name not in data]
        if missing:
            raise BundleError(f"{path}: view graph bundle lacks field '{missing[0]}'")
        data["image_size"] = tuple(int(v) for v in data["image_size"])
        for name in ("scan_names", "image_names", "instance_names"):
            data[name] = tuple(str(s) for s in data[name])
        graph = cls(**data)
        graph.validate(str(path))
        return graph
