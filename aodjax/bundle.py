"""Read an AVD array bundle (docs/interfaces.md), written by precompute/pipeline.py.

    bundle = load_avd_bundle("data/bundles/synthetic-avd")
    bundle.graph                 # ViewGraph
    bundle.features["rgb"]       # float16 [N, D] (also "depth")
    bundle.spatial               # float16 [N, h, w, 128], memory-mapped (None if not precomputed)
    bundle.scores                # float32 [N, K]
    bundle.target_position       # float32 [N, K, 3] mm in the camera frame (None in a bundle made before it)
    bundle.require_target_position()   # the same, or BundleError: rerun precompute
    bundle.meta                  # meta.json: backbone, weights, image size, detector accuracy, ...

A bundle is complete only once meta.json exists (the pipeline writes it last); its format version and
the byte size of every file it lists are checked, and sha256 checksums too with verify_checksums=True.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import os
from pathlib import Path

import numpy as np

from aodjax.graph import BundleError, ViewGraph
from aodjax.textfile import read_text

BUNDLE_FORMAT = "aodjax-avd-bundle"
BUNDLE_FORMAT_VERSION = 1
META_FILE = "meta.json"
GRAPH_FILE = "graph.npz"
SCORES_FILE = "scores.npy"
DETECTOR_PROBABILITIES_FILE = "detector_probabilities.npy"   # [M, K]: every visible crop, np.argwhere(visible) order
SPATIAL_FILE = "spatial_rgb_resnet18.npy"
TARGET_POSITION_FILE = "target_position.npy"
MODALITIES = ("rgb", "depth")


def features_file(modality: str, backbone: str) -> str:
    return f"features_{modality}_{backbone}.npy"


def file_record(path: Path) -> dict:
    """What meta.json says of each file: size, sha256, and shape/dtype for arrays."""
    digest = hashlib.sha256()
    with open(path, "rb") as f:
        for block in iter(lambda: f.read(1 << 22), b""):
            digest.update(block)
    record = {"bytes": path.stat().st_size, "sha256": digest.hexdigest()}
    if path.suffix == ".npy":
        array = np.load(path, mmap_mode="r")
        record.update(shape=list(array.shape), dtype=str(array.dtype))
    return record


@dataclasses.dataclass(frozen=True)
class AVDBundle:
    path: Path
    graph: ViewGraph
    features: dict[str, np.ndarray]   # modality -> float16 [N, D]
    spatial: np.ndarray | None        # float16 [N, h, w, 128], memory-mapped
    scores: np.ndarray                # float32 [N, K]
    meta: dict
    target_position: np.ndarray | None = None   # float32 [N, K, 3]: (X, Y, Z) mm, zeros = none

    def require_target_position(self) -> np.ndarray:
        """The oracle state's positions, or a one-line BundleError for a bundle precomputed without them."""
        if self.target_position is None:
            raise BundleError(f"{self.path}: no {TARGET_POSITION_FILE} (the oracle state's target positions); "
                              f"this bundle predates it: rerun `make precompute`")
        return self.target_position

    @property
    def backbone(self) -> str:
        return self.meta["backbone"]["name"]

    @property
    def weights(self) -> str:
        return self.meta["backbone"]["weights"]


def _read_meta(path: Path) -> dict:
    meta_path = path / META_FILE
    if not path.is_dir():
        raise BundleError(f"{path}: no bundle here (run `make precompute`)")
    if not meta_path.is_file():
        raise BundleError(f"{path}: incomplete bundle (no {META_FILE}: precompute did not finish); "
                          f"rerun `make precompute`")
    try:
        meta = json.loads(read_text(meta_path))
    except (OSError, ValueError) as e:  # unreadable, not UTF-8, not JSON
        raise BundleError(f"{meta_path}: unreadable ({type(e).__name__}: {e})") from None
    if not isinstance(meta, dict) or meta.get("format") != BUNDLE_FORMAT:
        raise BundleError(f"{meta_path}: not an aodjax AVD bundle (format {meta.get('format') if isinstance(meta, dict) else None!r})")
    if meta.get("format_version") != BUNDLE_FORMAT_VERSION:
        raise BundleError(f"{path}: bundle format version {meta.get('format_version')}, this aodjax reads "
                          f"{BUNDLE_FORMAT_VERSION}; rerun `make precompute`")
    return meta


def _check_files(path: Path, meta: dict, verify_checksums: bool) -> None:
    for name, record in meta.get("files", {}).items():
        file = path / name
        if not file.is_file():
            raise BundleError(f"{file}: listed in {META_FILE} but missing")
        if os.path.getsize(file) != record["bytes"]:
            raise BundleError(f"{file}: {os.path.getsize(file)} bytes, {META_FILE} says {record['bytes']} "
                              f"(truncated or overwritten); rerun `make precompute`")
        if verify_checksums and file_record(file)["sha256"] != record["sha256"]:
            raise BundleError(f"{file}: sha256 differs from {META_FILE}; rerun `make precompute`")


def _array(path: Path, name: str, rows: int, mmap: bool) -> np.ndarray:
    try:
        array = np.load(path / name, mmap_mode="r" if mmap else None, allow_pickle=False)
    except Exception as e:  # truncated header, not an .npy
        raise BundleError(f"{path / name}: unreadable array ({type(e).__name__}: {e})") from None
    if array.shape[0] != rows:
        raise BundleError(f"{path / name}: {array.shape[0]} rows, the view graph has {rows} views")
    return array


def load_avd_bundle(path: str | os.PathLike, verify_checksums: bool = False) -> AVDBundle:
    """Load a complete bundle; BundleError (one line) on a missing, incomplete, foreign or damaged one."""
    path = Path(path)
    meta = _read_meta(path)
    _check_files(path, meta, verify_checksums)
    graph = ViewGraph.load(path / GRAPH_FILE)
    n = graph.num_views
    features = {}
    for modality, name in meta["features"].items():
        features[modality] = _array(path, name, n, mmap=False)
        if not np.isfinite(features[modality]).all():
            row = int(np.flatnonzero(~np.isfinite(features[modality]).all(axis=1))[0])
            raise BundleError(f"{path / name}: NaN or inf in the features of view {row} "
                              f"({graph.image_names[row]}); rerun `make precompute`")
    spatial = _array(path, meta["spatial"], n, mmap=True) if meta.get("spatial") else None
    scores = _array(path, SCORES_FILE, n, mmap=False)
    if scores.shape != (n, graph.num_instances):
        raise BundleError(f"{path / SCORES_FILE}: shape {scores.shape}, expected {(n, graph.num_instances)}")
    target_position = None
    if meta.get("target_position"):
        target_position = _array(path, meta["target_position"]["file"], n, mmap=False)
        if target_position.shape != (n, graph.num_instances, 3):
            raise BundleError(f"{path / meta['target_position']['file']}: shape {target_position.shape}, expected "
                              f"{(n, graph.num_instances, 3)}")
    return AVDBundle(path, graph, features, spatial, scores, meta, target_position)
