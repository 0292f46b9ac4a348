"""The bad-input matrix: every case runs the `aodjax` command in-process on a tiny fixture and must end in
exit status 2 with one line on stderr naming the file or key at fault, leaving every earlier output (a
good bundle, results, checkpoints, a merged file, a report) exactly as it was and no debris beside it."""

import dataclasses
import hashlib
import json
import pickle
import shutil
from pathlib import Path

import numpy as np
import pytest
import scipy.io

from aodjax.config import load_config
from aodjax.germs_io import write_germs_pickle
from aodjax.results import row, write_experiment
from experiments import cli
from experiments.run import IDENTITY_FILE, check_config, run_identity
from precompute.avd_io import IMAGE_STRUCTS_FILE
from precompute.backbones import expected_tensors
from precompute.pipeline import precompute_avd
from test_features import SMALL, write_tiny_avd

GOOD_CONFIG = ('[experiment]\nname = "toy"\npaper = "TAM"\nrunner = "table3"\n[run]\nseeds = 3\n'
               '[data]\nbundle = "{bundle}"\n')
GERMS_CONFIG = ('[experiment]\nname = "g"\npaper = "GERMS"\nrunner = "fig7"\n[run]\nseeds = 2\n'
                '[dql]\niterations = 2\nnum_chunks = 1\nbatch_size = 2\nhidden = 8\neval_steps = 3\n'
                '[data]\nbeliefs = "{beliefs}"\nsynthetic = false\n')
HISTORY_CONFIG = '[experiment]\nname = "h"\npaper = "history"\nrunner = "tune"\n[data]\nbundle = "{bundle}"\n'


def run_cli(argv, capsys) -> str:
    code = cli.main([str(a) for a in argv])
    lines = [line for line in capsys.readouterr().err.replace("\r", "\n").splitlines()
             if line.strip() and "%|" not in line]          # progress bars aside
    assert code == 2, lines
    assert len(lines) == 1 and lines[0].startswith("aodjax "), lines
    return lines[0]


def snapshot(folder: Path) -> dict:
    """Every file and folder under folder (hidden ones too) with its sha256: what a failed command must not
    change, add to or leave beside."""
    return {str(p.relative_to(folder)): hashlib.sha256(p.read_bytes()).hexdigest() if p.is_file() else "dir"
            for p in sorted(folder.rglob("*"))}


def _write(path, content):
    path.parent.mkdir(parents=True, exist_ok=True)
    (path.write_bytes if isinstance(content, bytes) else path.write_text)(content)
    return path


@pytest.fixture(scope="module")
def good(tmp_path_factory):
    """A tiny AVD root, its object images and a complete bundle (built once), for the cases to break."""
    base = tmp_path_factory.mktemp("good")
    root, objects = write_tiny_avd(base)
    precompute_avd(root, base / "bundles" / "avd", objects_root=objects, **SMALL)
    return base


@pytest.fixture
def work(good, tmp_path):
    """A private copy of the good fixture: a case breaks its own copy only."""
    shutil.copytree(good, tmp_path / "w")
    return tmp_path / "w"


# ------------------------------------------------------------------------------------ precompute: AVD
def _scan(w):
    return w / "avd" / "Home_001_1"


def _mat_with_nan(w, field):
    path = _scan(w) / IMAGE_STRUCTS_FILE
    mat = scipy.io.loadmat(str(path))
    mat["image_structs"][0][2][field] = np.full((3, 1), np.nan)
    scipy.io.savemat(str(path), {"image_structs": mat["image_structs"], "scale": mat["scale"]})


def _edit_annotations(w, change):
    path = _scan(w) / "annotations.json"
    annotations = json.loads(path.read_text())
    change(annotations, sorted(annotations)[1])
    path.write_text(json.dumps(annotations))


def _truncate_file(path: Path, keep: int):
    path.write_bytes(path.read_bytes()[:keep])


