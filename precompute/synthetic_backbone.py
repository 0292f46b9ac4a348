"""Backbone weights that precompute trains itself on the synthetic renders ("trained-on-synthetic").

The seeded-init backbone's features are random projections of the pixels. Here ResNet-18 (or any
backbone of precompute.backbones with BatchNorm) learns to name the instance in the box crops of the
object images (each instance alone, on a plain colour or among clutter: docs/interfaces.md), with a
linear softmax head on its embedding. The object images belong to no scan, so one set of weights
serves every split of every experiment, as the detector does; the scans' own box crops are never
trained on and give the held-out accuracy (docs/decisions.md, "Trained-on-synthetic backbone").

Training (Adam with cosine decay, random shifts and mirrored crops) runs the network with batch
statistics on crops downsized to `train_size` (4x fewer pixels than the bundle's 64x64 crops, which
keeps the training inside the precompute budget); afterwards one pass over a large batch of crops at
their given size sets the BatchNorm running statistics, which inference applies (precompute.backbones).

    trained = train_on_synthetic("resnet18", object_crops, object_labels)
    backbone = backbone_from_variables("resnet18", trained.variables, TRAINED_ON_SYNTHETIC)
    trained.accuracy(backbone.embed(scan_crops), scan_labels)     # held-out accuracy
"""

from __future__ import annotations

import dataclasses
import time
from functools import partial

import cv2
import jax
import numpy as np
import optax

from precompute.backbones import (IMAGENET_MEAN, IMAGENET_STD, EMBED_DIM, BackboneError, _calibrated_batch_stats,
                                  backbone_from_variables, make_module, seeded_variables)
from precompute.features import embed_in_batches

TRAINED_ON_SYNTHETIC = "trained-on-synthetic"


@dataclasses.dataclass(frozen=True)
class SyntheticTraining:
    steps: int = 300
    batch_size: int = 64
    train_size: int = 32            # side of the crops trained on
    learning_rate: float = 2e-3     # peak of the cosine decay
    weight_decay: float = 1e-4
    max_shift: int = 6              # random translation of each crop, pixels (edge-padded)
    calibration_crops: int = 256    # the batch that sets the BatchNorm running statistics
    seed: int = 0


def _normalised(images):
    return (images - IMAGENET_MEAN) / IMAGENET_STD


@partial(jax.jit, static_argnames=("module", "optimiser"), donate_argnames=("params", "head", "opt_state"))
def _train_step(module, optimiser, params, batch_stats, head, opt_state, images, labels):
    def loss(trainable):
        p, h = trainable
        outputs, updated = module.apply({"params": p, "batch_stats": batch_stats}, _normalised(images),
                                        calibrate=True, mutable=["batch_stats"])
        logits = outputs["embed"] @ h["kernel"] + h["bias"]
        value = optax.softmax_cross_entropy_with_integer_labels(logits, labels).mean()
        return value, (updated["batch_stats"], (logits.argmax(-1) == labels).mean())

    (value, (batch_stats, accuracy)), grads = jax.value_and_grad(loss, has_aux=True)((params, head))
    updates, opt_state = optimiser.update(grads, opt_state, (params, head))
    params, head = optax.apply_updates((params, head), updates)
    return params, batch_stats, head, opt_state, value, accuracy


def _shifted(rng: np.random.Generator, images: np.ndarray, max_shift: int) -> np.ndarray:
    """Each image translated by up to max_shift pixels per axis (edge pixels repeated), half mirrored."""
    if max_shift:
        n, h, w = images.shape[:3]
        padded = np.pad(images, ((0, 0), (max_shift, max_shift), (max_shift, max_shift), (0, 0)), mode="edge")
        dy, dx = rng.integers(0, 2 * max_shift + 1, (2, n))
        images = np.stack([padded[i, dy[i]:dy[i] + h, dx[i]:dx[i] + w] for i in range(n)])
    mirror = rng.random(len(images)) < 0.5
    images[mirror] = images[mirror, :, ::-1]
    return images


