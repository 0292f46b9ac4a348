"""The GERMS experiments: per arm, DQL trained over seeds in one sweep beside the random and sequential
floors; Fig. 7 and Table 2 read the same accuracy curves."""

from __future__ import annotations

import dataclasses
import json
import time
from pathlib import Path

import jax
import numpy as np

from aodjax.agents import dql, germs_baselines
from aodjax.config import ConfigError
from aodjax.envs import germs
from aodjax.results import row, write_experiment
from experiments.context import RunContext, Runner
from experiments.germs.report import plot_fig7
from experiments.germs.settings import (METHODS, PAPER_TABLE2, PAPER_THRESHOLDS, TRAINING_METRICS, DataSettings,
                                        GermsSettings, read_settings)


def load_data(settings: DataSettings, arm: str, where: str):
    """(train TrackSet, test TrackSet, dataset description) of one arm, building synthetic beliefs if asked.

    where: the config's [data] table, named in the error when `beliefs` holds another origin's files."""
    from aodjax.germs_io import pickle_name, read_germs
    root = Path(settings.beliefs)
    if settings.synthetic and not (root / "meta.json").is_file():
        from precompute.synth.germs_build import NotASyntheticFolder, render_and_precompute
        try:
            render_and_precompute(frames_root=settings.frames, beliefs_root=root)
        except NotASyntheticFolder:
            raise ConfigError(f"{where}: beliefs = {settings.beliefs!r} holds belief files that no synthetic build "
                              "wrote; set synthetic = false to read them (they are left untouched)") from None
    sets = read_germs(root, arm, splits=("train", "test"))
    meta_path = root / "meta.json"
    meta = json.loads(meta_path.read_text()) if meta_path.is_file() else {}
    dataset = {"name": root.name, "synthetic": bool(meta.get("synthetic", False)), "beliefs": str(root),
               "files": [pickle_name(s, arm) for s in ("train", "test")],
               "backbone": meta.get("backbone", {"name": "unknown (given belief files)"}),
               "summary": meta.get("summary", "given belief files"),
               "single_frame_accuracy": meta.get("single_frame_accuracy", {})}
    return sets["train"], sets["test"], dataset


def steps_to_reach(curve: np.ndarray, threshold: float) -> float:
    """First step whose accuracy is >= threshold; NaN when no step of the curve reaches it."""
    reached = np.flatnonzero(np.asarray(curve) >= threshold - 1e-9)
    return float(reached[0]) if reached.size else float("nan")


_CURVES: dict[str, dict] = {}


def accuracy_curves(s: GermsSettings, run: RunContext) -> dict:
    """Per arm and method, test accuracy [seeds, steps + 1]; cached so that Fig. 7 and Table 2 share one run."""
    data_settings, config, hparams = s.data, s.dql, s.hparams
    seeds = run.seeds
    cache_key = json.dumps([dataclasses.asdict(data_settings), dataclasses.asdict(config),
                            dataclasses.asdict(hparams), seeds, run.settings.base_seed], sort_keys=True)
    if cache_key in _CURVES:
        return _CURVES[cache_key]
    curves, distinct, all_frames, datasets, timings, cpu_timings, training = {}, {}, {}, {}, {}, {}, {}
    # every arm's files read before any training: a bad one is found before the first arm has trained
    loaded = {arm: load_data(data_settings, arm, f"{run.experiment.path}: [data]") for arm in data_settings.arms}
    for arm, (train_set, test_set, datasets[arm]) in loaded.items():
        data = dql.GermsData(train=germs.make_env_params(train_set), test=germs.make_env_params(test_set))
        start, cpu_start = time.perf_counter(), time.process_time()
        result = run.sweep(dql.make_train(config), data, [hparams], arm, f"GERMS DQL {arm} arm")
        timings[arm] = round(time.perf_counter() - start, 1)
        cpu_timings[arm] = round(time.process_time() - cpu_start, 1)
        random, random_new = (random_floor(germs_baselines.random_curves, name, run, data, config)
                              for name in ("Random", "Random-new"))
        sequential = germs_baselines.sequential_accuracy(data.test, config.eval_steps)
        all_frames[arm] = float(germs_baselines.sequential_accuracy(data.test, int(test_set.lengths.max()) - 1)[-1])
        evaluation = {name: np.asarray(v[:, -1]) for name, v in result.evaluations.items()}
        curves[arm] = {"DQL": evaluation["accuracy"], "Random": np.asarray(random["accuracy"]),
                       "Random-new": np.asarray(random_new["accuracy"]),
                       "Sequential": np.asarray(sequential)[None]}          # deterministic: one value per step
        # frames fused after k moves: how much each policy has seen (Sequential: k + 1)
        distinct[arm] = {"DQL": evaluation["distinct_frames"], "Random": np.asarray(random["distinct_frames"]),
                         "Random-new": np.asarray(random_new["distinct_frames"]),
                         "Sequential": np.arange(config.eval_steps + 1, dtype=np.float32)[None] + 1}
        training[arm] = {metric: np.asarray(result.metrics[key])                      # [seeds, chunks]
                         for metric, key in TRAINING_METRICS.items()}
    _CURVES[cache_key] = {"curves": curves, "distinct_frames": distinct, "all_frames_accuracy": all_frames,
                          "training": training,
                          "datasets": datasets, "config": config, "hparams": hparams,
                          "seeds": seeds, "data": data_settings, "train_seconds": timings,
                          "train_cpu_seconds": cpu_timings, "devices": jax.device_count()}
    return _CURVES[cache_key]