AVD_CASES = {
    "missing AVD root": (lambda w: shutil.rmtree(w / "avd"), "--avd-root"),
    "binary annotations.json": (lambda w: (_scan(w) / "annotations.json").write_bytes(b"\xff\xfe\x00\x01"),
                                "annotations.json"),
    "malformed annotations.json": (lambda w: (_scan(w) / "annotations.json").write_text("{"), "annotations.json"),
    "binary instance map": (lambda w: (w / "avd" / "instance_id_map.txt").write_bytes(b"\x80\x81"),
                            "instance_id_map.txt"),
    "instance map with a gap": (lambda w: (w / "avd" / "instance_id_map.txt").write_text("background 0\nred_cup 3\n"),
                                "instance_id_map.txt"),
    "unknown present instance": (lambda w: (_scan(w) / "present_instance_names.txt").write_text("unicorn\n"),
                                 "present_instance_names.txt"),
    "missing .mat": (lambda w: (_scan(w) / IMAGE_STRUCTS_FILE).unlink(), IMAGE_STRUCTS_FILE),
    "truncated .mat": (lambda w: (_scan(w) / IMAGE_STRUCTS_FILE).write_bytes(b"MATLAB 5.0"), IMAGE_STRUCTS_FILE),
    "NaN world_pos in the .mat": (lambda w: _mat_with_nan(w, "world_pos"), "world_pos"),
    "NaN direction in the .mat": (lambda w: _mat_with_nan(w, "direction"), "direction"),
    "missing depth image": (lambda w: next((_scan(w) / "high_res_depth").iterdir()).unlink(), "high_res_depth"),
    "corrupt JPEG": (lambda w: _truncate_file(sorted((_scan(w) / "jpg_rgb").iterdir())[3], 200), ".jpg"),
    "box outside the image": (lambda w: _edit_annotations(w, lambda a, n: a[n]["bounding_boxes"].append(
        [0, 0, 999, 10, 1, 3])), "bounding_boxes"),
    "unknown instance id": (lambda w: _edit_annotations(w, lambda a, n: a[n]["bounding_boxes"].append(
        [0, 0, 5, 5, 77, 3])), "instance id 77"),
    "move to a missing image": (lambda w: _edit_annotations(w, lambda a, n: a[n].update(
        rotate_cw="000119999990101.jpg")), "rotate_cw"),
    "binary object annotations": (lambda w: (w / "objects" / "annotations.json").write_bytes(b"\xff"),
                                  "objects/annotations.json"),
    "object annotation without box": (lambda w: (w / "objects" / "annotations.json").write_text(
        '{"object1/0.jpg": {"instance_id": 1}}'), "object1/0.jpg"),
}


def precompute_args(w, *extra, objects=True, bundle=None, image_size=32, weights="seeded-init"):
    """precompute of the work copy's AVD root into its bundle, with the good bundle's settings."""
    return ["precompute", "--avd-root", w / "avd", *(["--objects-root", w / "objects"] if objects else []),
            "--bundle", bundle or w / "bundles" / "avd", "--backbone", "resnet18", "--image-size", image_size,
            "--weights", weights, *extra]


IMAGE_CASES = ("missing depth image", "corrupt JPEG")   # found by the integrity pass, listed beside the bundle


@pytest.mark.parametrize("case", AVD_CASES)
def test_bad_avd_input_keeps_the_good_bundle(work, capsys, case):
    breaks, named = AVD_CASES[case]
    before = snapshot(work / "bundles")
    breaks(work)
    err = run_cli(precompute_args(work, "--skip-germs", "--force"), capsys)
    assert named in err
    after = snapshot(work / "bundles")
    bad_files = after.pop("avd.bad-files.txt", None)
    assert after == before      # the previous bundle untouched, nothing else beside it
    assert (bad_files is not None) == (case in IMAGE_CASES)
    assert bad_files is None or str(work / "bundles" / "avd.bad-files.txt") in err


def _state_dict(drop=(), **change):
    state = {k: np.ones(shape, np.float32) for k, shape in expected_tensors("resnet18").items() if k not in drop}
    return {**state, **change}


WEIGHT_CASES = {   # the weights file (None: absent, bytes: its content, dict: tensors of an .npz), named
    "missing weights file": ("nowhere.npz", None, "nowhere.npz"),
    "unknown suffix": ("weights.bin", b"x", "weights.bin"),
    "wrong-shape tensor": ("w.npz", _state_dict(**{"conv1.weight": np.ones((64, 3, 3, 3), np.float32)}),
                           "conv1.weight"),
    "NaN in a tensor": ("w.npz", _state_dict(**{"layer1.0.conv1.weight": np.full((64, 64, 3, 3), np.nan,
                                                                                 np.float32)}),
                        "layer1.0.conv1.weight"),
    "missing tensor": ("w.npz", _state_dict(drop=("fc.bias",)), "fc.bias"),
}


