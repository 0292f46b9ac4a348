"""aodjax.atomic: a target is either the previous one or the complete new one, never half, never debris."""

import os

import numpy as np
import pytest

from aodjax import atomic


class Interrupted(Exception):
    pass


def listing(folder):
    """Every path under folder, hidden ones too."""
    return sorted(str(p.relative_to(folder)) for p in folder.rglob("*"))


def test_atomic_file_is_complete_and_shared(tmp_path):
    target = tmp_path / "a.txt"
    atomic.write_text_atomic(target, "old")
    with pytest.raises(Interrupted), atomic.atomic_file(target) as f:
        f.write(b"half of the new")
        raise Interrupted
    assert target.read_text() == "old" and listing(tmp_path) == ["a.txt"]
    atomic.write_text_atomic(target, "new")
    assert target.read_text() == "new" and listing(tmp_path) == ["a.txt"]
    assert target.stat().st_mode & 0o777 == 0o644


def test_atomic_memmap_writes_the_array_or_nothing(tmp_path):
    target = tmp_path / "x.npy"
    expected = np.arange(24, dtype=np.float16).reshape(4, 6)
    with atomic.atomic_memmap(target, np.float16, (4, 6)) as array:
        assert not target.exists()       # filled under a temporary name
        for row in range(4):
            array[row] = expected[row]
    np.testing.assert_array_equal(np.load(target), expected)
    assert np.load(target).dtype == np.float16 and listing(tmp_path) == ["x.npy"]

    with pytest.raises(Interrupted), atomic.atomic_memmap(target, np.float16, (4, 6)) as array:
        array[:] = -1
        raise Interrupted
    np.testing.assert_array_equal(np.load(target), expected)    # the previous file, no temporary left
    assert listing(tmp_path) == ["x.npy"]


def test_atomic_directory_replaces_a_folder_or_leaves_it(tmp_path):
    target = tmp_path / "scan"
    with atomic.atomic_directory(target) as folder:
        (folder / "a").write_text("first")
        (folder / "sub").mkdir()
        (folder / "sub" / "b").write_text("first")
    assert listing(tmp_path) == ["scan", "scan/a", "scan/sub", "scan/sub/b"]
    assert target.stat().st_mode & 0o777 == 0o755

    with pytest.raises(Interrupted), atomic.atomic_directory(target) as folder:
        (folder / "a").write_text("second")
        raise Interrupted
    assert listing(tmp_path) == ["scan", "scan/a", "scan/sub", "scan/sub/b"]
    assert (target / "a").read_text() == "first"

    with atomic.atomic_directory(target) as folder:
        (folder / "c").write_text("second")
    assert listing(tmp_path) == ["scan", "scan/c"]       # replaced whole, nothing of the old one kept


def test_restore_directory_after_a_kill_between_the_renames(tmp_path, monkeypatch):
    target, new = tmp_path / "bundle", tmp_path / "new"
    target.mkdir()
    (target / "meta.json").write_text("old")
    new.mkdir()
    (new / "meta.json").write_text("new")
    real_replace, calls = os.replace, []

    def killed_at_the_second_rename(source, destination):
        calls.append(destination)
        if len(calls) == 2:
            raise KeyboardInterrupt
        real_replace(source, destination)

    monkeypatch.setattr(atomic.os, "replace", killed_at_the_second_rename)
    with pytest.raises(KeyboardInterrupt):
        atomic.replace_directory(new, target)
    monkeypatch.setattr(atomic.os, "replace", real_replace)
    assert not target.exists() and (tmp_path / ".bundle.old" / "meta.json").read_text() == "old"

    atomic.restore_directory(target)
    assert (target / "meta.json").read_text() == "old" and listing(tmp_path) == ["bundle", "bundle/meta.json",
                                                                                 "new", "new/meta.json"]
    atomic.restore_directory(target)                  # nothing aside: nothing to do
    atomic.replace_directory(new, target)
    assert listing(tmp_path) == ["bundle", "bundle/meta.json"] and (target / "meta.json").read_text() == "new"
