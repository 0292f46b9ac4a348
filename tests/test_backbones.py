"""Flax backbones against torchvision (committed fixture, no torch needed) and the importer's errors."""

import importlib.util
from pathlib import Path

import numpy as np
import pytest

from precompute.backbones import (BackboneError, backbone_from_variables, expected_tensors, import_state_dict,
                                  load_backbone, read_state_dict)

FIXTURES = Path(__file__).parent / "fixtures"
_spec = importlib.util.spec_from_file_location("make_backbone_fixture", FIXTURES / "make_backbone_fixture.py")
make_fixture = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(make_fixture)

# fp32 on both sides; differences come from summation order only.
RTOL, ATOL_FRACTION = 1e-4, 1e-5


@pytest.fixture(scope="module")
def reference():
    with np.load(FIXTURES / "backbones_torchvision.npz") as z:
        return {k: z[k] for k in z.files}


def seeded_weights_file(tmp_path, name, state=None, suffix=".npz"):
    state = make_fixture.seeded_state_dict(expected_tensors(name)) if state is None else state
    path = tmp_path / f"{name}{suffix}"
    if suffix == ".npz":
        np.savez(path, **state)
    else:
        from safetensors.numpy import save_file
        save_file(state, str(path))
    return path, state


@pytest.mark.parametrize("name", ["resnet18", "resnet50", "alexnet"])
def test_matches_torchvision(tmp_path, reference, name):
    state = make_fixture.seeded_state_dict(expected_tensors(name))
    assert make_fixture.weights_fingerprint(state) == pytest.approx(float(reference[f"{name}/fingerprint"]),
                                                                     rel=1e-12), \
        "NumPy's generator stream changed: regenerate the fixture (tests/fixtures/make_backbone_fixture.py)"
    if name == "resnet18":  # through a file once; the big ones stay in memory (AlexNet's file is 240 MB)
        path, _ = seeded_weights_file(tmp_path, name, state, suffix=".safetensors")
        backbone = load_backbone(name, weights=path)
        assert backbone.weights_label == path.name
    else:
        backbone = backbone_from_variables(name, import_state_dict(name, state), "fixture")
    outputs = ("embed", "logits", "layer2") if name == "resnet18" else ("embed", "logits")
    ours = dict(zip(outputs, backbone.outputs(reference["input"], outputs)))
    for key in outputs:
        theirs = reference[f"{name}/{key}"]
        assert ours[key].shape == theirs.shape, key
        np.testing.assert_allclose(ours[key], theirs, rtol=RTOL, atol=ATOL_FRACTION * np.abs(theirs).max(),
                                   err_msg=f"{name} {key}")


def test_seeded_init_is_seeded_and_bounded():
    images = np.random.default_rng(0).uniform(0, 1, (3, 64, 64, 3)).astype(np.float32)
    a, b, c = (load_backbone("resnet18", seed=s).outputs(images, ("embed", "layer2")) for s in (0, 0, 1))
    assert load_backbone("resnet18").weights_label == "seeded-init"
    np.testing.assert_array_equal(a[0], b[0])
    assert not np.allclose(a[0], c[0])
    assert a[1].shape == (3, 8, 8, 128)
    # calibrated BatchNorm keeps features O(1): far inside float16's range
    assert 0 < np.abs(a[0]).max() < 100 and np.abs(a[1]).max() < 100


def test_missing_extra_and_misshaped_tensors(tmp_path):
    state = make_fixture.seeded_state_dict(expected_tensors("resnet18"))
    missing = {k: v for k, v in state.items() if k != "layer3.1.bn2.running_var"}
    with pytest.raises(BackboneError, match=r"missing tensor 'layer3\.1\.bn2\.running_var'"):
        load_backbone("resnet18", seeded_weights_file(tmp_path, "resnet18", missing)[0])
    extra = {**state, "layer5.0.conv1.weight": np.zeros((1, 1, 1, 1), np.float32),
             "bn1.num_batches_tracked": np.zeros((), np.int64)}  # torchvision's counters are accepted
    with pytest.raises(BackboneError, match=r"unexpected tensor 'layer5\.0\.conv1\.weight'"):
        load_backbone("resnet18", seeded_weights_file(tmp_path, "resnet18", extra)[0])
    misshaped = {**state, "fc.weight": np.zeros((10, 512), np.float32)}
    with pytest.raises(BackboneError, match=r"tensor 'fc\.weight' has shape \(10, 512\), resnet18 expects \(1000, 512\)"):
        load_backbone("resnet18", seeded_weights_file(tmp_path, "resnet18", misshaped)[0])


def test_unreadable_weights_are_one_line_errors(tmp_path):
    truncated = tmp_path / "resnet18.safetensors"
    truncated.write_bytes(b"\x10\x00\x00\x00garbage")
    for path in (truncated, tmp_path / "absent.npz", tmp_path / "weights.bin"):
        if path.suffix == ".bin":
            path.write_bytes(b"")
        with pytest.raises(BackboneError) as error:
            read_state_dict(path)
        assert "\n" not in str(error.value) and str(path) in str(error.value)
    with pytest.raises(BackboneError, match="unknown backbone 'vgg16'"):
        load_backbone("vgg16")
    with pytest.raises(BackboneError, match="spatial map"):
        load_backbone("alexnet").spatial(np.zeros((1, 64, 64, 3), np.float32))
