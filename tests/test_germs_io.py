"""The GERMS belief-file reader on small pickles written here, and its one-line errors."""

import importlib.util
import pickle
import pickletools
import re
import warnings
from pathlib import Path

import numpy as np
import pytest

from aodjax.envs.germs import PAD_POSE
from aodjax.germs_io import GermsFormatError, read_germs, read_germs_pickle, write_germs_pickle

FIXTURES = Path(__file__).parent / "fixtures"
_spec = importlib.util.spec_from_file_location("make_germs_fixtures", FIXTURES / "make_germs_fixtures.py")
germs_fixtures = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(germs_fixtures)
# the globals a numpy 1.x (and 2.x) pickle of plain arrays may name, and that both can import
NUMPY1_GLOBALS = {("numpy.core.multiarray", "_reconstruct"), ("numpy", "ndarray"), ("numpy", "dtype"),
                  ("_codecs", "encode")}


def small_split(rng, num_classes=4, tracks=((0, 5), (1, 3), (2, 4))):
    """(x, p, y, t) with tracks of the given (label, length), frames shuffled."""
    x, p, y, t = [], [], [], []
    for track_id, (label, length) in enumerate(tracks):
        x.append(rng.dirichlet(np.ones(num_classes), length))
        p.append(rng.choice(np.arange(100, 2100), length, replace=False))
        y += [label] * length
        t += [10 + track_id] * length
    x, p, y, t = np.concatenate(x), np.concatenate(p), np.array(y), np.array(t)
    shuffle = rng.permutation(len(y))
    return x[shuffle], p[shuffle], y[shuffle], t[shuffle]


def test_roundtrip_sorted_by_pose(tmp_path):
    rng = np.random.default_rng(0)
    x, p, y, t = small_split(rng)
    names = {"amoeba": 0, "bacterium": 1, "cancer": 2, "dust": 3}
    path = write_germs_pickle(tmp_path / "train-left.pickle", x, p, y, t, names)
    ts = read_germs_pickle(path)
    assert ts.num_tracks == 3 and ts.num_frames == len(y) and ts.num_classes == 4
    assert list(ts.lengths) == [5, 3, 4] and list(ts.labels) == [0, 1, 2] and set(ts.arms) == {0}
    assert ts.class_names == ("amoeba", "bacterium", "cancer", "dust")
    for k in range(3):
        n = ts.lengths[k]
        assert np.all(np.diff(ts.poses[k, :n]) >= 0) and np.all(ts.poses[k, n:] == PAD_POSE)
        np.testing.assert_array_equal(ts.poses[k, :n], p[ts.rows[k, :n]])
        np.testing.assert_allclose(ts.beliefs[k, :n], x[ts.rows[k, :n]], rtol=1e-6)


def pickle_globals(data: bytes) -> tuple[int, set]:
    """(protocol, {(module, name)}) of the GLOBAL opcodes of a protocol <= 3 pickle."""
    ops = list(pickletools.genops(data))
    protocol = ops[0][1] if ops[0][0].name == "PROTO" else 0
    assert not any(op.name == "STACK_GLOBAL" for op, _, _ in ops)
    return protocol, {tuple(arg.split(" ", 1)) for op, arg, _ in ops if op.name == "GLOBAL"}


@pytest.mark.parametrize("folder", ["germs_py2", "germs_numpy1"])
def test_reads_the_python2_and_numpy1_fixtures(folder):
    """A Python 2 pickle (bytes everywhere, a latin-1 name) and one numpy 1.x wrote (make_germs_fixtures.py)."""
    path = FIXTURES / folder / "train-left.pickle"
    protocol, names = pickle_globals(path.read_bytes())
    assert protocol == 2 and ("numpy.core.multiarray", "_reconstruct") in names
    x, p, y, t = germs_fixtures.content()
    ts = read_germs_pickle(path)
    assert ts.class_names == ("amoeba", "caf\xe9", "dust") and list(ts.labels) == [0, 2]
    assert list(ts.track_ids) == [7, 9] and list(ts.lengths) == [3, 2] and set(ts.arms) == {0}
    np.testing.assert_array_equal(ts.poses[0, :3], [100, 500, 900])
    np.testing.assert_array_equal(ts.poses[1, :2], [1500, 2000])
    np.testing.assert_array_equal(ts.beliefs[0, :3], x[[1, 2, 0]])
    np.testing.assert_array_equal(ts.beliefs[1, :2], x[[4, 3]])


def test_written_pickles_are_protocol_2_plain_arrays_that_numpy1_can_import(tmp_path):
    """The writer names only globals numpy 1.x has (no numpy._core, which numpy < 1.26 lacks), the arrays
    are plain base-class ndarrays, and numpy 2 reads the file back without a deprecation warning."""
    x, p, y, t = small_split(np.random.default_rng(3))
    big_endian = np.asarray(x, ">f8")[:, ::-1][:, ::-1]          # a non-native, non-contiguous view
    subclass = type("Subclass", (np.ndarray,), {})
    path = write_germs_pickle(tmp_path / "train-left.pickle", big_endian, np.repeat(p, 2)[::2].view(subclass), y, t,
                              {"amoeba": 0, "bacterium": 1, "cancer": 2, "dust": 3})
    protocol, names = pickle_globals(path.read_bytes())
    assert protocol == 2 and names <= NUMPY1_GLOBALS
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        with open(path, "rb") as f:
            loaded = pickle.load(f, encoding="bytes")
    assert [type(a) for a in loaded[:4]] == [np.ndarray] * 4
    assert [a.dtype.str for a in loaded[:4]] == ["<f4", "<i4", "<i4", "<i4"]
    assert all(a.flags.c_contiguous for a in loaded[:4]) and loaded[1].shape == (len(y),)
    np.testing.assert_array_equal(loaded[0], x.astype(np.float32))
    assert not list(tmp_path.glob(".*tmp*"))


