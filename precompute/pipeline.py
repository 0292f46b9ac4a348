"""Build the AVD bundle of docs/interfaces.md from an AVD root: graph, view features, spatial map,
detector scores, and meta.json (written last: a bundle without it is incomplete).

    precompute_avd("data/synthetic-avd", "data/bundles/synthetic-avd",
                   objects_root="data/synthetic-avd-objects")                     # the synthetic default
    precompute_avd(real_root, out, backbone="resnet50", image_size=224,
                   weights="resnet50.safetensors", objects_root=instance_images)  # TAM's setting

The synthetic default is ResNet-18 at 112x112 (0.45 GMAC per image, the RGB and spatial outputs from
one pass), for the budget of rendering plus precompute in 10 minutes on a fresh 2-core machine
(`aodjax train-all` times both stages into results/bench.json's `train_all` entry); ResNet-50 at 224 is
4.1 GMAC per image. The other backbones default to 224x224, so `backbone="resnet50"` alone gives TAM's
setting.
"""

from __future__ import annotations

import contextlib
import dataclasses
import json
import re
import shutil
import time
from pathlib import Path

import numpy as np

from aodjax.bundle import (BUNDLE_FORMAT, BUNDLE_FORMAT_VERSION, DETECTOR_PROBABILITIES_FILE, GRAPH_FILE, META_FILE,
                           SCORES_FILE, SPATIAL_FILE, TARGET_POSITION_FILE, features_file, file_record)
from aodjax.atomic import replace_directory, restore_directory, save_npy_atomic, write_json_atomic
from aodjax.results import versions
from precompute.avd_io import ANNOTATIONS_FILE, IMAGE_STRUCTS_FILE, read_avd
from precompute.backbones import SEEDED_INIT, backbone_from_variables, load_backbone
from precompute.detector import (DetectorConfig, DetectorError, at_temperature, crop_accuracy, object_crops,
                                 train_detector, true_class_scores)
from precompute.features import (CROP_CONTEXT, DEPTH_RANGE_MM, PARTIAL_DIR, Extractor, FeatureConfig, assemble,
                                 check_finite, check_not_constant, embed_in_batches, extract_chunks,
                                 remove_partial, view_name)
from precompute.integrity import SKIPPED, bad_files_list, check_input_files
from precompute.synthetic_backbone import TRAINED_ON_SYNTHETIC, SyntheticTraining, train_on_synthetic
from precompute.target_position import target_positions

DEFAULT_BACKBONE = "resnet18"
NAMED_WEIGHTS = (SEEDED_INIT, TRAINED_ON_SYNTHETIC)   # the weights asked for by name, not by file
DEFAULT_WEIGHTS = TRAINED_ON_SYNTHETIC  # docs/decisions.md, "Trained-on-synthetic backbone": which and why
DEFAULT_IMAGE_SIZE = {"resnet18": 112, "resnet50": 224, "alexnet": 224}
DEFAULT_CHOICE = ("ResNet-18 at 112x112: the synthetic default must precompute, rendering included, in "
                  "<= 10 min on 2 CPU cores; ResNet-50 at 224 (TAM's setting) is available by config")


def graph_sources(root, scans) -> dict[str, str]:
    """The sha256 of each scan's annotations.json and image_structs.mat, the files the graph is read from
    ("scan/file": sha256; a missing file is left out): a bundle that records others was made from other
    data (a new render, another AVD copy)."""
    return {f"{scan}/{name}": file_record(Path(root) / scan / name)["sha256"]
            for scan in scans for name in (ANNOTATIONS_FILE, IMAGE_STRUCTS_FILE) if (Path(root) / scan / name).is_file()}


def precompute_avd(root, out_dir, **options) -> Path:
    """Build the bundle of AVD root `root` in a hidden folder beside out_dir and rename it onto out_dir once
    complete (options: those of write_bundle; the integrity pass lists bad input files beside out_dir,
    precompute.integrity.bad_files_list). An error removes the half-built folder: a previous bundle
    in out_dir stays as it was, and nothing is left behind. A killed run leaves it, with its finished
    chunks of view features, for the next run to resume from. Returns meta.json's path."""
    out_dir = Path(out_dir)
    check_target(out_dir)
    with building(out_dir) as folder:
        write_bundle(root, folder, bad_files=bad_files_list(out_dir), **options)
    return out_dir / META_FILE