@pytest.mark.parametrize("case", WEIGHT_CASES)
def test_bad_weights_keep_the_good_bundle(work, capsys, case):
    name, content, named = WEIGHT_CASES[case]
    weights = work / name
    if isinstance(content, bytes):
        weights.write_bytes(content)
    elif content is not None:
        np.savez(weights, **content)
    before = snapshot(work / "bundles")
    err = run_cli(precompute_args(work, "--skip-germs", "--force", weights=weights), capsys)
    assert named in err
    assert snapshot(work / "bundles") == before


PRECOMPUTE_FLAG_CASES = {   # (argv of the work copy, named)
    "--bundle is a file": (lambda w: precompute_args(w, "--skip-germs", "--force",
                                                     bundle=_write(w / "bundles" / "file", "mine")), "--bundle"),
    "--bundle holds a foreign file": (lambda w: (_write(w / "bundles" / "avd" / "notes.txt", "mine"),
                                                 precompute_args(w, "--skip-germs", "--force"))[1], "notes.txt"),
    "unknown --detector-train-scans": (lambda w: precompute_args(
        w, "--skip-germs", "--force", "--detector-train-scans", "Home_999_1"), "Home_999_1"),
    "trained-on-synthetic without --objects-root": (lambda w: precompute_args(
        w, "--skip-germs", "--force", "--detector-train-scans", "Home_001_1", objects=False,
        weights="trained-on-synthetic"), "--objects-root"),
    "--objects-root without --avd-root": (lambda w: ["precompute", "--objects-root", w / "objects", "--skip-germs"],
                                          "--objects-root"),
    "--image-size 16": (lambda w: precompute_args(w, "--skip-germs", "--force", image_size=16), "--image-size 16"),
    "--workers 0": (lambda w: precompute_args(w, "--skip-germs", "--force", "--workers", "0"), "--workers 0"),
}


@pytest.mark.parametrize("case", PRECOMPUTE_FLAG_CASES)
def test_bad_precompute_flags_keep_the_good_bundle(work, capsys, monkeypatch, case):
    """Refused before any rendering: the synthetic data folders point into the work copy, and stay absent."""
    monkeypatch.setattr(cli, "DATA_PATHS", cli.DataPaths(work / "synthetic"))
    make, named = PRECOMPUTE_FLAG_CASES[case]
    argv = make(work)
    before = snapshot(work)
    err = run_cli(argv, capsys)
    assert named in err
    assert snapshot(work) == before


# ---------------------------------------------------------------------------------- precompute and train: GERMS
def _beliefs(folder: Path, x=None, obj2label=None):
    rng = np.random.default_rng(0)
    for split in ("train", "val", "test"):
        for arm in ("left", "right"):
            write_germs_pickle(folder / f"{split}-{arm}.pickle", rng.dirichlet(np.ones(3), 12) if x is None else x,
                               np.arange(12) * 300, np.repeat([0, 1, 2], 4), np.repeat([0, 1, 2], 4),
                               obj2label or {"a": 0, "b": 1, "c": 2})


GERMS_CASES = {   # breaks the belief folder, named, the commands that read the broken file
    "missing folder": (lambda f: shutil.rmtree(f), "beliefs", ("precompute", "train")),
    "truncated pickle": (lambda f: _truncate_file(f / "train-right.pickle", 30), "train-right.pickle",
                         ("precompute", "train")),
    "truncated validation pickle": (lambda f: _truncate_file(f / "val-left.pickle", 30), "val-left.pickle",
                                    ("precompute",)),
    "not a 5-tuple": (lambda f: (f / "test-right.pickle").write_bytes(pickle.dumps([1, 2])), "test-right.pickle",
                      ("precompute", "train")),
    "NaN belief": (lambda f: _beliefs(f, x=np.full((12, 3), np.nan)), "x[0]", ("precompute", "train")),
    "label beyond the classes": (lambda f: _beliefs(f, obj2label={"a": 0, "b": 1, "c": 7}), "obj2label",
                                 ("precompute", "train")),
    "test beliefs over more objects than train": (lambda f: write_germs_pickle(
        f / "test-left.pickle", np.full((4, 4), 0.25), np.arange(4) * 300, np.arange(4), np.zeros(4),
        {"a": 0, "b": 1, "c": 2, "d": 3}), "test-left.pickle", ("precompute", "train")),
}
GERMS_RUNS = [(case, command) for case, (_, _, commands) in GERMS_CASES.items() for command in commands]


