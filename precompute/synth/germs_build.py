"""The synthetic GERMS build: frames rendered (germs_render.py), then their beliefs in the public pickle
format (aodjax/germs_io.py) in a beliefs folder it claims first, so that a folder of belief files it did
not make (the real GERMS ones) is never written to.

`precompute_beliefs` writes data/germs-beliefs/synthetic-germs/{train,val,test}-{left,right}.pickle:
frozen AlexNet fc7 features of the box crop and a softmax over PCA (precompute/germs_beliefs.py), trained
on the training tracks only, each training frame also pasted on fresh backgrounds (so that the classifier
cannot tell objects apart by the clutter behind them). `render_and_precompute` does both steps, each
only when its output is missing; `aodjax precompute` calls it.

    python -m precompute.synth.germs_build [--out data] [--seed 0] [--workers 2]
"""

from __future__ import annotations

import argparse
import json
import os
import time
from pathlib import Path

import numpy as np
from tqdm import tqdm

from aodjax.atomic import write_json_atomic
from aodjax.envs.germs import ARMS, TICKS_PER_TURN
from precompute.germs_beliefs import BeliefConfig, box_crops, fit_beliefs
from aodjax.germs_io import SPLITS, pickle_name, write_germs_pickle
from precompute.synth.germs_render import (MARK_HALF_ANGLE_DEGREES, MEMBERS, Background, RenderConfig,
                                           background_rng, background_textures, cpu_seconds, render)


# ------------------------------------------------------------------------------------------ beliefs
# Written into a beliefs folder before its first pickle: the folder is a synthetic build, which a rebuild
# may overwrite. meta.json, written last, says the build is complete.
BUILD_MARKER = "synthetic-build.json"


class NotASyntheticFolder(ValueError):
    """A beliefs folder that holds belief files no synthetic build wrote (e.g. the real GERMS ones)."""


def claim_beliefs_folder(out: Path) -> None:
    """Mark `out` as a synthetic build; refuse, before anything is written, a folder whose belief files
    are someone else's (real data would otherwise be replaced by synthetic files of the same names)."""
    belief_files = sorted(p.name for p in out.glob("*.pickle")) if out.is_dir() else []
    meta = out / "meta.json"
    claimed = (out / BUILD_MARKER).is_file() or (meta.is_file() and json.loads(meta.read_text()).get("synthetic"))
    if belief_files and not claimed:
        raise NotASyntheticFolder(f"{out}: holds belief files ({belief_files[0]}, ...) that no synthetic build "
                                  f"wrote (no {BUILD_MARKER}); refusing to overwrite them")
    write_json_atomic(out / BUILD_MARKER, {"format": "germs-beliefs", "synthetic": True})


def on_fresh_background(track, rng: np.random.Generator, textures: list[np.ndarray]) -> np.ndarray:
    """The track's object and gripper pixels pasted on a new moving background (training augmentation)."""
    images, masks = track["images"], track["masks"]
    background = Background(rng, images.shape[1], textures)
    return np.stack([np.where(masks[i][..., None], images[i], background.frame(i)) for i in range(len(images))])


def view_accuracies(beliefs, labels, poses, mark_ticks, split_of, arm_of) -> dict:
    """Single-frame accuracy per split and arm: all frames, the object's family, and frames whose pose is
    within the mark's half-angle of the mark tick ("mark in view") or not."""
    near = np.abs(poses - mark_ticks) <= MARK_HALF_ANGLE_DEGREES / 360 * TICKS_PER_TURN
    predicted = beliefs.argmax(1)
    family_of = lambda label: label // len(MEMBERS)  # noqa: E731
    accuracy = {}
    for split in SPLITS:
        for arm in ARMS:
            rows = (split_of == split) & (arm_of == arm)
            right = predicted[rows] == labels[rows]
            accuracy[f"{split}-{arm}"] = {
                "all": round(float(right.mean()), 4),
                "family": round(float((family_of(predicted[rows]) == family_of(labels[rows])).mean()), 4),
                "mark_in_view": round(float(right[near[rows]].mean()), 4),
                "mark_hidden": round(float(right[~near[rows]].mean()), 4)}
    return accuracy


