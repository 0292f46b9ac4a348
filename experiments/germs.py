"""The GERMS paper's experiments (Malmir et al. 2015): Fig. 7 (accuracy against steps, both arms, DQL vs
sequential vs random) and Table 2 (steps to reach an accuracy), over seeds.

Data: a folder of belief files {train,val,test}-{left,right}.pickle in the public format: the real
GERMS VGG-Beliefs folder, or the synthetic one this project renders (precompute/synth/germs_render.py,
built here when missing). One DQL model per arm is trained on the train split for every seed, all
seeds in one sweep (aodjax.sweep: jit(vmap(...)) sharded over the XLA devices), and evaluated from
every test frame; "step k" = k wrist moves after the first frame (k + 1 images fused).

Config tables (experiments/configs/germs_*.toml): [data] (DataSettings), [dql] (aodjax.agents.dql.Config),
[hparams] (dql.HParams), [table2] (Table2Settings).
"""

from __future__ import annotations

import dataclasses
import json
import time
from pathlib import Path

import jax
import numpy as np

from aodjax.agents import dql, germs_baselines
from aodjax.config import ConfigError, dataclass_from_table
from aodjax.envs import germs
from aodjax.results import mean_ci95, read_experiment, row, save_figure, write_experiment
from aodjax.sweep import run_sweep, seeds_of_slice

METHODS = ("DQL", "Random", "Sequential", "Random-new")
# Random-new: uniform over the rotations that reach a frame not fused yet: Random on DQL's action set when
# [dql] revisits = "masked" (beyond the paper, which compares with Random and Sequential only).
RANDOM_NEW = ("Random-new = uniformly random over the rotations that reach a frame not fused yet (any rotation "
              "when none does): Random on DQL's action set under `revisits = \"masked\"`; not in the paper")
# results metric -> key of dql's Trainer.chunk metrics (one value per chunk)
TRAINING_METRICS = {"train_loss": "loss", "train_accuracy": "train_accuracy"}
# The paper's Table 2 (real GERMS; germs-format.md): steps to reach each accuracy, None = not within 30.
PAPER_TABLE2 = {
    ("right", "Sequential"): (18, 30, None, None, None), ("right", "Random"): (2, 4, 6, 10, None),
    ("right", "DQL"): (1, 2, 2, 3, 10),
    ("left", "Sequential"): (15, 24, None, None, None), ("left", "Random"): (3, 10, 18, None, None),
    ("left", "DQL"): (1, 3, 3, 7, None),
}
PAPER_THRESHOLDS = (0.48, 0.53, 0.55, 0.58, 0.62)


@dataclasses.dataclass(frozen=True)
class DataSettings:
    beliefs: str = "data/germs-beliefs/synthetic-germs"   # folder of {split}-{arm}.pickle
    # true: render + precompute the synthetic beliefs into `beliefs` unless built there already; a folder
    # holding belief files no synthetic build wrote (the real GERMS ones) is an error, never overwritten
    synthetic: bool = True
    frames: str = "data/synthetic-germs"                   # where the synthetic frames go
    arms: tuple[str, ...] = ("left", "right")


@dataclasses.dataclass(frozen=True)
class Table2Settings:
    thresholds: tuple[float, ...] = PAPER_THRESHOLDS
    fractions: tuple[float, ...] = (0.8, 0.9, 0.95, 0.99)  # of each arm's best mean accuracy


def load_data(settings: DataSettings, arm: str, where: str):
    """(train TrackSet, test TrackSet, dataset description) of one arm, building synthetic beliefs if asked.

    where: the config's [data] table, named in the error when `beliefs` holds another origin's files."""
    from precompute.germs_io import pickle_name, read_germs
    root = Path(settings.beliefs)
    if settings.synthetic and not (root / "meta.json").is_file():
        from precompute.synth.germs_render import NotASyntheticFolder, render_and_precompute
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


