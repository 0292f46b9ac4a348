"""GERMS beliefs from frames: frozen CNN features of each frame's box crop, reduced by PCA fitted on the
training frames, and a softmax classifier over the objects whose output is the belief of every frame (the
paper's Fig. 6 softmax layer); its L2 penalty is chosen and its temperature fitted on validation frames.
Used by the synthetic GERMS build (precompute/synth/germs_build.py); nothing here depends on how the
frames were made."""

from __future__ import annotations

import math
from dataclasses import dataclass

import cv2
import numpy as np


@dataclass(frozen=True)
class BeliefConfig:
    augment: int = 2                    # extra copies of every training frame, each on a fresh background
    pca_dims: int = 256                 # fc7 (4096) -> the top principal components of the training frames
    l2_grid: tuple[float, ...] = (1e-4, 1e-3, 1e-2, 1e-1)   # softmax L2 penalties tried, best on val kept
    steps: int = 300                    # full-batch Adam steps of the softmax
    batch: int = 256                    # frames per AlexNet call


def box_crops(images: np.ndarray, boxes: np.ndarray, size: int, margin: float = 0.1) -> np.ndarray:
    """Square crops around each box (enlarged by `margin`), resized to size x size, float32 in [0, 1]."""
    n, height, width, _ = images.shape
    crops = np.empty((n, size, size, 3), np.float32)
    for i, (x0, y0, x1, y1) in enumerate(boxes):
        cx, cy, half = (x0 + x1) / 2, (y0 + y1) / 2, max(x1 - x0, y1 - y0) * (1 + margin) / 2
        a0, b0 = int(max(0, cx - half)), int(max(0, cy - half))
        a1, b1 = int(min(width, math.ceil(cx + half))), int(min(height, math.ceil(cy + half)))
        crops[i] = cv2.resize(images[i, b0:b1, a0:a1], (size, size), interpolation=cv2.INTER_AREA) / 255.0
    return crops


def principal_components(x: np.ndarray, dims: int, seed: int) -> tuple[np.ndarray, np.ndarray]:
    """(mean [D], components [D, dims]) of x by a randomised SVD (two power iterations)."""
    mean = x.mean(0)
    centred = x - mean
    rng = np.random.default_rng([seed, 17])
    basis = centred.T @ (centred @ rng.standard_normal((x.shape[1], dims + 16)).astype(np.float32))
    for _ in range(2):
        basis, _ = np.linalg.qr(basis)
        basis = centred.T @ (centred @ basis)
    basis, _ = np.linalg.qr(basis)
    _, _, vt = np.linalg.svd(centred @ basis, full_matrices=False)
    return mean, (basis @ vt.T)[:, :dims].astype(np.float32)


def train_softmax(features: np.ndarray, labels: np.ndarray, num_classes: int, steps: int = 300,
                  l2: float = 1e-3, seed: int = 0):
    """Softmax regression (the softmax layer of Fig. 6), full-batch Adam; returns features -> logits."""
    import jax
    import jax.numpy as jnp
    import optax

    x, y = jnp.asarray(features), jnp.asarray(labels)
    params = {"w": 0.01 * jax.random.normal(jax.random.key(seed), (x.shape[1], num_classes)),
              "b": jnp.zeros(num_classes)}
    optimiser = optax.adam(1e-2)

    def loss(p):
        logits = x @ p["w"] + p["b"]
        return optax.softmax_cross_entropy_with_integer_labels(logits, y).mean() + l2 * jnp.sum(p["w"] ** 2)

    @jax.jit
    def fit(params):
        def update(carry, _):
            p, opt = carry
            g = jax.grad(loss)(p)
            u, opt = optimiser.update(g, opt, p)
            return (optax.apply_updates(p, u), opt), None
        return jax.lax.scan(update, (params, optimiser.init(params)), None, length=steps)[0][0]

    params = jax.device_get(fit(params))
    return lambda f: f @ params["w"] + params["b"]


def fit_temperature(logits: np.ndarray, labels: np.ndarray) -> float:
    """The temperature that minimises the validation negative log-likelihood (grid search)."""
    def nll(t):
        z = logits / t
        z = z - z.max(1, keepdims=True)
        return float(-(z[np.arange(len(labels)), labels] - np.log(np.exp(z).sum(1))).mean())
    grid = np.exp(np.linspace(np.log(0.05), np.log(50), 200))
    return float(grid[np.argmin([nll(t) for t in grid])])


def softmax(z: np.ndarray) -> np.ndarray:
    z = z - z.max(1, keepdims=True)
    e = np.exp(z)
    return (e / e.sum(1, keepdims=True)).astype(np.float32)


def fit_beliefs(features: np.ndarray, labels: np.ndarray, train_x: np.ndarray, train_y: np.ndarray,
                val: np.ndarray, num_classes: int, settings: BeliefConfig, seed: int) -> tuple[np.ndarray, dict]:
    """(beliefs float32 [F, num_classes] of every frame, what was fitted): PCA of train_x (the training frames'
    features, with any augmented copies; labels train_y), a softmax per L2 penalty of settings.l2_grid, the
    one most accurate on the frames `val` kept (ties to the larger penalty), its temperature fitted there."""
    mean, components = principal_components(train_x, settings.pca_dims, seed)
    scale = float(((train_x - mean) @ components).std())
    project = lambda f: (f - mean) @ components / scale  # noqa: E731
    projected, train_projected = project(features), project(train_x)
    candidates = []
    for l2 in settings.l2_grid:
        classify = train_softmax(train_projected, train_y, num_classes, steps=settings.steps, l2=l2, seed=seed)
        logits = classify(projected)
        candidates.append((float((logits[val].argmax(1) == labels[val]).mean()), l2, logits))
    val_accuracy, l2, logits = max(candidates, key=lambda c: (c[0], c[1]))
    temperature = fit_temperature(logits[val], labels[val])
    return softmax(logits / temperature), {
        "pca_dims": settings.pca_dims, "l2": l2, "l2_grid": list(settings.l2_grid),
        "val_accuracy_per_l2": {str(c[1]): round(c[0], 4) for c in candidates}, "temperature": temperature}