def write_bundle(root, out_dir, backbone: str | None = None, image_size: int | None = None,
                 objects_root=None, weights=None, seed: int = 0, scans: list[str] | None = None,
                 crop_size: int = 64, spatial: bool = True, detector: DetectorConfig = DetectorConfig(),
                 detector_train_scans: list[str] | None = None, batch_size: int = 32,
                 chunk_views: int = 256, progress: bool = True,
                 synthetic_training: SyntheticTraining = SyntheticTraining(), check_files: bool = True,
                 bad_files: Path | None = None) -> Path:
    """Write the bundle of AVD root `root` (optionally only `scans`) into out_dir, its inputs checked first:
    the annotations and poses by read_avd, then (check_files) every image by the integrity pass
    (precompute.integrity; bad files listed in bad_files, default beside out_dir), before any backbone runs.

    backbone/image_size: None = the synthetic default, ResNet-18 at 112 (other backbones: 224).
    weights: torchvision weights of `backbone` (safetensors/npz/.pth), "seeded-init", or
    "trained-on-synthetic" (trained here on the object images' crops: precompute.synthetic_backbone,
    `synthetic_training`); None = DEFAULT_WEIGHTS. The spatial map is always ResNet-18's, seeded-init
    unless `backbone` is ResNet-18 with other weights.
    Detector: trained on the object images of objects_root, or, with detector_train_scans, on those
    scans' box crops (its accuracy is then reported on the other scans' crops).
    A killed run resumes from its finished chunks when called again with the same arguments."""
    started = time.perf_counter()
    timings = {}
    out_dir = Path(out_dir)
    if objects_root is None and detector_train_scans is None:
        raise DetectorError("the detector needs object images (--objects-root: a folder with annotations.json) "
                            "or training scans (--detector-train-scans)")
    backbone = backbone or DEFAULT_BACKBONE
    config = FeatureConfig(image_size=image_size or DEFAULT_IMAGE_SIZE[backbone], crop_size=crop_size,
                           batch_size=batch_size, chunk_views=chunk_views, spatial=spatial)

    def lap(name: str, since: float) -> float:
        now = time.perf_counter()
        timings[f"{name}_s"] = round(now - since, 2)
        return now

    weights = weights or DEFAULT_WEIGHTS
    if weights == TRAINED_ON_SYNTHETIC and objects_root is None:
        raise DetectorError("--weights trained-on-synthetic learns from the object images: give --objects-root "
                            "(or --weights seeded-init, or a weights file)")
    objects_used = weights == TRAINED_ON_SYNTHETIC or detector_train_scans is None

    graph = read_avd(root, scans)
    unknown = [s for s in detector_train_scans or () if s not in graph.scan_names]
    if unknown:
        raise DetectorError(f"--detector-train-scans: {unknown[0]!r} is not a scan of {root}")
    t = lap("read_graph", started)
    integrity = SKIPPED if not check_files else check_input_files(
        root, graph, objects_root if objects_used else None, bad_files or bad_files_list(out_dir),
        config.workers, progress)
    t = lap("integrity", t)

    trained = None
    if weights == TRAINED_ON_SYNTHETIC:
        object_images = object_crops(objects_root, crop_size, workers=config.workers)
        trained = train_on_synthetic(backbone, *object_images, synthetic_training, progress)
        main = backbone_from_variables(backbone, trained.variables, TRAINED_ON_SYNTHETIC)
    else:
        main = load_backbone(backbone, None if weights == SEEDED_INIT else weights, seed)
    spatial_backbone = None if not spatial else main if backbone == "resnet18" else load_backbone("resnet18", None, seed)
    extractor = Extractor(main, spatial_backbone, config)
    t = lap("load_backbones", t)

    if detector_train_scans is None:
        crops, labels = object_images if trained else object_crops(objects_root, crop_size, workers=config.workers)
        object_features = embed_in_batches(main, crops, batch_size)[0]
        check_finite(object_features, "object-image features", lambda i: f"object image {i % (len(labels) // 2)} of {objects_root}")
        t = lap("object_images", t)

    graph.save(out_dir / GRAPH_FILE)

    chunks = extract_chunks(root, graph, extractor, out_dir, progress)
    t = lap("view_features", t)
    outputs = {m: out_dir / features_file(m, backbone) for m in ("rgb", "depth")}
    if spatial:
        outputs["spatial"] = out_dir / SPATIAL_FILE
    crop_features = assemble(chunks, graph.num_views, chunk_views, outputs)["crops"]
    for modality, path in outputs.items():
        check_not_constant(path, modality)
    t = lap("assemble", t)

    pairs = np.argwhere(graph.visible)
    backbone_meta = {"name": backbone, "weights": main.weights_label, "seed": seed, "embed_dim": main.embed_dim,
                     "image_size": config.image_size, "default": backbone == DEFAULT_BACKBONE and
                     config.image_size == DEFAULT_IMAGE_SIZE[backbone], "choice": DEFAULT_CHOICE}
    if trained:  # held out: every scan's box crops, never trained on
        labelled_pairs = graph.labelled()[pairs[:, 0], pairs[:, 1]]
        backbone_meta["training"] = {
            **trained.record, "held_out": "the scans' box crops (labelled: difficulty <= 4)",
            "held_out_crops": int(labelled_pairs.sum()),
            "held_out_accuracy": trained.accuracy(crop_features[labelled_pairs], pairs[labelled_pairs, 1]),
            "held_out_accuracy_visible": trained.accuracy(crop_features, pairs[:, 1])}
    if detector_train_scans is None:
        trained = train_detector(object_features, labels, graph.num_instances, detector)
        trained_on = {"source": "object images", "path": str(objects_root), "crops": int(len(labels)),
                      "mirrored": True}
    else:
        rows = np.isin(graph.scan_of_view, [graph.scan_names.index(s) for s in detector_train_scans])[pairs[:, 0]]
        trained = train_detector(crop_features[rows], pairs[rows, 1], graph.num_instances, detector)
        trained_on = {"source": "scan crops", "scans": list(detector_train_scans), "crops": int(rows.sum())}
    held_out = np.broadcast_to(held_out_views(graph, trained_on)[:, None], graph.visible.shape)
    probabilities = trained.probabilities(crop_features)
    save_npy_atomic(out_dir / DETECTOR_PROBABILITIES_FILE, probabilities)   # what a temperature is applied to
    scores = true_class_scores(at_temperature(probabilities, detector.temperature), graph.visible)
    check_finite(scores, f"detector scores ({SCORES_FILE})", lambda i: view_name(graph, i))
    save_npy_atomic(out_dir / SCORES_FILE, scores)
    labelled = graph.labelled()
    detector_meta = {
        "model": "logistic regression" if detector.hidden == 0 else f"MLP, hidden {detector.hidden}",
        "config": dataclasses.asdict(detector), "trained_on": trained_on, "crop_size": crop_size,
        "crop_context": CROP_CONTEXT,
        "evaluated_on": "scan crops" + (" of the scans not trained on" if detector_train_scans else ""),
        "accuracy": crop_accuracy(probabilities, graph.visible, held_out),
        "accuracy_labelled": crop_accuracy(probabilities, graph.visible, held_out & labelled),
        "scan_crops": int((graph.visible & held_out).sum()),
        "mean_score_labelled": mean_labelled_score(scores, labelled & held_out),
    }
    t = lap("detector", t)

    positions, intrinsics = target_positions(root, graph)        # the oracle state of the TAM ceilings
    save_npy_atomic(out_dir / TARGET_POSITION_FILE, positions)
    lap("target_position", t)

    files = [GRAPH_FILE, SCORES_FILE, DETECTOR_PROBABILITIES_FILE, TARGET_POSITION_FILE,
             *(p.name for p in outputs.values())]
    timings["total_s"] = round(time.perf_counter() - started, 2)
    meta = {
        "format": BUNDLE_FORMAT, "format_version": BUNDLE_FORMAT_VERSION,
        "dataset": {"root": str(root), "scans": list(graph.scan_names), "views": graph.num_views,
                    "read_from": graph_sources(root, graph.scan_names)},
        # the synthetic renderer leaves render_info.json at the root; a real AVD root has none
        "synthetic": (Path(root) / "render_info.json").is_file(),
        "versions": versions(),
        "backbone": backbone_meta,
        "image_size": config.image_size,
        "stored_image_size": list(graph.image_size),
        "inputs": {"rgb": "INTER_AREA resize to image_size^2, /255, ImageNet normalisation",
                   "depth": f"mm / {DEPTH_RANGE_MM:g} clipped to [0, 1] (0 = missing), INTER_AREA resize, "
                            f"replicated to 3 channels, ImageNet normalisation"},
        "features": {m: features_file(m, backbone) for m in ("rgb", "depth")},
        "spatial": SPATIAL_FILE if spatial else None,
        "spatial_backbone": None if spatial_backbone is None else
        {"name": "resnet18", "weights": spatial_backbone.weights_label, "layer": "layer2", "stride": 8},
        "detector": detector_meta,
        "target_position": {"file": TARGET_POSITION_FILE, "units": "mm, camera frame (x right, y down, z forward)",
                            "method": "median valid depth in the box's central half, box centre back-projected",
                            "intrinsics": intrinsics},
        "integrity": integrity,
        "devices": main.num_devices,
        "timings": timings,
        "files": {name: file_record(out_dir / name) for name in files},
    }
    write_json_atomic(out_dir / META_FILE, meta)
    remove_partial(out_dir)
    return out_dir / META_FILE


