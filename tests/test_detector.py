"""The detector: a softmax classifier on frozen crop features learns separable crops; scores and errors."""

import json

import numpy as np
import pytest

from precompute.backbones import load_backbone
from precompute.detector import (DetectorConfig, DetectorError, at_temperature, crop_accuracy, object_crops,
                                 train_detector, true_class_scores)
from precompute.features import embed_in_batches

COLOURS = {1: (220, 40, 40), 2: (40, 200, 60), 5: (50, 70, 230), 7: (230, 220, 40)}  # instance id -> colour
NUM_CLASSES = 8


def synthetic_crops(rng, per_class):
    """Crops of coloured objects on a noisy background, at random places and sizes."""
    crops, labels = [], []
    for k, colour in COLOURS.items():
        for _ in range(per_class):
            crop = rng.uniform(0.2, 0.5, (32, 32, 3)).astype(np.float32)
            y0, x0 = rng.integers(0, 10, 2)
            h, w = rng.integers(14, 22, 2)
            crop[y0:y0 + h, x0:x0 + w] = np.clip(np.array(colour) / 255 + rng.normal(0, 0.05, (h, w, 3)), 0, 1)
            crops.append(crop)
            labels.append(k)
    return np.stack(crops), np.array(labels)


@pytest.mark.parametrize("hidden", [0, 32])
def test_classifier_learns_separable_crops_on_frozen_features(hidden):
    rng = np.random.default_rng(0)
    backbone = load_backbone("resnet18", seed=0)
    train_crops, train_labels = synthetic_crops(rng, 12)
    test_crops, test_labels = synthetic_crops(rng, 6)
    detector = train_detector(embed_in_batches(backbone, train_crops, 16)[0], train_labels, NUM_CLASSES,
                              DetectorConfig(hidden=hidden))
    probabilities = detector.probabilities(embed_in_batches(backbone, test_crops, 16)[0])
    assert probabilities.shape == (len(test_labels), NUM_CLASSES)
    np.testing.assert_allclose(probabilities.sum(-1), 1, rtol=1e-5)
    untrained = [k for k in range(NUM_CLASSES) if k not in COLOURS]
    assert (probabilities[:, untrained] == 0).all()  # background and unseen instances get nothing
    assert (probabilities.argmax(-1) == test_labels).mean() >= 0.95


def test_scores_follow_the_visible_pairs():
    visible = np.array([[False, True, False, True], [False, False, False, False], [False, False, True, False]])
    probabilities = np.array([[0, 0.7, 0.2, 0.1], [0, 0.1, 0.3, 0.6], [0, 0.5, 0.4, 0.1]], np.float32)
    scores = true_class_scores(probabilities, visible)
    np.testing.assert_allclose(scores, [[0, 0.7, 0, 0.6], [0, 0, 0, 0], [0, 0, 0.4, 0]])
    assert crop_accuracy(probabilities, visible) == pytest.approx(2 / 3)
    assert crop_accuracy(probabilities, visible, select=np.zeros_like(visible)) is None


def test_temperature_divides_the_logits():
    logits = np.array([[2.0, 0.5, -1.0, -np.inf], [0.0, 3.0, 1.0, -np.inf]])   # the last class untrained
    softmax = lambda x: np.exp(x - x.max(-1, keepdims=True)) / np.exp(x - x.max(-1, keepdims=True)).sum(-1, keepdims=True)
    probabilities = softmax(logits).astype(np.float32)
    np.testing.assert_array_equal(at_temperature(probabilities, 1.0), probabilities)
    for temperature in (0.5, 2.0, 4.0):
        np.testing.assert_allclose(at_temperature(probabilities, temperature), softmax(logits / temperature), rtol=1e-5)
    assert (at_temperature(probabilities, 3.0)[:, 3] == 0).all()
    assert at_temperature(probabilities, 3.0).max() < probabilities.max()        # less sure of every crop
    with pytest.raises(DetectorError, match="temperature 0"):
        at_temperature(probabilities, 0)


def test_object_images_errors(tmp_path):
    with pytest.raises(DetectorError, match="no object-image annotations"):
        object_crops(tmp_path, 32)
    (tmp_path / "annotations.json").write_text(json.dumps({"a/0.jpg": {"instance_id": 3}}))
    with pytest.raises(DetectorError, match="a/0.jpg"):
        object_crops(tmp_path, 32)
    (tmp_path / "annotations.json").write_text("{not json")
    with pytest.raises(DetectorError, match="malformed JSON"):
        object_crops(tmp_path, 32)