@pytest.mark.parametrize("case, command", GERMS_RUNS)
def test_bad_germs_beliefs(work, capsys, case, command):
    """precompute checks every split of both arms (its AVD bundle is complete: not rebuilt); train reads
    every arm's train and test files before the first arm trains."""
    breaks, named, _ = GERMS_CASES[case]
    folder = work / "beliefs"
    _beliefs(folder)
    breaks(folder)
    _write(work / "results" / "g.json", '{"earlier": true}')
    config = _write(work / "g.toml", GERMS_CONFIG.format(beliefs=folder))
    before = snapshot(work)
    argv = precompute_args(work, "--germs-beliefs", folder) if command == "precompute" else \
        ["train", config, "--out", work / "results", "--checkpoints", work / "ck"]
    err = run_cli(argv, capsys)
    assert named in err
    assert snapshot(work) == before


# ------------------------------------------------------------------------------- train: configs and CLI flags
def _with_data(**keys):
    return GOOD_CONFIG + "".join(f"{key} = {json.dumps(value)}\n" for key, value in keys.items())


CONFIG_CASES = {
    "not TOML": ("[experiment\n", "not valid TOML"),
    "binary file": (b"\xff\xfe\x00", "not UTF-8"),
    "no [experiment]": ('[run]\nseeds = 2\n', "[experiment]"),
    "unknown paper": (GOOD_CONFIG.replace('"TAM"', '"DQN"'), "paper"),
    "unknown runner": (GOOD_CONFIG.replace('"table3"', '"table99"'), "runner"),
    "unknown [run] key": (GOOD_CONFIG.replace("seeds = 3", "sedes = 3"), "sedes"),
    "seeds = 0": (GOOD_CONFIG.replace("seeds = 3", "seeds = 0"), "seeds"),
    "seeds = true": (GOOD_CONFIG.replace("seeds = 3", "seeds = true"), "seeds"),
    "base_seed as text": (GOOD_CONFIG.replace("seeds = 3", 'seeds = 3\nbase_seed = "zero"'), "base_seed"),
    "checkpoint_every = 0": (GOOD_CONFIG.replace("seeds = 3", "seeds = 3\ncheckpoint_every = 0"), "checkpoint_every"),
    "unknown [agent] key": (GOOD_CONFIG + "[agent]\nmemroy_size = 5000\n", "memroy_size"),
    "memory_size < batch_size": (GOOD_CONFIG + "[agent]\nbatch_size = 64\nmemory_size = 32\n", "memory_size = 32"),
    "train and test scans overlap": (_with_data(train_scans=["Home_001_1", "Home_002_1"],
                                                test_scans=["Home_002_1"]), "allow_overlap"),
    "no test scans": (_with_data(test_scans=[]), "test_scans"),
    "allow_overlap as text": (_with_data(allow_overlap="yes"), "allow_overlap"),
    "GERMS: unknown table": (GERMS_CONFIG + "[hparms]\nlr = 0.1\n", "hparms"),
    "history: impossible [tune] value": (HISTORY_CONFIG + "[tune]\nvalidation_count = 9\n", "validation_count"),
}


def _earlier_outputs(base: Path) -> tuple[Path, Path]:
    """Results and checkpoints of an earlier run of every config name used here, for a case to keep."""
    results, checkpoints = base / "results", base / "ck"
    for name in ("toy", "g", "h"):
        _write(results / f"{name}.json", '{"earlier": true}')
        _write(checkpoints / name / IDENTITY_FILE, '{"earlier": true}')
    return results, checkpoints


@pytest.mark.parametrize("case", CONFIG_CASES)
def test_bad_config_before_any_data(tmp_path, capsys, case):
    """The bundle and belief folder of the config do not exist: the config is refused before any is read."""
    text, named = CONFIG_CASES[case]
    config = tmp_path / "exp.toml"
    config.write_bytes(text if isinstance(text, bytes) else
                       text.format(bundle=tmp_path / "no-bundle", beliefs=tmp_path / "no-beliefs").encode())
    results, checkpoints = _earlier_outputs(tmp_path)
    before = snapshot(tmp_path)
    err = run_cli(["train", config, "--out", results, "--checkpoints", checkpoints], capsys)
    assert named in err and "exp.toml" in err
    assert snapshot(tmp_path) == before


def test_allow_overlap_admits_shared_scans(tmp_path):
    config = _write(tmp_path / "exp.toml", _with_data(train_scans=["Home_001_1"], test_scans=["Home_001_1"],
                                                      allow_overlap=True).format(bundle=tmp_path))
    data = check_config(load_config(config)).data
    assert data.allow_overlap and data.train_scans == data.test_scans == ("Home_001_1",)


