"""Reader and writer of the public GERMS belief files (docs/decisions.md D2).

`{split}-{arm}.pickle` holds a pickled 5-tuple (x, p, y, t, obj2label): x float [N, C] per-frame
beliefs, p [N] wrist pose in servo ticks, y [N] labels, t [N] track ids, obj2label {name: label}. The
public files are Python 2 pickles (numpy arrays inside, str keys as bytes); they load with
encoding="bytes", and names are decoded as UTF-8, else latin-1. The reader validates and returns an
aodjax.envs.germs.TrackSet; C comes from x (the public DQL code hard-codes C = 136, the real GERMS
objects; the synthetic set has 24).

The writer writes protocol 2 with plain ndarrays reconstructed by `numpy.core.multiarray._reconstruct`,
the name numpy 1.x has (numpy 2 pickles name `numpy._core`, which numpy < 1.26 cannot import; numpy 2
reads the old name), so that numpy 1.x and 2.x, and Python 2, read the files.
"""

from __future__ import annotations

import os
import pickle
from pathlib import Path

import numpy as np

from aodjax.atomic import atomic_file
from aodjax.envs.germs import ARMS, PAD_POSE, TICKS_PER_TURN, TrackSet

SPLITS = ("train", "val", "test")
BELIEF_SUM_TOLERANCE = 1e-3


class GermsFormatError(ValueError):
    """A belief file that does not follow the public format; the message names the file and entry."""


def pickle_name(split: str, arm: str) -> str:
    return f"{split}-{arm}.pickle"


def _text(key) -> str:
    """A name as str: Python 2 pickles give bytes, UTF-8 or (a Python 2 str in any 8-bit code) latin-1."""
    if not isinstance(key, bytes):
        return str(key)
    try:
        return key.decode("utf-8")
    except UnicodeDecodeError:
        return key.decode("latin-1")


def _load_tuple(path: Path):
    try:
        with open(path, "rb") as f:
            data = pickle.load(f, encoding="bytes")
    except FileNotFoundError:
        raise GermsFormatError(f"{path}: file not found") from None
    except Exception as e:  # a truncated or foreign file: any unpickling error means the same to the user
        raise GermsFormatError(f"{path}: not a readable pickle ({type(e).__name__}: {e})") from None
    if not isinstance(data, (tuple, list)) or len(data) != 5:
        raise GermsFormatError(f"{path}: expected a 5-tuple (x, p, y, t, obj2label), "
                               f"got {type(data).__name__} of length {len(data) if hasattr(data, '__len__') else '?'}")
    return data


def read_germs_pickle(path: str | os.PathLike, arm: str | None = None,
                      obj2label: dict[str, int] | None = None) -> TrackSet:
    """Read and validate one belief file.

    arm: "left" | "right" (default: from the file name). obj2label: the train split's dictionary; the
    file's labels are remapped to it by object name (DataLoader.adapt_labels of the public code)."""
    path = Path(path)
    return _track_set(path, _load_tuple(path), arm, obj2label)


def _label_dict(names: dict, fail, entry: str) -> dict[str, int]:
    """{name: label} with str names (Python 2 pickles: bytes) and integer labels."""
    labels = {}
    for key, value in names.items():
        if isinstance(value, (bool, np.bool_)) or not isinstance(value, (int, np.integer)):
            fail(f"{entry}[{_text(key)!r}]", f"label {value!r} is not an integer")
        labels[_text(key)] = int(value)
    return labels