def test_python2_bytes_keys_and_label_remapping(tmp_path):
    rng = np.random.default_rng(1)
    x, p, y, t = small_split(rng)
    train = {b"amoeba": 0, b"bacterium": 1, b"cancer": 2, b"dust": 3}
    with open(tmp_path / "train-right.pickle", "wb") as f:
        pickle.dump((x, p, y, t, train), f, protocol=2)
    # the test file numbers the same objects differently; labels 0, 1, 2 there = cancer, dust, amoeba
    test = {b"cancer": 0, b"dust": 1, b"amoeba": 2, b"bacterium": 3}
    with open(tmp_path / "test-right.pickle", "wb") as f:
        pickle.dump((x, p.astype(np.float64), y, t, test), f, protocol=2)
    sets = read_germs(tmp_path, "right", splits=("train", "test"))
    assert list(sets["train"].labels) == [0, 1, 2] and set(sets["train"].arms) == {1}
    assert list(sets["test"].labels) == [2, 3, 0]
    assert sets["test"].class_names == sets["train"].class_names


@pytest.mark.parametrize("corrupt, message", [
    (lambda d: d[:4], "5-tuple"),
    (lambda d: (d[0], d[1][:-1], *d[2:]), "p: length"),
    (lambda d: (d[0], np.where(np.arange(len(d[1])) == 2, 5000, d[1]), *d[2:]), "p[2]: pose 5000"),
    (lambda d: (d[0] * 2, *d[1:]), "x[0]: not a belief"),
    (lambda d: (d[0], d[1], np.where(np.arange(len(d[2])) == 1, 7, d[2]), *d[3:]), "y[1]: label 7"),
    (lambda d: (*d[:4], {"amoeba": 0, "bacterium": 0}), "two names share a label"),
    (lambda d: (d[0], d[1], np.where(np.arange(len(d[2])) == 0, 3, d[2]), d[3], d[4]), "holds two labels"),
])
def test_malformed_files_name_file_and_entry(tmp_path, corrupt, message):
    rng = np.random.default_rng(2)
    x, p, y, t = small_split(rng, tracks=((0, 4),))
    data = corrupt((x, p, y, t, {"amoeba": 0, "bacterium": 1, "cancer": 2, "dust": 3}))
    path = tmp_path / "val-left.pickle"
    with open(path, "wb") as f:
        pickle.dump(data, f, protocol=2)
    with pytest.raises(GermsFormatError, match=re.escape(message)) as err:
        read_germs_pickle(path)
    assert str(path) in str(err.value) and "\n" not in str(err.value)


def test_unknown_object_and_missing_file(tmp_path):
    rng = np.random.default_rng(3)
    x, p, y, t = small_split(rng, tracks=((0, 3),))
    path = write_germs_pickle(tmp_path / "test-left.pickle", x, p, y, t, {"zebra": 0, "b": 1, "c": 2, "d": 3})
    with pytest.raises(GermsFormatError, match="'zebra' is not in the train split"):
        read_germs_pickle(path, obj2label={"a": 0, "b": 1, "c": 2, "d": 3})
    with pytest.raises(GermsFormatError, match="file not found"):
        read_germs_pickle(tmp_path / "train-left.pickle")
    (tmp_path / "bad-left.pickle").write_bytes(b"not a pickle")
    with pytest.raises(GermsFormatError, match="not a readable pickle"):
        read_germs_pickle(tmp_path / "bad-left.pickle")


@pytest.mark.parametrize("corrupt, message", [
    (lambda d: (d[0][:0], d[1][:0], d[2][:0], d[3][:0], d[4]), "x: no frames (0 rows)"),
    (lambda d: (d[0][:, :1] / d[0][:, :1], *d[1:4], {"amoeba": 0}), "x: expected a belief over at least 2 objects"),
    (lambda d: (*d[:4], {"amoeba": "zero", "bacterium": 1, "cancer": 2, "dust": 3}),
     "obj2label['amoeba']: label 'zero' is not an integer"),
    (lambda d: (*d[:4], {b"amoeba": 0, b"bacterium": 1.5, b"cancer": 2, b"dust": 3}),
     "obj2label['bacterium']: label 1.5 is not an integer"),
])
def test_degenerate_files_name_file_and_entry(tmp_path, corrupt, message):
    rng = np.random.default_rng(4)
    x, p, y, t = small_split(rng, tracks=((0, 4),))
    path = tmp_path / "test-right.pickle"
    with open(path, "wb") as f:
        pickle.dump(corrupt((x, p, y, t, {"amoeba": 0, "bacterium": 1, "cancer": 2, "dust": 3})), f, protocol=2)
    with pytest.raises(GermsFormatError, match=re.escape(f"{path}: {message}")) as err:
        read_germs_pickle(path)
    assert "\n" not in str(err.value)


def test_read_germs_unpickles_each_file_once(tmp_path, monkeypatch):
    rng = np.random.default_rng(5)
    names = {"amoeba": 0, "bacterium": 1, "cancer": 2, "dust": 3}
    for split in ("train", "test"):
        write_germs_pickle(tmp_path / f"{split}-left.pickle", *small_split(rng), names)
    opened = []
    real_load = pickle.load
    monkeypatch.setattr(pickle, "load", lambda f, **kw: opened.append(Path(f.name).name) or real_load(f, **kw))
    sets = read_germs(tmp_path, "left", splits=("train", "test"))
    assert sorted(opened) == ["test-left.pickle", "train-left.pickle"]
    assert list(sets["train"].labels) == [0, 1, 2] == list(sets["test"].labels)
