"""Trained-on-synthetic backbone weights: trained in precompute on the object images' crops, recorded in
meta.json with their training and held-out accuracy; the options beside it stay."""

import numpy as np

from aodjax.bundle import load_avd_bundle
from precompute.pipeline import precompute_avd
from precompute.synthetic_backbone import SyntheticTraining
from test_features import SMALL, avd  # noqa: F401  (the tiny AVD root and its object images)

TINY_TRAINING = SyntheticTraining(steps=30, batch_size=8, train_size=16, calibration_crops=24)


def test_trained_on_synthetic_learns_the_objects_and_records_its_accuracies(avd, tmp_path):  # noqa: F811
    root, objects = avd
    precompute_avd(root, tmp_path / "trained", objects_root=objects, synthetic_training=TINY_TRAINING,
                   **{**SMALL, "weights": None})                  # the default: trained-on-synthetic
    precompute_avd(root, tmp_path / "seeded", objects_root=objects, **SMALL)   # SMALL: seeded-init
    trained, seeded = load_avd_bundle(tmp_path / "trained"), load_avd_bundle(tmp_path / "seeded")
    backbone = trained.meta["backbone"]
    assert backbone["weights"] == "trained-on-synthetic" and seeded.meta["backbone"]["weights"] == "seeded-init"
    record = backbone["training"]
    assert record["train_crops"] == 24 and record["config"]["steps"] == 30       # 3 objects x 4 images, mirrored
    assert record["train_accuracy"] >= 0.9                                       # three colours: separable
    assert 0.0 <= record["held_out_accuracy"] <= 1.0 and record["held_out_crops"] > 0
    assert "training" not in seeded.meta["backbone"]
    assert not np.array_equal(trained.features["rgb"], seeded.features["rgb"])
    assert np.isfinite(np.asarray(trained.features["rgb"], np.float32)).all()
