"""Run experiment configs, and merge the results of seed slices run as separate jobs."""

from __future__ import annotations

import time
from pathlib import Path

from aodjax.config import ConfigError, load_config
from aodjax.atomic import write_json_atomic
from aodjax.results import mean_ci95, read_experiment, row_key
from experiments.germs.runners import EXPERIMENTS as GERMS_EXPERIMENTS
from experiments.history.runners import EXPERIMENTS as HISTORY_EXPERIMENTS
from experiments.tam.runners import EXPERIMENTS as TAM_EXPERIMENTS

CONFIG_DIR = Path(__file__).parent / "configs"
# [experiment] paper -> {[experiment] runner -> function(cfg, out_dir) -> results file}, in train-all order
RUNNERS = {"TAM": TAM_EXPERIMENTS, "history": HISTORY_EXPERIMENTS, "GERMS": GERMS_EXPERIMENTS}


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


def merge_slices(paths: list[str | Path], out: str | Path) -> Path:
    """Combine the per-seed values of seed-slice results into one results file with fresh intervals.

    Rows are matched by everything but their statistics; the slices must come from the same config."""
    docs = [read_experiment(p) for p in paths]
    if not docs:
        raise ValueError("merge: no results files given")
    names = {d["experiment"].split(".slice-")[0] for d in docs}
    if len(names) != 1:
        raise ValueError(f"merge: results of different experiments: {sorted(names)}")
    merged_rows: dict[tuple, dict] = {}
    for doc in docs:
        for row in doc["rows"]:
            target = merged_rows.setdefault(row_key(row), {**row, "per_seed": []})
            target["per_seed"] = target["per_seed"] + list(row["per_seed"])
    rows = []
    for row in merged_rows.values():
        row["mean"], row["ci95"] = mean_ci95(row["per_seed"])
        row["n"] = len(row["per_seed"])
        rows.append(row)
    merged = {**docs[0], "experiment": names.pop(), "rows": rows,
              "seeds": sum(int(d.get("seeds", 0)) for d in docs)}
    write_json_atomic(out, merged)
    return Path(out)
