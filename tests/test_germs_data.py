"""The GERMS experiments' data folder: real belief files are read, never overwritten by a synthetic build."""

import hashlib

import numpy as np
import pytest

from aodjax.config import ConfigError
from experiments.germs.runners import load_data
from experiments.germs.settings import DataSettings
from aodjax.germs_io import write_germs_pickle
from precompute.synth.germs_build import BUILD_MARKER, NotASyntheticFolder, claim_beliefs_folder

NAMES = {"amoeba": 0, "bacterium": 1, "cancer": 2}


def real_folder(root):
    """A folder as the public GERMS one: train and test belief files of the left arm, no meta.json."""
    rng = np.random.default_rng(0)
    for split in ("train", "test"):
        x = rng.dirichlet(np.ones(3), 6)
        write_germs_pickle(root / f"{split}-left.pickle", x, np.arange(6) * 300 + 100, np.repeat([0, 1], 3),
                           np.repeat([7, 8], 3), NAMES)
    return {p.name: hashlib.sha256(p.read_bytes()).hexdigest() for p in root.iterdir()}


def test_synthetic_true_on_real_files_is_a_one_line_error_and_writes_nothing(tmp_path):
    before = real_folder(tmp_path / "real")
    settings = DataSettings(beliefs=str(tmp_path / "real"), synthetic=True, frames=str(tmp_path / "frames"),
                            arms=("left",))
    with pytest.raises(ConfigError, match=r"germs_x\.toml: \[data\]: beliefs = .* set synthetic = false") as err:
        load_data(settings, "left", "germs_x.toml: [data]")
    assert "\n" not in str(err.value)
    after = {p.name: hashlib.sha256(p.read_bytes()).hexdigest() for p in (tmp_path / "real").iterdir()}
    assert after == before                              # same files, same bytes, no marker added
    assert not (tmp_path / "frames").exists()           # refused before any rendering


def test_synthetic_false_reads_real_files_as_given(tmp_path):
    before = real_folder(tmp_path / "real")
    settings = DataSettings(beliefs=str(tmp_path / "real"), synthetic=False, arms=("left",))
    train, test, dataset = load_data(settings, "left", "germs_x.toml: [data]")
    assert train.num_tracks == 2 and test.num_frames == 6 and train.class_names == ("amoeba", "bacterium", "cancer")
    assert dataset["synthetic"] is False and dataset["summary"] == "given belief files"
    assert {p.name for p in (tmp_path / "real").iterdir()} == set(before)


def test_claim_accepts_empty_and_own_folders_only(tmp_path):
    claim_beliefs_folder(tmp_path / "new")                   # a folder that does not exist yet
    write_germs_pickle(tmp_path / "new" / "train-left.pickle", np.eye(3), np.arange(3), np.arange(3),
                       np.zeros(3), NAMES)
    claim_beliefs_folder(tmp_path / "new")                   # its own build: may be rebuilt
    real_folder(tmp_path / "real")
    with pytest.raises(NotASyntheticFolder, match="holds belief files .test-left.pickle"):
        claim_beliefs_folder(tmp_path / "real")
    assert not (tmp_path / "real" / BUILD_MARKER).exists()