FLAG_CASES = {
    "--seeds 0": (["train", "--seeds", "0"], "--seeds 0"),
    "--slice beyond the seeds": (["sweep", "--slice", "4/5"], "--slice 4/5"),
    "--slice not i/n": (["sweep", "--slice", "a/b"], "--slice"),
    "--slice i >= n": (["sweep", "--slice", "3/3"], "--slice"),
    "missing config": (["train"], "no such config file"),
    "--out is a file": (["train", "--out", "file"], "--out"),
    "--checkpoints under a file": (["train", "--checkpoints", "file/ck"], "--checkpoints"),
}


@pytest.mark.parametrize("case", FLAG_CASES)
def test_bad_flag_before_any_work(tmp_path, capsys, case):
    """Refused before any data is read or built: the config's bundle does not even exist."""
    argv, named = FLAG_CASES[case]
    config = tmp_path / ("exp.toml" if case != "missing config" else "absent.toml")
    if case != "missing config":
        config.write_text(GOOD_CONFIG.format(bundle=tmp_path / "no-bundle"))
    _write(tmp_path / "file", "mine")
    results, checkpoints = _earlier_outputs(tmp_path)
    flags = [str(tmp_path / a) if a.startswith("file") else a for a in argv[1:]]
    before = snapshot(tmp_path)
    err = run_cli([argv[0], config, "--out", results, "--checkpoints", checkpoints, *flags], capsys)
    assert named in err
    assert snapshot(tmp_path) == before


def _identity_of(config_text: str, folder: Path) -> str:
    """identity.json of a run of config_text, as train writes it (experiments.run.run_config)."""
    cfg = load_config(_write(folder / "other.toml", config_text))
    settings = cfg.pop("run")
    return json.dumps(run_identity({**cfg, "run": dataclasses.asdict(settings)}))


RESUME_CASES = {   # (command, identity.json in the checkpoints of toy: None = no checkpoints, named)
    "--resume on another run's checkpoints": (
        ["train", "--resume"], lambda f: _identity_of(GOOD_CONFIG.format(bundle=f / "no-bundle") +
                                                      "[hparams]\nlr = 0.5\n", f), "[hparams] lr: 0.5"),
    "--resume on checkpoints without identity": (["sweep", "--resume"], lambda f: "", IDENTITY_FILE),
    "eval after a training setting changed": (
        ["eval"], lambda f: _identity_of(GOOD_CONFIG.format(bundle=f / "no-bundle").replace(
            "[data]", "[agent]\nhidden = 32\n[data]"), f), "[agent] hidden: 32"),
    "eval without checkpoints": (["eval"], None, "no checkpoints to evaluate"),
}


@pytest.mark.parametrize("case", RESUME_CASES)
def test_resume_and_eval_refuse_other_checkpoints(tmp_path, capsys, case):
    argv, identity, named = RESUME_CASES[case]
    config = _write(tmp_path / "exp.toml", GOOD_CONFIG.format(bundle=tmp_path / "no-bundle"))
    results, checkpoints = _earlier_outputs(tmp_path)
    shutil.rmtree(checkpoints / "toy")
    if identity is not None:
        _write(checkpoints / "toy" / "methods" / "0" / "state", b"\x00")    # a checkpoint's files
        text = identity(tmp_path)
        if text:
            _write(checkpoints / "toy" / IDENTITY_FILE, text)
    before = snapshot(tmp_path)
    err = run_cli([argv[0], config, *argv[1:], "--out", results, "--checkpoints", checkpoints], capsys)
    assert named in err
    assert snapshot(tmp_path) == before


DAMAGED_BUNDLE_CASES = {   # (breaks the bundle of the work copy, [data] of the TAM config, named)
    "NaN in the view features": (lambda b: _nan_in(b / "features_rgb_resnet18.npy"), {}, "view 2"),
    "truncated graph": (lambda b: _truncate_file(b / "graph.npz", 100), {}, "graph.npz"),
    "no meta.json": (lambda b: (b / "meta.json").unlink(), {}, "no meta.json"),
    "test scan not in the bundle": (lambda b: None, {"train_scans": ["Home_001_1"], "test_scans": ["Home_009_9"]},
                                    "Home_009_9"),
}


def _nan_in(path: Path):
    array = np.load(path)
    array[2, 5] = np.nan
    np.save(path, array)


