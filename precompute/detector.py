"""The detector score of every visible (view, instance): a softmax classifier on frozen box-crop features.

As in the original protocol it learns from images of the objects alone (object_crops: the annotated
object images of docs/interfaces.md, each crop also mirrored), never from scan views, so one detector
serves every split; `train_scans` trains it on those scans' crops instead. A view's score of instance k
is the classifier's probability of k on the crop of k's box; 0 where k is not visible.

The classifier (Flax, trained with optax Adam, full batch, in one jitted lax.scan) standardises the
features with the training set's mean and std, then a linear layer (multinomial logistic regression,
L2-penalised) or one ReLU hidden layer; classes with no training example (and the background) get no
probability.
"""

from __future__ import annotations

import dataclasses
import json
from concurrent.futures import ThreadPoolExecutor
from functools import partial
from pathlib import Path

import flax.linen as nn
import jax
import jax.numpy as jnp
import numpy as np
import optax

from aodjax.textfile import read_text
from precompute.features import crop_box, read_image_file

OBJECT_ANNOTATIONS = "annotations.json"


class DetectorError(ValueError):
    """Object images that cannot train a detector (missing folder, malformed annotations)."""


@dataclasses.dataclass(frozen=True)
class DetectorConfig:
    hidden: int = 0             # 0: logistic regression; > 0: one ReLU hidden layer of this width
    steps: int = 400
    learning_rate: float = 1e-2
    l2: float = 1e-3            # penalty on the weights: separable crops would otherwise push scores to 0/1
    seed: int = 0
    temperature: float = 1.0    # the scores are softmax(logits / temperature) (at_temperature)


# ------------------------------------------------------------------------------------ object images
def object_crops(objects_root, crop_size: int, workers: int = 2) -> tuple[np.ndarray, np.ndarray]:
    """Box crops of every object image and their mirror images: float32 [2M, C, C, 3] in [0, 1], ids [2M]."""
    entries = object_images(objects_root)

    def crop(entry):
        file, _, box = entry
        return crop_box(read_image_file(file, "rgb"), box, crop_size)

    with ThreadPoolExecutor(workers) as pool:
        crops = np.stack(list(pool.map(crop, entries))).astype(np.float32) / 255.0
    labels = np.array([instance_id for _, instance_id, _ in entries], np.int32)
    return np.concatenate([crops, crops[:, :, ::-1]]), np.concatenate([labels, labels])


def object_images(objects_root) -> list[tuple[Path, int, list[float]]]:
    """(file, instance id, box) of every object image of annotations.json, by file name; the files unread."""
    root = Path(objects_root)
    path = root / OBJECT_ANNOTATIONS
    if not path.is_file():
        raise DetectorError(f"{path}: no object-image annotations (docs/interfaces.md describes the folder)")
    try:
        annotations = json.loads(read_text(path))
    except json.JSONDecodeError as e:
        raise DetectorError(f"{path}: malformed JSON (line {e.lineno}: {e.msg})") from None
    if not isinstance(annotations, dict) or not annotations:
        raise DetectorError(f"{path}: expected a non-empty object keyed by image file")
    entries = []
    for name, entry in sorted(annotations.items()):
        try:
            instance_id, box = int(entry["instance_id"]), [float(v) for v in entry["box"]]
        except (TypeError, KeyError, ValueError):
            raise DetectorError(f"{path}: {name}: expected {{\"instance_id\": k, \"box\": [xmin, ymin, xmax, ymax]}}, "
                                f"got {entry!r}") from None
        if len(box) != 4 or box[0] >= box[2] or box[1] >= box[3] or instance_id < 1:
            raise DetectorError(f"{path}: {name}: bad instance id {instance_id} or box {box}")
        entries.append((root / name, instance_id, box))
    return entries


# --------------------------------------------------------------------------------------- classifier
class Classifier(nn.Module):
    num_classes: int
    hidden: int

    @nn.compact
    def __call__(self, x):
        if self.hidden:
            x = nn.relu(nn.Dense(self.hidden)(x))
        return nn.Dense(self.num_classes)(x)


