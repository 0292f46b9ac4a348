"""Run experiment configs, and merge the results of seed slices run as separate jobs."""

from __future__ import annotations

import json
import re
import time
from pathlib import Path

import numpy as np

from aodjax.config import ConfigError, load_config
from aodjax.atomic import write_json_atomic
from aodjax.results import ResultsError, mean_ci95, read_experiment, row_key
from experiments.germs.runners import EXPERIMENTS as GERMS_EXPERIMENTS
from experiments.history.runners import EXPERIMENTS as HISTORY_EXPERIMENTS
from experiments.tam.ceilings import tam_ceilings
from experiments.tam.runners import EXPERIMENTS as TAM_EXPERIMENTS

CONFIG_DIR = Path(__file__).parent / "configs"
# [experiment] paper -> {[experiment] runner -> function(cfg, out_dir) -> results file}, in train-all order
RUNNERS = {"TAM": {**TAM_EXPERIMENTS, "ceilings": tam_ceilings}, "history": HISTORY_EXPERIMENTS,
           "GERMS": GERMS_EXPERIMENTS}


def experiment_configs(config_dir: str | Path = CONFIG_DIR) -> list[Path]:
    """Every config in the folder, TAM first, then history, then GERMS (the order of make train-all)."""
    order = {paper: i for i, paper in enumerate(RUNNERS)}
    paths = sorted(Path(config_dir).glob("*.toml"))
    return sorted(paths, key=lambda p: (order[load_config(p)["experiment"]["paper"]], p.name))


def run_config(path: str | Path, out_dir: str | Path = "results", *, seeds: int | None = None,
               slice_: tuple[int, int] | None = None, resume: bool = False,
               checkpoint_root: str | Path | None = "checkpoints") -> Path:
    """Run one experiment config; returns the results file it wrote.

    seeds overrides [run] seeds; slice_ = (i, n) runs the i-th of n seed blocks and writes
    results/<name>.slice-<i>-of-<n>.json for `merge_slices`; checkpoints go to
    <checkpoint_root>/<name>[.slice-i-of-n]/<part> and resume=True continues from them."""
    cfg = load_config(path)
    name = cfg["experiment"]["name"]
    if seeds is not None:
        cfg["run"]["seeds"] = seeds
    suffix = f".slice-{slice_[0]}-of-{slice_[1]}" if slice_ else ""
    cfg["run"]["slice"] = slice_
    cfg["run"]["resume"] = resume
    cfg["run"]["checkpoint_dir"] = None if checkpoint_root is None else str(Path(checkpoint_root) / f"{name}{suffix}")
    cfg["run"]["results_name"] = name + suffix
    experiments = RUNNERS[cfg["experiment"]["paper"]]
    runner = cfg["experiment"]["runner"]
    if runner not in experiments:
        raise ConfigError(f"{path}: [experiment] runner = {runner!r} is not one of "
                          f"{', '.join(sorted(experiments))}")
    Path(out_dir).mkdir(parents=True, exist_ok=True)
    start = time.perf_counter()
    written = experiments[runner](cfg, Path(out_dir))
    print(f"{name}: {time.perf_counter() - start:.1f} s -> {written}")
    return Path(written)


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