def _track_set(path: Path, data, arm: str | None, obj2label: dict | None) -> TrackSet:
    """read_germs_pickle on the unpickled 5-tuple of `path` (named in the errors)."""
    if arm is None:
        arm = path.stem.rsplit("-", 1)[-1]
    if arm not in ARMS:
        raise GermsFormatError(f"{path}: arm must be one of {ARMS}, not {arm!r}")
    x, p, y, t, file_dict = data

    def fail(entry: str, message: str):
        raise GermsFormatError(f"{path}: {entry}: {message}")

    x = np.asarray(x)
    if x.ndim != 2 or not np.issubdtype(x.dtype, np.number):
        fail("x", f"expected a numeric [N, C] array, got shape {x.shape} dtype {x.dtype}")
    n, num_classes = x.shape
    if n == 0:
        fail("x", "no frames (0 rows)")
    if num_classes < 2:   # one class leaves nothing to recognise (and no second belief for the margin)
        fail("x", f"expected a belief over at least 2 objects per row, got {num_classes} column(s)")
    arrays = {}
    for name, value in (("p", p), ("y", y), ("t", t)):
        value = np.asarray(value)
        if value.ndim == 2 and 1 in value.shape:   # column or row vectors, as numpy code often saves them
            value = value.reshape(-1)
        if value.shape != (n,):
            fail(name, f"length {value.shape} differs from x's {n} rows")
        if not np.issubdtype(value.dtype, np.number):
            fail(name, f"expected numbers, got dtype {value.dtype}")
        if not np.isfinite(value).all():
            fail(f"{name}[{int(np.flatnonzero(~np.isfinite(value))[0])}]", "not finite")
        arrays[name] = value
    p, y, t = arrays["p"], arrays["y"], arrays["t"]
    if not isinstance(file_dict, dict) or not file_dict:
        fail("obj2label", f"expected a non-empty dict name -> label, got {type(file_dict).__name__}")

    # obj2label: names (bytes keys in Python 2 pickles) to labels 0..C-1, one name per label
    names = _label_dict(file_dict, fail, "obj2label")
    labels_seen = sorted(names.values())
    if len(set(labels_seen)) != len(labels_seen):
        fail("obj2label", "two names share a label")
    if labels_seen[0] < 0 or labels_seen[-1] >= num_classes:
        fail("obj2label", f"labels must lie in 0..{num_classes - 1} (x has {num_classes} columns), "
                          f"got {labels_seen[0]}..{labels_seen[-1]}")
    if np.any(y != np.round(y)):
        fail(f"y[{int(np.flatnonzero(y != np.round(y))[0])}]", "not an integer label")
    y = y.astype(np.int64)
    unknown = ~np.isin(y, labels_seen)
    if unknown.any():
        i = int(np.flatnonzero(unknown)[0])
        fail(f"y[{i}]", f"label {y[i]} is not in obj2label")

    reference = names if obj2label is None else _label_dict(obj2label, fail, "the train split's obj2label")
    missing = sorted(set(names) - set(reference))
    if missing:
        fail("obj2label", f"object {missing[0]!r} is not in the train split's dictionary")
    if max(reference.values()) >= num_classes:
        fail("obj2label", f"the train dictionary has labels beyond x's {num_classes} columns")
    remap = np.full(num_classes, -1, np.int64)
    for name, label in names.items():
        remap[label] = reference[name]
    y = remap[y]
    class_names = [""] * num_classes
    for name, label in reference.items():
        class_names[label] = name

    # p: wrist poses, raw 12-bit servo counts
    if np.any(p != np.round(p)) or p.min() < 0 or p.max() >= TICKS_PER_TURN:
        bad = int(np.flatnonzero((p != np.round(p)) | (p < 0) | (p >= TICKS_PER_TURN))[0])
        fail(f"p[{bad}]", f"pose {p[bad]} is not a servo count in 0..{TICKS_PER_TURN - 1}")
    p = p.astype(np.int32)

    # x: belief rows, non-negative, summing to one
    x = x.astype(np.float32)
    bad_rows = ~np.isfinite(x).all(1) | (x < 0).any(1) | (np.abs(x.sum(1) - 1) > BELIEF_SUM_TOLERANCE)
    if bad_rows.any():
        i = int(np.flatnonzero(bad_rows)[0])
        fail(f"x[{i}]", f"not a belief (non-negative, sum 1): sum {x[i].sum():.4g}, min {x[i].min():.4g}")

    # tracks: one label each; frames sorted by pose
    track_ids, first, inverse = np.unique(t, return_index=True, return_inverse=True)
    track_labels = y[first]
    mixed = track_labels[inverse] != y
    if mixed.any():
        i = int(np.flatnonzero(mixed)[0])
        fail(f"t[{i}]", f"track {t[i]:g} holds two labels ({track_labels[inverse[i]]} and {y[i]})")
    lengths = np.bincount(inverse, minlength=len(track_ids)).astype(np.int32)
    num_frames = int(lengths.max())
    beliefs = np.zeros((len(track_ids), num_frames, num_classes), np.float32)
    poses = np.full((len(track_ids), num_frames), PAD_POSE, np.int32)
    rows = np.full((len(track_ids), num_frames), -1, np.int64)
    order = np.lexsort((np.arange(n), p, inverse))      # by track, then pose, then file order
    slot = np.arange(n) - np.repeat(np.cumsum(lengths) - lengths, lengths)
    track_of = inverse[order]
    beliefs[track_of, slot] = x[order]
    poses[track_of, slot] = p[order]
    rows[track_of, slot] = order
    return TrackSet(beliefs=beliefs, poses=poses, lengths=lengths, labels=track_labels.astype(np.int32),
                    arms=np.full(len(track_ids), ARMS.index(arm), np.int8),
                    track_ids=track_ids.astype(np.int64), rows=rows, class_names=tuple(class_names))


