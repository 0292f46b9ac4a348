"""Run experiment configs, and merge the results of seed slices run as separate jobs."""

from __future__ import annotations

import dataclasses
import functools
import hashlib
import json
import os
import re
import time
from pathlib import Path

import jax
import numpy as np

from aodjax import checkpoints
from aodjax.agents import dql, dqn, history
from aodjax.config import ConfigError, load_config
from aodjax.atomic import write_json_atomic
from aodjax.results import ResultsError, mean_ci95, read_experiment, row_key
from experiments.cache_key import data_checksums
from experiments.context import CONFIG_DIR, Experiment, RunContext
from experiments.departures import labelled
from experiments.germs.runners import RUNNERS as GERMS_RUNNERS
from experiments.history import settings as history_settings
from experiments.history.runners import RUNNERS as HISTORY_RUNNERS
from experiments.tam.runners import RUNNERS as TAM_RUNNERS


# [experiment] paper -> {[experiment] runner -> context.Runner (settings reader, run function)}, in train-all order
RUNNERS = {"TAM": TAM_RUNNERS, "history": HISTORY_RUNNERS, "GERMS": GERMS_RUNNERS}


def check_config(cfg: dict):
    """A loaded config's runner and every table of it checked, cross-field rules included: what run_config
    does before it reads or builds any data, writes any output or compiles anything. Returns the runner's
    settings, the only reading of its tables."""
    return _runner(cfg).read(cfg)


def _runner(cfg: dict):
    runners = RUNNERS[cfg["experiment"]["paper"]]
    name = cfg["experiment"]["runner"]
    if name not in runners:
        raise ConfigError(f"{cfg['_path']}: [experiment] runner = {name!r} is not one of {', '.join(sorted(runners))}")
    return runners[name]


def experiment_configs(config_dir: str | Path = CONFIG_DIR) -> list[Path]:
    """Every config in the folder, TAM first, then history, then GERMS (the order of make train-all)."""
    order = {paper: i for i, paper in enumerate(RUNNERS)}
    paths = sorted(Path(config_dir).glob("*.toml"))
    return sorted(paths, key=lambda p: (order[load_config(p)["experiment"]["paper"]], p.name))


def run_config(path: str | Path, out_dir: str | Path = "results", *, seeds: int | None = None,
               slice_: tuple[int, int] | None = None, resume: bool = False, evaluate_only: bool = False,
               checkpoint_root: str | Path | None = "checkpoints", reduce=None) -> Path:
    """Run one experiment config; returns the results file it wrote.

    seeds overrides [run] seeds; slice_ = (i, n) runs the i-th of n seed blocks and writes
    results/<name>.slice-<i>-of-<n>.json for `merge_slices`; checkpoints go to
    <checkpoint_root>/<name>[.slice-i-of-n]/<part> and resume=True continues from them, after checking that
    they are of the same run (identity.json: run_identity); evaluate_only (`aodjax eval`) requires them.
    The results file carries the labels of the run's departures from the paper's protocol, on the data it
    read (experiments.departures.labelled), and the run's identity as its "fingerprint". reduce: a function
    rewriting the loaded config first (experiments.smoke.reduce_config)."""
    cfg, runner_settings, run = prepare_run(path, out_dir, seeds=seeds, slice_=slice_, resume=resume,
                                            evaluate_only=evaluate_only, checkpoint_root=checkpoint_root,
                                            reduce=reduce)
    Path(out_dir).mkdir(parents=True, exist_ok=True)
    start = time.perf_counter()
    written = Path(_runner(cfg).run(runner_settings, run))
    # What every results file carries beside the runner's: the labels of the run's departures on the data it
    # read (now built) and the run's identity.
    write_json_atomic(written, {**json.loads(written.read_text()), "departures": labelled(cfg),
                                "fingerprint": run.identity})
    print(f"{cfg['experiment']['name']}: {time.perf_counter() - start:.1f} s -> {written}")
    return written


def prepare_run(path: str | Path, out_dir: str | Path = "results", *, seeds: int | None = None,
                slice_: tuple[int, int] | None = None, resume: bool = False, evaluate_only: bool = False,
                checkpoint_root: str | Path | None = "checkpoints", reduce=None):
    """run_config's reading of a config and of the command's options, before any data is read: (the loaded
    config without [run], its runner's settings, the RunContext), the checkpoints checked (evaluate_only:
    they must be of this run's training). `aodjax episodes` reads a finished run through it too."""
    cfg = load_config(path)
    if reduce is not None:
        cfg = reduce(cfg)
    name = cfg["experiment"]["name"]
    settings = cfg.pop("run")
    if seeds is not None:
        if seeds < 1:
            raise ConfigError(f"--seeds {seeds}: expected a positive number of seeds")
        settings = dataclasses.replace(settings, seeds=seeds)
    if slice_ is not None and slice_[1] > settings.seeds:
        raise ConfigError(f"--slice {slice_[0]}/{slice_[1]}: {settings.seeds} seeds leave slice {slice_[0]} "
                          f"without seeds; use at most {settings.seeds} slices")
    runner_settings = check_config(cfg)
    identity = run_identity({**cfg, "run": dataclasses.asdict(settings)})
    suffix = f".slice-{slice_[0]}-of-{slice_[1]}" if slice_ else ""
    checkpoint_dir = None if checkpoint_root is None else Path(checkpoint_root) / f"{name}{suffix}"
    check_writable(Path(out_dir), "--out")
    start_checkpoints = None
    if checkpoint_dir is not None:
        if not evaluate_only:
            check_writable(Path(checkpoint_root), "--checkpoints")
        if _check_checkpoints(checkpoint_dir, identity, resume, evaluate_only):
            start_checkpoints = functools.cache(functools.partial(_start_checkpoints, checkpoint_dir, identity))
    run = RunContext(settings, Path(out_dir), name + suffix, slice_, resume, checkpoint_dir, start_checkpoints,
                     Experiment.of(cfg), evaluate_only, identity)
    return cfg, runner_settings, run


