"""Per-view CNN features of an AVD root: global vectors (RGB, depth), the ResNet-18 spatial map, and the
embeddings of every visible instance's box crop (the detector's input).

Inputs of the backbone (both squashed to `image_size` x `image_size`, as TAM feeds 224x224 views):
- RGB: the stored image resized with INTER_AREA (anti-aliased), values / 255.
- depth: millimetres / DEPTH_RANGE_MM clipped to [0, 1] (10 m, the far end of the sensor; 0 = missing
  stays 0), resized with INTER_AREA, replicated to 3 channels. The backbone then applies the ImageNet
  normalisation to it like to RGB.
- crops: the box of each visible instance grown by CROP_CONTEXT on every side (clipped to the image),
  squashed to `crop_size` x `crop_size`; the same rule cuts the detector's object images.

Views are processed in chunks of `chunk_views`. Each finished chunk is saved under
`<out_dir>/.partial-features/<fingerprint>/` (written to a temporary name and renamed), so a killed run
continues where it stopped; chunk boundaries, batch size and padding never change between runs, so the
resumed output is bit-identical. `assemble` then writes the final float16 .npy files (again via
temporary names). The fingerprint covers everything that changes the numbers (backbone, weights, sizes,
the views and boxes), so a changed setting never reuses stale chunks.
"""

from __future__ import annotations

import contextlib
import dataclasses
import hashlib
import json
import shutil
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import cv2
import jax
import numpy as np
from tqdm import tqdm

from aodjax.atomic import atomic_memmap, save_npz_atomic
from aodjax.graph import ViewGraph
from precompute.avd_io import DEPTH_DIR, RGB_DIR, depth_name
from precompute.backbones import Backbone

DEPTH_RANGE_MM = 10_000.0
CROP_CONTEXT = 0.1
PARTIAL_DIR = ".partial-features"
_JPEG_END = b"\xff\xd9"
_PNG_END = b"IEND\xaeB`\x82"


class ImageError(ValueError):
    """An image file that cannot be used: missing, truncated, corrupt, or of the wrong size or type."""


class FeatureError(ValueError):
    """Features that cannot be used: NaN or inf (also beyond float16), or the same for every view."""


@dataclasses.dataclass(frozen=True)
class FeatureConfig:
    image_size: int = 112      # side of the square backbone input of each view
    crop_size: int = 64        # side of the square box crops fed to the detector's backbone
    batch_size: int = 32       # images per forward pass (padded to it, so every pass has one shape)
    chunk_views: int = 256     # views per resumable chunk
    spatial: bool = True       # also the ResNet-18 conv1..layer2 map of each RGB view
    workers: int = 2           # decoding threads (OpenCV releases the GIL)


# ------------------------------------------------------------------------------------------ images
def read_image_file(path: Path, kind: str) -> np.ndarray:
    """Decode a JPEG (RGB uint8 [H, W, 3]) or a 16-bit depth PNG (uint16 [H, W]); one-line errors.

    OpenCV decodes a truncated JPEG without complaint (grey bottom rows), so the end marker is checked."""
    if not path.is_file():
        raise ImageError(f"{path}: missing {kind} file")
    data = path.read_bytes()
    if kind == "rgb":
        image = cv2.imdecode(np.frombuffer(data, np.uint8), cv2.IMREAD_COLOR) if data.endswith(_JPEG_END) else None
        if image is None:
            raise ImageError(f"{path}: truncated or corrupt JPEG")
        return cv2.cvtColor(image, cv2.COLOR_BGR2RGB)
    image = cv2.imdecode(np.frombuffer(data, np.uint8), cv2.IMREAD_UNCHANGED) if data.endswith(_PNG_END) else None
    if image is None:
        raise ImageError(f"{path}: truncated or corrupt PNG")
    if image.dtype != np.uint16 or image.ndim != 2:
        raise ImageError(f"{path}: depth must be a 16-bit single-channel PNG, got {image.dtype} {image.shape}")
    return image


def crop_box(image: np.ndarray, box, size: int) -> np.ndarray:
    """The box (xmin, ymin, xmax, ymax) grown by CROP_CONTEXT per side, clipped, squashed to size x size."""
    h, w = image.shape[:2]
    x0, y0, x1, y1 = (float(v) for v in box)
    mx, my = CROP_CONTEXT * (x1 - x0), CROP_CONTEXT * (y1 - y0)
    x0, y0 = max(0, int(np.floor(x0 - mx))), max(0, int(np.floor(y0 - my)))
    x1, y1 = min(w, int(np.ceil(x1 + mx))), min(h, int(np.ceil(y1 + my)))
    crop = image[y0:max(y1, y0 + 1), x0:max(x1, x0 + 1)]
    upscaling = crop.shape[0] < size or crop.shape[1] < size
    return cv2.resize(crop, (size, size), interpolation=cv2.INTER_LINEAR if upscaling else cv2.INTER_AREA)