def mean_labelled_score(scores: np.ndarray, select: np.ndarray) -> float | None:
    """The mean score over the (view, instance) pairs where select [N, K] holds; None where there are none."""
    return float(scores[select].mean()) if select.any() else None


def held_out_views(graph, trained_on: dict) -> np.ndarray:
    """bool [N]: the views whose crops the detector did not train on (meta.json's detector "trained_on"):
    all, for one trained on the object images; else those of the scans it did not train on."""
    if trained_on.get("source") != "scan crops":
        return np.ones(graph.num_views, bool)
    return ~np.isin(graph.scan_of_view, [graph.scan_names.index(s) for s in trained_on["scans"]])


def set_detector_temperature(bundle_dir, temperature: float, scores: np.ndarray, chosen_by: str,
                             held_out_labelled: np.ndarray) -> None:
    """Replace a bundle's scores by those of the detector at `temperature` (scores: true_class_scores of
    at_temperature of its detector_probabilities.npy) and record it, with who chose it, in meta.json, and
    the mean score over held_out_labelled [N, K] (the labelled boxes the detector did not train on)."""
    bundle_dir = Path(bundle_dir)
    meta = json.loads((bundle_dir / META_FILE).read_text())
    save_npy_atomic(bundle_dir / SCORES_FILE, np.asarray(scores, np.float32))
    meta["detector"]["config"]["temperature"] = float(temperature)
    meta["detector"]["temperature_chosen_by"] = chosen_by
    meta["detector"]["mean_score_labelled"] = mean_labelled_score(scores, held_out_labelled)
    meta["files"][SCORES_FILE] = file_record(bundle_dir / SCORES_FILE)
    write_json_atomic(bundle_dir / META_FILE, meta)