@dataclasses.dataclass
class TrainedBackbone:
    variables: dict             # Flax variables of the backbone (params, batch_stats)
    head: dict                  # the linear head trained with it: kernel [D, K], bias [K]
    record: dict                # for meta.json: task, config, crops, train_accuracy, seconds

    def accuracy(self, embedded: np.ndarray, labels: np.ndarray) -> float | None:
        """Top-1 accuracy of the head on embeddings [M, D] of crops with instance ids [M]."""
        if len(embedded) == 0:
            return None
        logits = np.asarray(embedded, np.float32) @ self.head["kernel"] + self.head["bias"]
        return float((logits.argmax(-1) == np.asarray(labels)).mean())


def _resized(images: np.ndarray, size: int) -> np.ndarray:
    if images.shape[1:3] == (size, size):
        return images
    return np.stack([cv2.resize(image, (size, size), interpolation=cv2.INTER_AREA) for image in images])


def train_on_synthetic(name: str, crops: np.ndarray, labels: np.ndarray,
                       config: SyntheticTraining = SyntheticTraining(), progress: bool = True) -> TrainedBackbone:
    """Backbone `name` trained to classify the instance ids `labels` [M] of `crops` [M, C, C, 3] in
    [0, 1]; its record's train_accuracy is the inference network's on `crops` at their given size."""
    if len(crops) == 0:
        raise BackboneError("trained-on-synthetic: no training crops")
    started = time.perf_counter()
    module = make_module(name)
    variables = seeded_variables(name, config.seed)
    if "batch_stats" not in variables:
        raise BackboneError(f"trained-on-synthetic: {name} has no BatchNorm; train resnet18 or resnet50")
    labels = np.asarray(labels)
    num_classes = int(labels.max()) + 1
    rng = np.random.default_rng(config.seed)
    head = {"kernel": (rng.standard_normal((EMBED_DIM[name], num_classes)) * 0.01).astype(np.float32),
            "bias": np.zeros(num_classes, np.float32)}
    schedule = optax.cosine_decay_schedule(config.learning_rate, config.steps)
    optimiser = optax.adamw(schedule, weight_decay=config.weight_decay)
    params, batch_stats = variables["params"], variables["batch_stats"]
    opt_state = optimiser.init((params, head))
    small = _resized(np.asarray(crops, np.float32), config.train_size)
    losses = []
    for step in range(config.steps):
        batch = rng.choice(len(small), min(config.batch_size, len(small)), replace=False)
        images = _shifted(rng, small[batch].copy(), config.max_shift)
        params, batch_stats, head, opt_state, loss, batch_accuracy = _train_step(
            module, optimiser, params, batch_stats, head, opt_state, images, labels[batch])
        losses.append(float(loss))
        if progress and (step + 1) % 50 == 0:
            print(f"trained-on-synthetic {name}: step {step + 1}/{config.steps}, "
                  f"loss {np.mean(losses[-50:]):.3f}", flush=True)
    calibration = crops[rng.choice(len(crops), min(config.calibration_crops, len(crops)), replace=False)]
    batch_stats = _calibrated_batch_stats(module, {"params": params, "batch_stats": batch_stats},
                                          _normalised(np.asarray(calibration, np.float32)))
    trained = TrainedBackbone(jax.device_get({"params": params, "batch_stats": batch_stats}),
                              jax.device_get(head), {})
    backbone = backbone_from_variables(name, trained.variables, TRAINED_ON_SYNTHETIC)
    trained.record.update({
        "task": "classify the instance in the box crops of the object images (no scan view trained on)",
        "config": dataclasses.asdict(config), "classes": num_classes, "train_crops": int(len(crops)),
        "train_accuracy": trained.accuracy(embed_in_batches(backbone, crops, config.batch_size)[0], labels),
        "final_loss": float(np.mean(losses[-20:])), "seconds": round(time.perf_counter() - started, 2)})
    return trained