def read_germs(root: str | os.PathLike, arm: str, splits=SPLITS) -> dict[str, TrackSet]:
    """The splits of one arm from a folder of belief files, labels remapped to train-{arm}.pickle's dictionary."""
    root = Path(root)
    train_path = root / pickle_name("train", arm)
    train_data = _load_tuple(train_path)                      # unpickled once, also when train is not asked
    train = _track_set(train_path, train_data, arm, obj2label=None)   # validates its obj2label
    sets = {split: train if split == "train" else
            read_germs_pickle(root / pickle_name(split, arm), arm, obj2label=train_data[4]) for split in splits}
    for split, tracks in sets.items():
        if tracks.beliefs.shape[-1] != train.beliefs.shape[-1]:
            raise GermsFormatError(f"{root / pickle_name(split, arm)}: x: beliefs over {tracks.beliefs.shape[-1]} "
                                   f"objects, {train_path.name} has {train.beliefs.shape[-1]}")
    return sets


def read_belief_files(root: str | os.PathLike) -> dict[str, dict[str, TrackSet]]:
    """Every split of both arms of a belief folder, validated (`aodjax precompute --germs-beliefs`)."""
    return {arm: read_germs(root, arm) for arm in ARMS}


class _Numpy1Pickler(pickle._Pickler):
    """Pickler (protocol <= 2) that names numpy 2's `numpy._core` globals by their numpy 1.x name
    `numpy.core` (the same objects in numpy 2, through its compatibility module)."""

    def save_global(self, obj, name=None):
        module = getattr(obj, "__module__", None) or ""
        if module == "numpy._core" or module.startswith("numpy._core."):
            legacy = "numpy.core" + module[len("numpy._core"):]
            self.write(pickle.GLOBAL + f"{legacy}\n{name or obj.__qualname__}\n".encode("ascii"))
            self.memoize(obj)
            return
        super().save_global(obj, name)


def plain_array(values, dtype) -> np.ndarray:
    """A base-class, C-contiguous, native-order ndarray of `dtype` (no subclass, view or memmap)."""
    return np.array(np.asarray(values), dtype=np.dtype(dtype).newbyteorder("="), order="C", subok=False)


def write_germs_pickle(path: str | os.PathLike, x: np.ndarray, p: np.ndarray, y: np.ndarray, t: np.ndarray,
                       obj2label: dict[str, int]) -> Path:
    """Write (x, p, y, t, obj2label) in the public format, atomically: pickle protocol 2, plain ndarrays,
    readable by numpy 1.x and 2.x and by Python 2 (module docstring)."""
    path = Path(path)
    data = (plain_array(x, np.float32), plain_array(p, np.int32), plain_array(y, np.int32),
            plain_array(t, np.int32), {str(k): int(v) for k, v in obj2label.items()})
    with atomic_file(path) as f:
        _Numpy1Pickler(f, protocol=2).dump(data)
    return path