def precompute_beliefs(frames_root: str | os.PathLike = "data/synthetic-germs",
                       out: str | os.PathLike = "data/germs-beliefs/synthetic-germs",
                       weights: str | None = None, settings: BeliefConfig = BeliefConfig()) -> Path:
    """Beliefs of every rendered frame in the public pickle format (module docstring), and meta.json."""
    from precompute.backbones import load_backbone

    frames_root, out = Path(frames_root), Path(out)
    claim_beliefs_folder(out)
    (out / "meta.json").unlink(missing_ok=True)
    meta = json.loads((frames_root / "meta.json").read_text())
    config = RenderConfig(**meta["config"])
    objects = json.loads((frames_root / "objects.json").read_text())
    plan = json.loads((frames_root / "tracks.json").read_text())
    label_of = {o["name"]: o["label"] for o in objects}
    object_of = {o["name"]: o for o in objects}
    start, cpu_start = time.perf_counter(), cpu_seconds()
    backbone = load_backbone("alexnet", weights=weights, seed=config.seed)
    textures = background_textures()
    features, augmented, poses, track_of, augmented_track_of = [], [], [], [], []
    pending: list[tuple[np.ndarray, bool]] = []

    def flush():
        embedded = backbone.embed(np.concatenate([crops for crops, _ in pending]))
        offsets = np.cumsum([0] + [len(crops) for crops, _ in pending])
        for (_, is_copy), a, b in zip(pending, offsets[:-1], offsets[1:]):
            (augmented if is_copy else features).append(embedded[a:b])
        pending.clear()

    for spec in tqdm(plan, desc="AlexNet features of box crops", unit="track"):
        with np.load(frames_root / spec["file"]) as track:
            track = dict(track)
        pending.append((box_crops(track["images"], track["boxes"], config.crop_size), False))
        poses.append(track["poses"])
        track_of.append(np.full(len(track["poses"]), spec["track"]))
        if spec["split"] == "train":
            for copy in range(settings.augment):
                rng = background_rng(config, spec, object_of[spec["object"]], copy + 1)
                pending.append((box_crops(on_fresh_background(track, rng, textures), track["boxes"],
                                          config.crop_size), True))
                augmented_track_of.append(track_of[-1])
        if sum(len(crops) for crops, _ in pending) >= settings.batch:
            flush()
    if pending:
        flush()
    feature_seconds = time.perf_counter() - start
    features = np.concatenate(features).astype(np.float32)
    poses, track_of = np.concatenate(poses), np.concatenate(track_of)
    split_of = np.array([s["split"] for s in plan])[track_of]
    arm_of = np.array([s["arm"] for s in plan])[track_of]
    label_of_track = np.array([label_of[s["object"]] for s in plan])
    labels = label_of_track[track_of]
    mark_ticks = np.array([s["mark_tick"] for s in plan])[track_of]

    # classifier: PCA + softmax on the training frames and their copies; L2 and temperature on val
    train, val = split_of == "train", split_of == "val"
    train_x = np.concatenate([features[train], *augmented]) if augmented else features[train]
    train_y = np.concatenate([labels[train], label_of_track[np.concatenate(augmented_track_of)]]) \
        if augmented else labels[train]
    beliefs, classifier = fit_beliefs(features, labels, train_x, train_y, val, len(objects), settings, config.seed)
    obj2label = {o["name"]: o["label"] for o in objects}
    for split in SPLITS:
        for arm in ARMS:
            rows = (split_of == split) & (arm_of == arm)
            write_germs_pickle(out / pickle_name(split, arm), beliefs[rows], poses[rows], labels[rows],
                               track_of[rows], obj2label)
    accuracy = view_accuracies(beliefs, labels, poses, mark_ticks, split_of, arm_of)
    write_json_atomic(out / "meta.json", {
        "format": "germs-beliefs", "source": str(frames_root), "synthetic": True,
        "summary": (f"synthetic GERMS: {len(objects)} objects in look-alike families of {len(MEMBERS)} told apart "
                    f"only within ~{MARK_HALF_ANGLE_DEGREES:g} degrees of their mark; "
                    f"{len(plan)} tracks x {config.frames} frames; beliefs from {backbone.weights_label} AlexNet "
                    f"fc7 + PCA {settings.pca_dims} + softmax"),
        "backbone": {"name": "alexnet", "weights": backbone.weights_label, "feature": "fc7", "crop": config.crop_size},
        "classifier": {"kind": "softmax regression on PCA of fc7, trained on the train split "
                               f"(+{settings.augment} background-swapped copies of each frame)", **classifier},
        "single_frame_accuracy": accuracy,
        "timings": {"render_seconds": meta["render_seconds"], "render_cpu_seconds": meta.get("render_cpu_seconds"),
                    "feature_seconds": round(feature_seconds, 1),
                    "belief_seconds": round(time.perf_counter() - start, 1),
                    "belief_cpu_seconds": round(cpu_seconds() - cpu_start, 1)}})
    return out


def render_and_precompute(frames_root: str | os.PathLike = "data/synthetic-germs",
                          beliefs_root: str | os.PathLike = "data/germs-beliefs/synthetic-germs",
                          workers: int = 2, seed: int = 0, weights: str | None = None,
                          render_config: RenderConfig | None = None,
                          belief_config: BeliefConfig = BeliefConfig()) -> dict:
    """Render the frames if absent (render_config, default RenderConfig(seed=seed)), then the beliefs if absent (a folder counts once its meta.json is
    written); returns what was done, the wall and CPU seconds of both stages, and the beliefs' meta.json.
    NotASyntheticFolder, before any rendering, when beliefs_root holds belief files of another origin."""
    frames_root, beliefs_root = Path(frames_root), Path(beliefs_root)
    stats = {"frames_root": str(frames_root), "beliefs_root": str(beliefs_root), "rendered": False,
             "precomputed": False}
    if not (beliefs_root / "meta.json").is_file():
        claim_beliefs_folder(beliefs_root)
    if not (frames_root / "meta.json").is_file():
        render(frames_root, render_config or RenderConfig(seed=seed), workers=workers)
        stats["rendered"] = True
    if not (beliefs_root / "meta.json").is_file():
        precompute_beliefs(frames_root, beliefs_root, weights=weights, settings=belief_config)
        stats["precomputed"] = True
    meta = json.loads((beliefs_root / "meta.json").read_text())
    return {**stats, **meta["timings"], "meta": meta}


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--out", default="data", help="data folder (synthetic-germs/ and germs-beliefs/ inside)")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--weights", default=None, help="torchvision AlexNet weights (default: seeded init)")
    args = parser.parse_args(argv)
    stats = render_and_precompute(Path(args.out) / "synthetic-germs", Path(args.out) / "germs-beliefs" / "synthetic-germs",
                                  workers=args.workers, seed=args.seed, weights=args.weights)
    print(json.dumps({k: v for k, v in stats.items() if k != "meta"}, indent=1))
    print(json.dumps(stats["meta"]["single_frame_accuracy"], indent=1))


if __name__ == "__main__":
    main()