def normalised_depth(depth_mm: np.ndarray) -> np.ndarray:
    return np.clip(depth_mm.astype(np.float32) / DEPTH_RANGE_MM, 0.0, 1.0)


@dataclasses.dataclass
class ViewInputs:
    rgb: np.ndarray     # float32 [S, S, 3] in [0, 1]
    depth: np.ndarray   # float32 [S, S, 3] in [0, 1]
    crops: np.ndarray   # float32 [k, C, C, 3] in [0, 1], visible instances in id order


def read_view_image(root: Path, graph: ViewGraph, view: int, kind: str) -> np.ndarray:
    """The RGB ("rgb") or depth ("depth") image of a view (read_image_file), of the scan's image size."""
    scan, name = graph.scan_names[graph.scan_of_view[view]], graph.image_names[view]
    path = root / scan / RGB_DIR / name if kind == "rgb" else root / scan / DEPTH_DIR / depth_name(name)
    image = read_image_file(path, kind)
    if (image.shape[1], image.shape[0]) != tuple(graph.image_size):
        raise ImageError(f"{path}: size {image.shape[1]}x{image.shape[0]}, the scan's images are "
                         f"{graph.image_size[0]}x{graph.image_size[1]}")
    return image


def load_view(root: Path, graph: ViewGraph, view: int, config: FeatureConfig) -> ViewInputs:
    rgb, depth = read_view_image(root, graph, view, "rgb"), read_view_image(root, graph, view, "depth")
    size = (config.image_size, config.image_size)
    rgb_small = cv2.resize(rgb, size, interpolation=cv2.INTER_AREA).astype(np.float32) / 255.0
    depth_small = cv2.resize(normalised_depth(depth), size, interpolation=cv2.INTER_AREA)
    instances = np.flatnonzero(graph.visible[view])
    crops = np.stack([crop_box(rgb, graph.boxes[view, k], config.crop_size) for k in instances]
                     ) if instances.size else np.zeros((0, config.crop_size, config.crop_size, 3), np.uint8)
    return ViewInputs(rgb_small, np.repeat(depth_small[..., None], 3, axis=-1),
                      crops.astype(np.float32) / 255.0)


# ---------------------------------------------------------------------------------------- batching
def embed_in_batches(backbone: Backbone, images: np.ndarray, batch_size: int,
                     outputs: tuple[str, ...] = ("embed",)) -> tuple[np.ndarray, ...]:
    """Every output of `backbone` over `images`, in passes of exactly batch_size (the last one zero-padded)."""
    results = [[] for _ in outputs]
    for start in range(0, len(images), batch_size):
        batch = images[start:start + batch_size]
        padded = np.concatenate([batch, np.zeros((batch_size - len(batch), *batch.shape[1:]), batch.dtype)])
        for out, value in zip(results, backbone.outputs(padded, outputs)):
            out.append(value[:len(batch)])
    return tuple(np.concatenate(r) for r in results)


@dataclasses.dataclass
class Extractor:
    """The backbones of one run: `backbone` for the global vectors and crops, `spatial_backbone`
    (ResNet-18; the same object when backbone is ResNet-18, so one pass gives both) for the map."""
    backbone: Backbone
    spatial_backbone: Backbone | None
    config: FeatureConfig

    def fingerprint(self, graph: ViewGraph) -> str:
        settings = {**dataclasses.asdict(self.config), "backbone": self.backbone.name}
        del settings["workers"]  # decoding threads do not change a number
        digest = hashlib.sha256(json.dumps(settings, sort_keys=True).encode())
        for backbone in (self.backbone, self.spatial_backbone):  # the weights themselves, not their file name
            for leaf in jax.tree.leaves(jax.device_get(backbone.variables) if backbone else []):
                digest.update(np.ascontiguousarray(leaf).tobytes())
        digest.update("\n".join(f"{s}/{n}" for s, n in zip(graph.scan_of_view, graph.image_names)).encode())
        digest.update(np.ascontiguousarray(graph.boxes[graph.visible]).tobytes())
        return digest.hexdigest()[:16]

    def chunk_arrays(self, inputs: list[ViewInputs]) -> dict[str, np.ndarray]:
        batch = self.config.batch_size
        rgb = np.stack([v.rgb for v in inputs])
        shared_pass = self.spatial_backbone is self.backbone
        if shared_pass:
            rgb_features, spatial = embed_in_batches(self.backbone, rgb, batch, ("embed", "layer2"))
        else:
            (rgb_features,) = embed_in_batches(self.backbone, rgb, batch)
        arrays = {"rgb": rgb_features,
                  "depth": embed_in_batches(self.backbone, np.stack([v.depth for v in inputs]), batch)[0]}
        if self.spatial_backbone is not None:
            arrays["spatial"] = spatial if shared_pass else \
                embed_in_batches(self.spatial_backbone, rgb, batch, ("layer2",))[0]
        crops = np.concatenate([v.crops for v in inputs])
        arrays["crops"] = embed_in_batches(self.backbone, crops, batch)[0] if len(crops) else \
            np.zeros((0, self.backbone.embed_dim), np.float32)
        # float16 for the bundle's files; the crop features stay float32 (the detector's input, not stored)
        return {k: v.astype(np.float32 if k == "crops" else np.float16) for k, v in arrays.items()}