@dataclasses.dataclass
class Detector:
    module: Classifier
    params: dict
    mean: np.ndarray            # [D] of the training features
    std: np.ndarray             # [D]
    class_mask: np.ndarray      # bool [K]: classes seen in training

    def probabilities(self, features: np.ndarray) -> np.ndarray:
        """float32 [M, K] softmax over the trained classes (0 for the others)."""
        return np.asarray(_probabilities(self.module, self.params, self.mean, self.std, self.class_mask,
                                         jnp.asarray(features, jnp.float32)))


@partial(jax.jit, static_argnames="module")
def _probabilities(module, params, mean, std, class_mask, features):
    logits = module.apply(params, (features - mean) / std)
    return jax.nn.softmax(jnp.where(class_mask, logits, -jnp.inf), axis=-1)


@partial(jax.jit, static_argnames=("module", "steps", "learning_rate", "l2"))
def _fit(module, params, features, labels, class_mask, steps, learning_rate, l2):
    optimiser = optax.adam(learning_rate)

    def loss(p):
        logits = jnp.where(class_mask, module.apply(p, features), -1e9)
        penalty = sum(jnp.sum(w ** 2) for path, w in jax.tree_util.tree_leaves_with_path(p)
                      if path[-1].key == "kernel")
        return optax.softmax_cross_entropy_with_integer_labels(logits, labels).mean() + 0.5 * l2 * penalty

    def step(carry, _):
        p, opt_state = carry
        value, grads = jax.value_and_grad(loss)(p)
        updates, opt_state = optimiser.update(grads, opt_state, p)
        return (optax.apply_updates(p, updates), opt_state), value

    (params, _), losses = jax.lax.scan(step, (params, optimiser.init(params)), None, length=steps)
    return params, losses


def train_detector(features: np.ndarray, labels: np.ndarray, num_classes: int,
                   config: DetectorConfig = DetectorConfig()) -> Detector:
    """Fit the classifier on features [M, D] with instance ids [M] (1..num_classes-1)."""
    features = np.asarray(features, np.float32)
    if len(features) == 0:
        raise DetectorError("no training crops for the detector")
    mean, std = features.mean(0), features.std(0) + 1e-6
    class_mask = np.zeros(num_classes, bool)
    class_mask[np.unique(labels)] = True
    module = Classifier(num_classes, config.hidden)
    params = module.init(jax.random.key(config.seed), features[:1])
    params, _ = _fit(module, params, (features - mean) / std, jnp.asarray(labels), class_mask,
                     config.steps, config.learning_rate, config.l2)
    return Detector(module, jax.device_get(params), mean, std, class_mask)


# ------------------------------------------------------------------------------------------- scores
def at_temperature(probabilities: np.ndarray, temperature: float) -> np.ndarray:
    """float32 [M, K]: softmax(logits / temperature) from the probabilities softmax(logits) [M, K], i.e.
    p ** (1 / temperature) renormalised; temperature 1 returns them as they are. A temperature above 1
    makes the detector less sure of every crop, one below 1 surer."""
    if not temperature > 0:
        raise DetectorError(f"detector temperature {temperature}: must be > 0")
    if temperature == 1:
        return np.asarray(probabilities, np.float32)
    with np.errstate(divide="ignore"):
        scaled = np.log(np.asarray(probabilities, np.float64)) / temperature
    weights = np.exp(scaled - scaled.max(-1, keepdims=True))
    return (weights / weights.sum(-1, keepdims=True)).astype(np.float32)


def true_class_scores(probabilities: np.ndarray, visible: np.ndarray) -> np.ndarray:
    """scores [N, K] float32: probability of instance k on the crop of its box in view n; 0 where not visible.

    probabilities [M, K] are the detector's on the crops, whose rows follow np.argwhere(visible):
    views in order, instances by id within a view."""
    pairs = np.argwhere(visible)
    scores = np.zeros(visible.shape, np.float32)
    scores[pairs[:, 0], pairs[:, 1]] = probabilities[np.arange(len(pairs)), pairs[:, 1]]
    return scores


def crop_accuracy(probabilities: np.ndarray, visible: np.ndarray, select: np.ndarray | None = None) -> float | None:
    """Top-1 accuracy over the visible crops, or those where `select[N, K]` holds; None if there are none."""
    pairs = np.argwhere(visible)
    keep = np.ones(len(pairs), bool) if select is None else select[pairs[:, 0], pairs[:, 1]]
    if not keep.any():
        return None
    return float((probabilities[keep].argmax(-1) == pairs[keep, 1]).mean())