def check_writable(folder: Path, flag: str) -> None:
    """An output folder that cannot take the results or checkpoints, refused before training rather than
    found after it; nothing is created. flag: the command's option that names the folder."""
    existing = folder
    while not existing.exists() and existing != existing.parent:
        existing = existing.parent
    if not existing.is_dir():
        raise ConfigError(f"{flag} {folder}: {existing} is a file, not a folder")
    if not os.access(existing, os.W_OK | os.X_OK):
        raise ConfigError(f"{flag} {folder}: {existing} is not writable")


IDENTITY_FILE = "identity.json"
# Settings that change only how the trained networks are tested: `aodjax eval` may change them.
TEST_ONLY_KEYS = {*dqn.TEST_SETTINGS, *dql.TEST_SETTINGS, *history.TEST_SETTINGS, *history_settings.TEST_DATA_SETTINGS}
CODE_DIRS = ("aodjax", "experiments")


def code_version() -> str:
    """sha256 of the project's Python source (the agents, envs, sweep and runners) that makes the numbers."""
    root = Path(__file__).resolve().parents[1]
    digest = hashlib.sha256()
    for file in sorted(f for d in CODE_DIRS for f in (root / d).rglob("*.py") if "bench" not in f.parts):
        digest.update(str(file.relative_to(root)).encode() + b"\0" + file.read_bytes())
    return digest.hexdigest()[:16]


def run_identity(cfg: dict) -> dict:
    """What decides a run's numbers: the resolved config (seeds included, the slice and CLI state not:
    the slices of one sweep share it), the checksums of the data it reads, the code version."""
    config = {table: values for table, values in cfg.items() if table not in ("_path", "experiment")}
    config["experiment"] = {k: cfg["experiment"][k] for k in ("name", "paper", "runner")}
    data = {key: data_checksums(Path(folder)) for key, folder in sorted(cfg.get("data", {}).items())
            if key in ("bundle", "beliefs") and isinstance(folder, str)}
    # A sweep's float results can depend on the device count (its runs are batched otherwise, and batched
    # matmuls round otherwise), so it is part of what a results file depends on; a checkpoint resumes on any.
    return json.loads(json.dumps({"config": config, "data": data, "code": code_version(),
                                  "devices": jax.device_count()}, default=str))


def _flatten(tree, prefix: str = "") -> dict:
    if not isinstance(tree, dict):
        return {prefix: tree}
    return {k: v for key, value in tree.items() for k, v in _flatten(value, f"{prefix}.{key}" if prefix else key).items()}


def identity_difference(stored: dict, current: dict, ignore=frozenset()) -> str | None:
    """The first setting where two run identities differ, in words (None: the same run)."""
    old, new = _flatten(stored), _flatten(current)
    for key in sorted(set(old) | set(new)):
        if key.split(".")[-1] in ignore or key.startswith("data.") and (old.get(key) is None or new.get(key) is None):
            continue
        if old.get(key) != new.get(key):
            what = {"code": "the code (aodjax, experiments)"}.get(key, key.replace("config.", "[", 1).replace(".", "] ", 1)
                                                                  if key.startswith("config.") else key)
            return f"{what}: {old.get(key, '(absent)')!r} in the checkpoint, {new.get(key, '(absent)')!r} now"
    return None


def _check_checkpoints(folder: Path, identity: dict, resume: bool, evaluate_only: bool) -> bool:
    """--resume continues only the same run (eval: the same training, test-only settings may differ) and
    says so when there is nothing to resume. Returns whether the run starts afresh (_start_checkpoints)."""
    stored_file = folder / IDENTITY_FILE
    if resume and not folder.is_dir():
        if evaluate_only:
            raise FileNotFoundError(f"{folder}: no checkpoints to evaluate; run `aodjax train` first")
        print(f"--resume: no checkpoint in {folder}; training from the start", flush=True)
        return True
    if resume:
        if not stored_file.is_file():
            raise ConfigError(f"{folder}: checkpoints without {IDENTITY_FILE} (an older aodjax): their run cannot "
                              f"be checked; rerun without --resume")
        stored = json.loads(stored_file.read_text())
        differs = identity_difference(stored, identity, (TEST_ONLY_KEYS if evaluate_only else set()) | {"devices"})
        if differs and evaluate_only:
            raise ConfigError(f"{folder}: the checkpoints are of another run ({differs}); `aodjax train` trains "
                              f"this one")
        if differs:
            raise ConfigError(f"{folder}: --resume: the checkpoints are of another run ({differs}); rerun "
                              f"without --resume")
        return False
    return True