def view_name(graph: ViewGraph, view: int) -> str:
    return f"view {view} ({graph.scan_names[graph.scan_of_view[view]]}/{graph.image_names[view]})"


def check_finite(array: np.ndarray, what: str, row_name) -> None:
    """FeatureError naming `what` and the first row (row_name(i)) holding NaN or inf."""
    bad = ~np.isfinite(np.asarray(array).reshape(len(array), -1)).all(axis=1)
    if bad.any():
        raise FeatureError(f"NaN or inf in the {what} of {row_name(int(np.flatnonzero(bad)[0]))} (a backbone "
                           f"weight, or a value beyond float16's range)")


def check_not_constant(path: Path, modality: str) -> None:
    """FeatureError when every view of the .npy at `path` holds the same features: a degenerate backbone."""
    array = np.load(path, mmap_mode="r")
    if len(array) > 1 and all((array[s:s + 1024] == array[0]).all() for s in range(0, len(array), 1024)):
        raise FeatureError(f"{path.name}: every view has the same {modality} features: a degenerate backbone "
                           f"(check its weights)")


def _check_chunk(arrays: dict[str, np.ndarray], graph: ViewGraph, start: int) -> None:
    for key, array in arrays.items():
        if key == "crops":
            pairs = np.argwhere(graph.visible[start:start + len(arrays["rgb"])])
            check_finite(array, "box-crop features",
                         lambda i: f"{view_name(graph, start + int(pairs[i, 0]))}, instance {int(pairs[i, 1])}")
        else:
            check_finite(array, f"{key} features", lambda i: view_name(graph, start + i))


def partial_dir(out_dir: Path, fingerprint: str) -> Path:
    return Path(out_dir) / PARTIAL_DIR / fingerprint


def extract_chunks(root, graph: ViewGraph, extractor: Extractor, out_dir, progress: bool = True) -> Path:
    """Compute every missing chunk of `graph`'s views; returns the folder of chunk files."""
    root = Path(root)
    folder = partial_dir(out_dir, extractor.fingerprint(graph))
    folder.mkdir(parents=True, exist_ok=True)
    step = extractor.config.chunk_views
    starts = range(0, graph.num_views, step)
    todo = [s for s in starts if not _chunk_path(folder, s).is_file()]
    with tqdm(total=graph.num_views, initial=graph.num_views - sum(min(step, graph.num_views - s) for s in todo),
              unit="view", desc="view features", disable=not progress, smoothing=0.1) as bar, \
            ThreadPoolExecutor(extractor.config.workers) as pool:
        def submit(start):  # decoding the next chunk overlaps the forward passes of this one
            views = range(start, min(start + step, graph.num_views))
            return [pool.submit(load_view, root, graph, v, extractor.config) for v in views]

        pending = submit(todo[0]) if todo else []
        for i, start in enumerate(todo):
            inputs = [future.result() for future in pending]
            pending = submit(todo[i + 1]) if i + 1 < len(todo) else []
            arrays = extractor.chunk_arrays(inputs)
            _check_chunk(arrays, graph, start)
            save_npz_atomic(_chunk_path(folder, start), **arrays)
            bar.update(len(inputs))
    return folder


def _chunk_path(folder: Path, start: int) -> Path:
    return folder / f"chunk_{start:07d}.npz"


def assemble(folder: Path, num_views: int, chunk_views: int, outputs: dict[str, Path]) -> dict[str, np.ndarray]:
    """Concatenate the chunks: each key of `outputs` ("rgb", "depth", "spatial") into its .npy file
    (float16, written through a temporary name); returns the rest ("crops") in memory."""
    chunks = [_chunk_path(folder, s) for s in range(0, num_views, chunk_views)]
    with np.load(chunks[0]) as first:
        keys = list(first.files)
        shapes = {k: first[k].shape[1:] for k in keys}
    in_memory = {k: [] for k in keys if k not in outputs}
    with contextlib.ExitStack() as stack:
        writers = {key: stack.enter_context(atomic_memmap(path, np.float16, (num_views, *shapes[key])))
                   for key, path in outputs.items()}
        row = 0
        for chunk in chunks:
            with np.load(chunk) as z:
                n = z[keys[0]].shape[0]
                for key in outputs:
                    writers[key][row:row + n] = z[key]
                for key in in_memory:
                    in_memory[key].append(z[key])
                row += n
    return {k: np.concatenate(v) for k, v in in_memory.items()}


def remove_partial(out_dir) -> None:
    shutil.rmtree(Path(out_dir) / PARTIAL_DIR, ignore_errors=True)