@pytest.mark.parametrize("case", DAMAGED_BUNDLE_CASES)
def test_train_on_a_damaged_bundle(work, capsys, case):
    breaks, data, named = DAMAGED_BUNDLE_CASES[case]
    bundle = work / "bundles" / "avd"
    breaks(bundle)
    config = _write(work / "exp.toml", _with_data(**data).format(bundle=bundle))
    _earlier_outputs(work)
    before = snapshot(work)
    err = run_cli(["train", config, "--out", work / "results", "--checkpoints", work / "ck"], capsys)
    assert named in err
    assert snapshot(work) == before


# ------------------------------------------------------------------------------------------ merge, report
def _slice(folder, index, count, values, **extra):
    return write_experiment(f"toy.slice-{index}-of-{count}", {"paper": "TAM", "seeds": len(values),
                            "rows": [row("TAM", "SR", values, scan="average")], **extra}, folder)


def _truncate(path):
    path.write_text(path.read_text()[:40])
    return path


MERGE_CASES = {
    "the same slice twice": (lambda f: [_slice(f, 0, 2, [0.5]), _slice(f, 0, 2, [0.5]), _slice(f, 1, 2, [0.7])],
                             "given twice"),
    "overlapping slicings": (lambda f: [_slice(f, 0, 2, [0.5]), _slice(f / "b", 0, 3, [0.5])], "in 3 parts"),
    "an incomplete set": (lambda f: [_slice(f, 0, 3, [0.5]), _slice(f, 2, 3, [0.7])], "slice 1/3"),
    "slices of different runs": (lambda f: [_slice(f, 0, 2, [0.5], fingerprint={"lr": 0.1}),
                                            _slice(f, 1, 2, [0.7], fingerprint={"lr": 0.5})], "fingerprint"),
    "a truncated file": (lambda f: [_slice(f, 0, 2, [0.5]), _truncate(_slice(f, 1, 2, [0.7]))], "slice-1-of-2"),
    "not a results file": (lambda f: [_slice(f, 0, 2, [0.5]), _write(f / "x.json", "[1, 2]")], "x.json"),
    "not a slice": (lambda f: [_write(f / "toy.json", json.dumps({"experiment": "toy", "rows": []}))], "toy.json"),
    "binary file": (lambda f: [_slice(f, 0, 2, [0.5]), _write(f / "y.json", b"\x89PNG")], "y.json"),
    "a row without per_seed": (lambda f: [_slice(f, 0, 2, [0.5]), _write(f / "z.json", json.dumps(
        {"experiment": "toy.slice-1-of-2", "rows": [{"method": "TAM", "metric": "SR", "mean": 1, "ci95": 0,
                                                     "n": 1}]}))], "per_seed"),
}


@pytest.mark.parametrize("case", MERGE_CASES)
def test_bad_merge(tmp_path, capsys, case):
    make, named = MERGE_CASES[case]
    files = make(tmp_path)
    out = _write(tmp_path / "merged.json", '{"earlier": true}')
    before = snapshot(tmp_path)
    err = run_cli(["merge", *files, "--output", out], capsys)
    assert named in err
    assert snapshot(tmp_path) == before


def test_allow_partial_labels_the_merge(tmp_path):
    files = [_slice(tmp_path, 0, 3, [0.5, 0.6]), _slice(tmp_path, 2, 3, [0.7])]
    assert cli.main(["merge", *map(str, files), "--output", str(tmp_path / "toy.json"), "--allow-partial"]) == 0
    merged = json.loads((tmp_path / "toy.json").read_text())
    assert merged["partial"] == {"slices": [0, 2], "of": 3} and merged["rows"][0]["per_seed"] == [0.5, 0.6, 0.7]


REPORT_CASES = {
    "a truncated results file": ("tam_table3.json", '{"experiment": "tam_table3", "rows": [', "tam_table3.json"),
    "a binary results file": ("history_table1.json", b"\x00\xff", "history_table1.json"),
    "a results file without rows": ("germs_fig7.json", '{"experiment": "germs_fig7"}', "germs_fig7.json"),
    "a corrupt bench file": ("bench.json", "{", "bench.json"),
}


@pytest.mark.parametrize("case", REPORT_CASES)
def test_report_names_a_damaged_file(tmp_path, capsys, case):
    name, content, named = REPORT_CASES[case]
    _write(tmp_path / "report.md", "earlier report")
    _write(tmp_path / name, content)
    before = snapshot(tmp_path)
    err = run_cli(["report", "--out", tmp_path], capsys)
    assert named in err and snapshot(tmp_path) == before