# What a bundle folder may hold: a rebuild replaces only such a folder.
_BUNDLE_NAMES = re.compile("^(" + "|".join(map(re.escape, (META_FILE, GRAPH_FILE, SCORES_FILE, DETECTOR_PROBABILITIES_FILE,
                                                              TARGET_POSITION_FILE, PARTIAL_DIR)))
                           + r"|(features|spatial)_\w+\.npy|.*\.tmp)$")


def check_target(out_dir: Path) -> None:
    """Refuse an out_dir that is a file or holds someone else's files; put back a previous bundle that a
    kill between the two renames of `building` left aside."""
    restore_directory(out_dir)
    if out_dir.is_file():
        raise FileExistsError(f"{out_dir}: a file, not a bundle folder (--bundle)")
    foreign = sorted(p.name for p in out_dir.iterdir() if not _BUNDLE_NAMES.match(p.name)) if out_dir.is_dir() else []
    if foreign:
        raise FileExistsError(f"{out_dir}: holds {foreign[0]!r}, which is not part of a bundle; refusing to "
                              f"replace the folder (choose another --bundle)")


@contextlib.contextmanager
def building(out_dir: Path):
    """The hidden folder `.<name>.building` beside out_dir, removed on an error, renamed onto out_dir when
    the block ends (aodjax.atomic.replace_directory). Its fixed name, unlike atomic_directory's, lets a killed
    run (an interrupt, not an error) resume from the chunks it finished."""
    folder = out_dir.with_name(f".{out_dir.name}.building")
    folder.mkdir(parents=True, exist_ok=True)
    try:
        yield folder
    except Exception:
        shutil.rmtree(folder, ignore_errors=True)
        raise
    replace_directory(folder, out_dir)