def _start_checkpoints(folder: Path, identity: dict) -> None:
    """A fresh run empties the folder and records its identity, at its first sweep: a run refused on its
    data leaves the folder as it was."""
    checkpoints.clear_stale(folder)
    write_json_atomic(folder / IDENTITY_FILE, identity)


SLICE_NAME = re.compile(r"^(?P<name>.+)\.slice-(?P<index>\d+)-of-(?P<count>\d+)$")
# What must agree between the slices of one sweep where the files carry no run fingerprint.
SETTING_KEYS = ("paper", "reproduces", "dataset", "backbone", "settings", "config", "test_policy", "test_network",
                "budget", "learning_steps", "eval_steps")


def merge_slices(paths: list[str | Path], out: str | Path, allow_partial: bool = False) -> Path:
    """Combine the per-seed values of seed-slice results into one results file with fresh intervals.

    The slices must be of one run (the same fingerprint, or settings where the files have none), each
    once, and all n of them unless allow_partial, which labels the result partial. Rows are matched by
    everything but their statistics; a row whose values are not per seed (as many as the slice's seeds)
    must be the same in every slice and is kept once. ResultsError names the file at fault."""
    if not paths:
        raise ResultsError("merge: no results files given")
    slices: dict[int, tuple[Path, dict]] = {}
    for path in map(Path, paths):
        doc = read_experiment(path)
        match = SLICE_NAME.match(str(doc.get("experiment")))
        if not match:
            raise ResultsError(f"{path}: experiment {doc.get('experiment')!r} is not a seed slice "
                               f"(<name>.slice-<i>-of-<n>, written by `aodjax sweep --slice i/n`)")
        index, count = int(match["index"]), int(match["count"])
        if slices:
            first_path, first = next(iter(slices.values()))
            first_match = SLICE_NAME.match(first["experiment"])
            if match["name"] != first_match["name"] or count != int(first_match["count"]):
                raise ResultsError(f"{path}: slice of {match['name']} in {count} parts, {first_path} is of "
                                   f"{first_match['name']} in {first_match['count']}")
            differs = _differing_setting(first, doc)
            if differs:
                raise ResultsError(f"{path}: {differs} differs from {first_path}'s: slices of different runs")
        if index in slices:
            raise ResultsError(f"{path}: slice {index}/{count} given twice (also {slices[index][0]})")
        slices[index] = (path, doc)
    name = SLICE_NAME.match(next(iter(slices.values()))[1]["experiment"])["name"]
    missing = sorted(set(range(count)) - set(slices))
    if missing and not allow_partial:
        raise ResultsError(f"merge: slice {missing[0]}/{count} of {name} is missing (given: "
                           f"{', '.join(map(str, sorted(slices)))}); --allow-partial merges them, labelled partial")
    ordered = [slices[i] for i in sorted(slices)]
    merged_rows: dict[tuple, dict] = {}
    for path, doc in ordered:
        keys = set()
        for r in doc["rows"]:
            key = row_key(r)
            keys.add(key)
            per_seed = len(r["per_seed"]) == int(doc.get("seeds", -1))
            target = merged_rows.setdefault(key, {**r, "per_seed": [], "_per_seed": per_seed})
            if per_seed != target["_per_seed"] or (not per_seed and target["per_seed"] and
                                                   json.dumps(target["per_seed"]) != json.dumps(r["per_seed"])):
                raise ResultsError(f"{path}: row {dict(key)} differs from the other slices' (not per seed)")
            target["per_seed"] = target["per_seed"] + list(r["per_seed"]) if per_seed else list(r["per_seed"])
        absent = [k for k in merged_rows if k not in keys]
        if absent:
            raise ResultsError(f"{path}: lacks the row {dict(absent[0])} of the other slices")
    rows = []
    for r in merged_rows.values():
        del r["_per_seed"]
        r["mean"], r["ci95"] = mean_ci95(r["per_seed"])
        r["n"] = int(np.isfinite(np.asarray(r["per_seed"], np.float64)).sum())
        rows.append(r)
    merged = {**ordered[0][1], "experiment": name, "rows": rows,
              "seeds": sum(int(doc.get("seeds", 0)) for _, doc in ordered)}
    if missing:
        merged["partial"] = {"slices": sorted(slices), "of": count}
    write_json_atomic(out, merged)
    return Path(out)


def _differing_setting(a: dict, b: dict) -> str | None:
    """The first key naming what differs between two slices' runs (None: the same run)."""
    if "fingerprint" in a or "fingerprint" in b:
        keys = ("fingerprint",)
    else:
        keys = SETTING_KEYS
    for key in keys:
        if json.dumps(a.get(key), sort_keys=True) != json.dumps(b.get(key), sort_keys=True):
            return key
    return None