def accuracy_curves(cfg: dict) -> dict:
    """Per arm and method, test accuracy [seeds, steps + 1]; cached so that Fig. 7 and Table 2 share one run."""
    path = cfg["_path"]
    data_settings = dataclass_from_table(DataSettings, cfg.get("data"), f"{path}: [data]")
    config = dataclass_from_table(dql.Config, cfg.get("dql"), f"{path}: [dql]")
    hparams = dataclass_from_table(dql.HParams, cfg.get("hparams"), f"{path}: [hparams]")
    try:
        dql.check_hparams(hparams)
    except ValueError as e:
        raise ConfigError(f"{path}: [hparams]: {e}") from None
    run = cfg["run"]
    seeds = seeds_of_slice(run["seeds"], run.get("slice"))
    cache_key = json.dumps([dataclasses.asdict(data_settings), dataclasses.asdict(config),
                            dataclasses.asdict(hparams), seeds, run.get("base_seed", 0)], sort_keys=True)
    if cache_key in _CURVES:
        return _CURVES[cache_key]
    curves, distinct, all_frames, datasets, timings, cpu_timings, training = {}, {}, {}, {}, {}, {}, {}
    for arm in data_settings.arms:
        train_set, test_set, datasets[arm] = load_data(data_settings, arm, f"{path}: [data]")
        data = dql.GermsData(train=germs.make_env_params(train_set), test=germs.make_env_params(test_set))
        start, cpu_start = time.perf_counter(), time.process_time()
        checkpoints = run.get("checkpoint_dir")
        result = run_sweep(dql.make_train(config), data, [hparams], seeds, base_seed=run.get("base_seed", 0),
                           checkpoint_dir=None if checkpoints is None else Path(checkpoints) / arm,
                           resume=run.get("resume", False),
                           on_chunk=lambda done, total, arm=arm: print(f"\rGERMS DQL {arm} arm: chunk {done}/{total}",
                                                                       end="\n" if done == total else "", flush=True))
        timings[arm] = round(time.perf_counter() - start, 1)
        cpu_timings[arm] = round(time.process_time() - cpu_start, 1)
        random_keys = jax.vmap(lambda s: jax.random.fold_in(jax.random.key(run.get("base_seed", 0) + 1), s))(
            np.asarray(seeds))
        # the test tracks are an argument, not a closed-over constant XLA would fold into the program
        random, random_new = (jax.jit(jax.vmap(
            lambda k, test, revisits=revisits: germs_baselines.random_curves(k, test, config.env, config.eval_steps,
                                                                             revisits),
            in_axes=(0, None)))(random_keys, data.test) for revisits in ("allowed", "masked"))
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


def training_rows(run: dict) -> list[dict]:
    """DQL's training loss and training accuracy (fused prediction right, over the moves of the chunk's
    games) per arm and chunk, over seeds; `iterations` = minibatches done at the chunk's end."""
    per_chunk = run["config"].iterations // run["config"].num_chunks
    return [{**row("DQL", metric, values[:, c], arm=arm, chunk=c + 1), "iterations": (c + 1) * per_chunk}
            for arm, metrics in run["training"].items() for metric, values in metrics.items()
            for c in range(values.shape[1])]


def _payload(cfg: dict, run: dict, reproduces: str, rows: list, published: list) -> dict:
    arms = run["data"].arms
    dataset = {"name": run["datasets"][arms[0]]["name"], "synthetic": run["datasets"][arms[0]]["synthetic"],
               "beliefs": run["data"].beliefs, "arms": list(arms),
               "summary": run["datasets"][arms[0]]["summary"],
               "single_frame_accuracy": run["datasets"][arms[0]]["single_frame_accuracy"]}
    return {"paper": "GERMS", "reproduces": reproduces, "dataset": dataset,
            "backbone": run["datasets"][arms[0]]["backbone"], "seeds": len(run["seeds"]),
            "config": {"dql": dataclasses.asdict(run["config"]),
                       "hparams": {k: float(v) for k, v in dataclasses.asdict(run["hparams"]).items()},
                       "range_rule": run["config"].range_rule, "reward": run["config"].reward},
            "train_seconds_per_arm": run["train_seconds"], "train_cpu_seconds_per_arm": run["train_cpu_seconds"],
            "devices": run["devices"], "all_frames_accuracy": run["all_frames_accuracy"],
            "eval_steps": run["config"].eval_steps, "rows": rows + training_rows(run), "published": published}