RANDOM_REVISITS = {"Random": "allowed", "Random-new": "masked"}   # the random floors' revisits rule


def random_floor(function, name: str, run: RunContext, data: dql.GermsData, config: dql.Config):
    """function(key, test tracks, env config, eval_steps, revisits) of the random floor `name`
    (germs_baselines.random_curves for the results, random_episodes for the episodes drawn) from every test
    frame, one draw per seed, its key from run.keys(offset=1): independent of DQL's; leaves [S, ...]."""
    # the test tracks are an argument, not a closed-over constant XLA would fold into the program
    return jax.jit(jax.vmap(lambda k, test: function(k, test, config.env, config.eval_steps, RANDOM_REVISITS[name]),
                            in_axes=(0, None)))(run.keys(offset=1), data.test)


def training_rows(curves: dict) -> list[dict]:
    """DQL's training loss and training accuracy (fused prediction right, over the moves of the chunk's
    games) per arm and chunk, over seeds; `iterations` = minibatches done at the chunk's end."""
    per_chunk = curves["config"].iterations // curves["config"].num_chunks
    return [{**row("DQL", metric, values[:, c], arm=arm, chunk=c + 1), "iterations": (c + 1) * per_chunk}
            for arm, metrics in curves["training"].items() for metric, values in metrics.items()
            for c in range(values.shape[1])]


def _payload(curves: dict, reproduces: str, rows: list, published: list) -> dict:
    arms = curves["data"].arms
    dataset = {"name": curves["datasets"][arms[0]]["name"], "synthetic": curves["datasets"][arms[0]]["synthetic"],
               "beliefs": curves["data"].beliefs, "arms": list(arms),
               "summary": curves["datasets"][arms[0]]["summary"],
               "single_frame_accuracy": curves["datasets"][arms[0]]["single_frame_accuracy"]}
    return {"paper": "GERMS", "reproduces": reproduces, "dataset": dataset,
            "backbone": curves["datasets"][arms[0]]["backbone"], "seeds": len(curves["seeds"]),
            "config": {"dql": dataclasses.asdict(curves["config"]),
                       "hparams": {k: float(v) for k, v in dataclasses.asdict(curves["hparams"]).items()},
                       "range_rule": curves["config"].range_rule, "reward": curves["config"].reward},
            "train_seconds_per_arm": curves["train_seconds"], "train_cpu_seconds_per_arm": curves["train_cpu_seconds"],
            "devices": curves["devices"], "all_frames_accuracy": curves["all_frames_accuracy"],
            "eval_steps": curves["config"].eval_steps,
            "rows": rows + training_rows(curves), "published": published}


def fig7(s: GermsSettings, run: RunContext) -> Path:
    """Fig. 7: accuracy against the number of steps (0..30), per arm, DQL vs Random vs Sequential, + PNG."""
    curves = accuracy_curves(s, run)
    rows = []
    for arm, by_method in curves["curves"].items():
        for method in METHODS:
            for step in range(by_method[method].shape[1]):
                rows.append(row(method, "accuracy", by_method[method][:, step], arm=arm, step=step))
                rows.append(row(method, "distinct_frames", curves["distinct_frames"][arm][method][:, step],
                                arm=arm, step=step))
    name = run.results_name
    reproduces = run.experiment.reproduces or "Fig. 7"
    plot_fig7(curves, run.out_dir / f"{name}.png", reproduces)
    return write_experiment(name, _payload(curves, reproduces, rows, []), run.out_dir)


def table2(s: GermsSettings, run: RunContext) -> Path:
    """Table 2: steps to reach fixed accuracies, and fixed fractions of each arm's best mean accuracy."""
    curves = accuracy_curves(s, run)
    settings = s.table2
    rows = []
    for arm, by_method in curves["curves"].items():
        best = max(float(by_method[m].mean(0).max()) for m in METHODS)
        targets = [("accuracy", t, t) for t in settings.thresholds] + \
                  [("fraction_of_best", f, f * best) for f in settings.fractions]
        for method in METHODS:
            for kind, level, threshold in targets:
                per_seed = [steps_to_reach(c, threshold) for c in by_method[method]]
                rows.append({**row(method, "steps_to_accuracy", per_seed, arm=arm), "target": kind,
                             "level": level, "threshold": threshold,
                             "steps_of_mean_curve": steps_to_reach(by_method[method].mean(0), threshold),
                             "reached": int(np.isfinite(per_seed).sum())})
    published = [{"method": method, "arm": arm, "metric": "steps_to_accuracy", "target": "accuracy",
                  "level": level, "value": value, "dataset": "GERMS (real)"}
                 for (arm, method), values in PAPER_TABLE2.items() for level, value in zip(PAPER_THRESHOLDS, values)]
    name = run.results_name
    return write_experiment(name, _payload(curves, "Table 2", rows, published), run.out_dir)


RUNNERS = {"fig7": Runner(read_settings, fig7), "table2": Runner(read_settings, table2)}