def fig7(cfg: dict, out_dir: Path) -> Path:
    """Fig. 7: accuracy against the number of steps (0..30), per arm, DQL vs Random vs Sequential, + PNG."""
    run = accuracy_curves(cfg)
    rows = []
    for arm, by_method in run["curves"].items():
        for method in METHODS:
            for step in range(by_method[method].shape[1]):
                rows.append(row(method, "accuracy", by_method[method][:, step], arm=arm, step=step))
                rows.append(row(method, "distinct_frames", run["distinct_frames"][arm][method][:, step],
                                arm=arm, step=step))
    name = cfg["run"].get("results_name", cfg["experiment"]["name"])
    reproduces = cfg["experiment"].get("reproduces", "Fig. 7")
    plot_fig7(run, out_dir / f"{name}.png", reproduces)
    return write_experiment(name, _payload(cfg, run, reproduces, rows, []), out_dir)


def plot_fig7(run: dict, path: Path, title: str) -> Path:
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    arms = list(run["curves"])
    fig, axes = plt.subplots(1, len(arms), figsize=(5 * len(arms), 3.6), sharey=True, squeeze=False)
    for ax, arm in zip(axes[0], arms):
        for method, colour in zip(METHODS, ("tab:red", "tab:blue", "tab:green", "tab:gray")):
            stats = [mean_ci95(c) for c in run["curves"][arm][method].T]
            mean, ci = np.array([s[0] for s in stats]), np.nan_to_num(np.array([s[1] for s in stats]))
            steps = np.arange(len(mean))
            ax.plot(steps, 100 * mean, label=method, color=colour)
            ax.fill_between(steps, 100 * (mean - ci), 100 * (mean + ci), color=colour, alpha=0.2)
        ax.set_title(f"{arm} arm")
        ax.set_xlabel("number of steps")
        ax.grid(alpha=0.3)
    axes[0][0].set_ylabel("test accuracy (%)")
    axes[0][0].legend()
    data = "synthetic GERMS" if run["datasets"][arms[0]]["synthetic"] else "GERMS"
    fig.suptitle(f"{title} on {data}: mean and 95% interval over {len(run['seeds'])} seeds")
    fig.tight_layout()
    return save_figure(fig, path, dpi=110)


def table2(cfg: dict, out_dir: Path) -> Path:
    """Table 2: steps to reach fixed accuracies, and fixed fractions of each arm's best mean accuracy."""
    run = accuracy_curves(cfg)
    settings = dataclass_from_table(Table2Settings, cfg.get("table2"), f"{cfg['_path']}: [table2]")
    rows = []
    for arm, by_method in run["curves"].items():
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
    name = cfg["run"].get("results_name", cfg["experiment"]["name"])
    return write_experiment(name, _payload(cfg, run, "Table 2", rows, published), out_dir)


EXPERIMENTS = {"fig7": fig7, "table2": table2}


# ------------------------------------------------------------------------------------------ report
def _fmt_steps(value) -> str:
    return "-" if value is None or not np.isfinite(value) else f"{value:.3g}"


def _fmt_ci(r: dict, scale: float) -> str:
    return f"{scale * r['mean']:.3g} ± {scale * r['ci95']:.2g}" if np.isfinite(r["ci95"]) else f"{scale * r['mean']:.3g}"


def _fig7_lines(doc: dict, image: str) -> list[str]:
    """Markdown of one Fig. 7 result: accuracy and distinct frames at some steps, settings, timings, data."""
    lines = []
    data = "synthetic GERMS (rendered by this project)" if doc["dataset"]["synthetic"] else "GERMS"
    steps_shown = tuple(k for k in (0, 1, 2, 3, 5, 10, 20, 30) if k <= doc["eval_steps"])
    dql_config = doc["config"]["dql"]
    defaults = {f.name: f.default for f in dataclasses.fields(dql.Config)}
    departures = [f"`{key} = {value}` (default `{defaults[key]}`)" for key, value in dql_config.items()
                  if key in defaults and key != "num_chunks" and value != defaults[key]]
    hparams = {f.name: f.default for f in dataclasses.fields(dql.HParams)}
    departures += [f"`{key} = {value:g}` (default `{hparams[key]:g}`)"
                   for key, value in doc["config"]["hparams"].items() if value != hparams.get(key, value)]
    changed = (f", {len(departures)} setting{'s' if len(departures) > 1 else ''} changed (listed below)"
               if departures else "")
    lines += [f"### {doc['reproduces']} on {data}: test accuracy (%) after k steps, {doc['seeds']} seeds, "
              f"mean ± 95% interval (range rule `{doc['config']['range_rule']}`, reward "
              f"`{doc['config']['reward']}`, DQL variant `{dql_config['variant']}`{changed})", "",
              f"![Fig. 7]({image})", "",
              "| arm | method | " + " | ".join(f"k={k}" for k in steps_shown) + " |",
              "|---|---|" + "---|" * len(steps_shown)]
    cells = {(r["arm"], r["method"], r["step"]): r for r in doc["rows"] if r["metric"] == "accuracy"}
    frames = {(r["arm"], r["method"], r["step"]): r for r in doc["rows"] if r["metric"] == "distinct_frames"}
    for arm in doc["dataset"]["arms"]:
        for method in METHODS:
            values = []
            for k in steps_shown:
                r = cells.get((arm, method, k))
                if r is None:
                    values.append("")
                elif np.isfinite(r["ci95"]):
                    values.append(f"{100 * r['mean']:.1f} ± {100 * r['ci95']:.1f}")
                else:
                    values.append(f"{100 * r['mean']:.1f}")
            lines.append(f"| {arm} | {method} | " + " | ".join(values) + " |")
    if frames:
        lines += ["", "Distinct frames fused after k steps (mean over start frames and seeds):", "",
                  "| arm | method | " + " | ".join(f"k={k}" for k in steps_shown) + " |",
                  "|---|---|" + "---|" * len(steps_shown)]
        lines += [f"| {arm} | {method} | " + " | ".join(f"{frames[(arm, method, k)]['mean']:.1f}"
                                                       for k in steps_shown) + " |"
                  for arm in doc["dataset"]["arms"] for method in METHODS if (arm, method, 0) in frames]
    lines += ["", "DQL settings that differ from the defaults of aodjax/agents/dql.py (the defaults are the "
              "paper's, the width the public code's; the config file says why each differs): "
              + (", ".join(departures) or "none") + "."]
    if "all_frames_accuracy" in doc:
        lines += ["", "Every frame of a test track fused (Sequential to the track's end, the most any policy "
                  "sees): " + ", ".join(f"{arm} {100 * a:.1f}%" for arm, a in doc["all_frames_accuracy"].items())
                  + "."]
    training = [r for r in doc["rows"] if r["metric"] in TRAINING_METRICS]
    if training:
        final = max(r["chunk"] for r in training)
        last = {(r["arm"], r["metric"]): r for r in training if r["chunk"] == final}
        lines += ["", "DQL training, last chunk (mean ± 95% interval over seeds; training accuracy = fused "
                  "prediction right, over the moves of that chunk's training games): "
                  + "; ".join(f"{arm} loss {_fmt_ci(last[(arm, 'train_loss')], 1)}, training accuracy "
                              f"{_fmt_ci(last[(arm, 'train_accuracy')], 100)}%" for arm in doc["dataset"]["arms"])
                  + "."]
    cpu = doc.get("train_cpu_seconds_per_arm", {})
    lines += ["", RANDOM_NEW + ".", "",
              "Sequential is deterministic (one value per step) and, as in the paper and the public code, starts "
              "from each track's first frame in pose order, where the other methods start from every test frame: "
              "hence its different k=0. Step k = k wrist moves after the first frame. Training time per arm "
              "(all seeds, one sweep over "
              f"{doc.get('devices', 1)} XLA device(s), compilation included): "
              + ", ".join(f"{a} {s} s wall / {cpu.get(a, float('nan')):.0f} s CPU"
                          for a, s in doc["train_seconds_per_arm"].items()) + ".", ""]
    single = doc["dataset"].get("single_frame_accuracy", {})
    if single:
        lines += [f"Data: {doc['dataset'].get('summary', '')}. Single-frame test accuracy of the beliefs "
                  "(all frames / right family / frames with the mark in view / mark hidden): "
                  + "; ".join(f"{arm} {100 * a['all']:.0f} / {100 * a['family']:.0f} / "
                              f"{100 * a['mark_in_view']:.0f} / {100 * a['mark_hidden']:.0f}%"
                              for arm in doc["dataset"]["arms"]
                              for a in [single.get(f"test-{arm}")] if isinstance(a, dict)) + ".", ""]
    return lines


def report_section(results_dir) -> str:
    results_dir = Path(results_dir)
    lines = []
    table_path = results_dir / "germs_table2.json"
    for name in ("germs_fig7", "germs_fig7_paper"):
        if (results_dir / f"{name}.json").is_file():
            lines += _fig7_lines(read_experiment(results_dir / f"{name}.json"), f"{name}.png")
    if table_path.is_file():
        doc = read_experiment(table_path)
        data = "synthetic GERMS" if doc["dataset"]["synthetic"] else "GERMS"
        rows = [r for r in doc["rows"] if r.get("target") == "accuracy"]
        levels = sorted({r["level"] for r in rows})
        head = "| arm | method | " + " | ".join(f"{100 * l:g}%" for l in levels) + " |"
        rule = "|---|---|" + "---|" * len(levels)
        lines += [f"### Table 2 on {data}: steps to reach an accuracy (mean curve over {doc['seeds']} seeds; "
                  f"- = not within {doc['eval_steps']} steps)", "", head, rule]
        for arm in doc["dataset"]["arms"]:
            for method in METHODS:
                cells = {r["level"]: r for r in rows if r["arm"] == arm and r["method"] == method}
                lines.append(f"| {arm} | {method} | " + " | ".join(
                    _fmt_steps(cells[l]["steps_of_mean_curve"]) for l in levels) + " |")
        fractions = [r for r in doc["rows"] if r.get("target") == "fraction_of_best"]
        levels = sorted({r["level"] for r in fractions})
        lines += ["", f"### Table 2 on {data}, relative: steps to reach a fraction of each arm's best mean "
                  "accuracy (mean curve; in brackets the per-seed mean ± 95% interval over the seeds that reach "
                  "it, and how many of the seeds do; Sequential is deterministic: one value)", "",
                  "| arm | method | " + " | ".join(f"{100 * l:g}% of best" for l in levels) + " |",
                  "|---|---|" + "---|" * len(levels)]
        for arm in doc["dataset"]["arms"]:
            for method in METHODS:
                cells = {r["level"]: r for r in fractions if r["arm"] == arm and r["method"] == method}
                lines.append(f"| {arm} | {method} | " + " | ".join(
                    _fmt_steps(cells[l]["steps_of_mean_curve"]) if method == "Sequential" else
                    f"{_fmt_steps(cells[l]['steps_of_mean_curve'])} ({_fmt_steps(cells[l]['mean'])}"
                    + (f" ± {cells[l]['ci95']:.1f}" if np.isfinite(cells[l]["ci95"]) else "")
                    + f", {cells[l]['reached']} of {len(cells[l]['per_seed'])} seeds)" for l in levels) + " |")
        lines += ["", "### Table 2 as published (real GERMS, 136 objects, VGG/AlexNet beliefs; not comparable "
                  "to the synthetic numbers above)", "",
                  "| arm | method | " + " | ".join(f"{100 * l:g}%" for l in PAPER_THRESHOLDS) + " |",
                  "|---|---|" + "---|" * len(PAPER_THRESHOLDS)]
        for (arm, method), values in PAPER_TABLE2.items():
            lines.append(f"| {arm} | {method} | " + " | ".join(_fmt_steps(v) for v in values) + " |")
        lines.append("")
    return "\n".join(lines)
