"""The history AOD paper's experiments (Ye, Wang and Li) on an AVD bundle: Table I, Table II, Fig. 3.

One training serves the three: for every official split and learned method (RM, Ours1-3) the seeds train
together in one sweep (aodjax.sweep: `jit(vmap(...))` over seeds, sharded over the XLA devices); the
trained policies then run greedy test episodes of T = 16 moves from the split's test tasks (unknown
scenes) and from its training tasks (known scenes). Table I reads SR at 16 moves per test scan, Table II
APL and final score at 10 moves, Fig. 3 SR after each number of moves. Random and Forward
(aodjax.agents.baselines) run the same episodes. The per-task results of a (split, method) are cached in
<out_dir>/cache/ under a hash of everything that produced them (the settings, the sha256 of the bundle's
scores, graph and spatial map, and the source of RESULT_SOURCES), so the second and third experiment
reuse the first one's training; `make clean-results` removes the cache. Beyond the paper: the oracle's
fewest moves to a good view
(aodjax.oracle, BFS) and SPL.

The paper's numbers are from the real AVD; on the synthetic bundle they are a reference only, and every
title says which data ours come from.

Config tables (experiments/configs/history_*.toml): [data] (DataSettings), [agent] (history.Config
without `method`), [hparams] (history.HParams), [table] (TableSettings).
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import time
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np

import aodjax.sweep
import aodjax.trainer
from aodjax import metrics, oracle
from aodjax.agents import baselines, history
from aodjax.bundle import load_avd_bundle
from aodjax.config import ConfigError, check_keys, dataclass_from_table
from aodjax.envs import aod
from aodjax.results import read_experiment, row, save_figure, write_experiment
from aodjax.sweep import run_sweep, seeds_of_slice, stack_settings

SPLITS = {  # avd-format.md: the official splits (test scans; the other 11 of the 14 train)
    1: ("Home_001_1", "Home_001_2", "Home_008_1"),
    2: ("Home_003_1", "Home_003_2", "Office_001_1"),
    3: ("Home_002_1", "Home_014_1", "Home_014_2"),
}
METHODS = ("Random", "Forward") + history.METHODS
SUCCESS_SCORE = 0.8      # Sec. IV-C: a detection task succeeds when the classifier's score passes 0.8
TABLE1_MOVES, TABLE2_MOVES = 16, 10
# The code whose source decides the cached per-task results (the agent, the environment, the baselines,
# the sweep's seeding and chunk loop, this file's data preparation): a change to any is a new cache key.
# What is computed from the cache (oracle distances, metrics) is recomputed on every run.
RESULT_SOURCES = tuple(Path(module.__file__) for module in (history, aod, baselines, aodjax.sweep, aodjax.trainer)
                       ) + (Path(__file__),)
# Per chunk of training, mean over its updates: success of the sampled episodes (T = 5, revisit rule) and
# the policy's mean entropy (nats; log 6 = 1.79 is uniform), Trainer metrics "success" and "entropy".
TRAINING_CURVES = ("training_success", "training_entropy")

# Published numbers (real AVD), Table I: SR at T = 16 per test scan, in METHODS order.
PUBLISHED_TABLE1 = {
    "Home_001_1": (0.242, 0.169, 0.323, 0.406, 0.375, 0.384),
    "Home_001_2": (0.259, 0.145, 0.463, 0.695, 0.545, 0.628),
    "Home_008_1": (0.289, 0.239, 0.540, 0.688, 0.666, 0.667),
    "Home_003_1": (0.284, 0.178, 0.379, 0.475, 0.477, 0.489),
    "Home_003_2": (0.267, 0.163, 0.403, 0.446, 0.459, 0.520),
    "Office_001_1": (0.249, 0.174, 0.332, 0.332, 0.339, 0.334),
    "Home_002_1": (0.314, 0.285, 0.563, 0.776, 0.789, 0.728),
    "Home_014_1": (0.331, 0.207, 0.306, 0.417, 0.449, 0.538),
    "Home_014_2": (0.444, 0.267, 0.653, 0.665, 0.613, 0.672),
    "average": (0.298, 0.203, 0.440, 0.544, 0.526, 0.551),
}
# Table II at T = 10: (APL known, score known, APL unknown, score unknown).
PUBLISHED_TABLE2 = {
    "Random": (8.262, 0.9278, 8.333, 0.9302), "Forward": (8.135, 0.9295, 8.531, 0.9306),
    "RM": (6.252, 0.9289, 7.220, 0.9319), "Ours1": (5.847, 0.9322, 6.575, 0.9294),
    "Ours2": (5.826, 0.9300, 6.828, 0.9339), "Ours3": (5.810, 0.9317, 6.828, 0.9350),
}


@dataclasses.dataclass(frozen=True)
class DataSettings:
    bundle: str = "data/bundles/synthetic-avd"
    pooled_size: tuple[int, ...] = (4, 4)   # the stored ResNet-18 layer2 map, average-pooled to this
    max_eval_tasks: int = 500               # test episodes per split and scene kind (a fixed random subset)

    def __post_init__(self):
        if len(self.pooled_size) != 2 or min(self.pooled_size) < 4:
            raise ValueError(f"pooled_size must be two sizes >= 4 (two 2x2 pools), not {self.pooled_size}")
        if self.max_eval_tasks < 1:
            raise ValueError("max_eval_tasks must be positive")


@dataclasses.dataclass(frozen=True)
class TableSettings:
    splits: tuple[int, ...] = (1, 2, 3)
    methods: tuple[str, ...] = METHODS

    def __post_init__(self):
        if not set(self.splits) <= set(SPLITS):
            raise ValueError(f"splits must be among {sorted(SPLITS)}, not {self.splits}")
        if not set(self.methods) <= set(METHODS):
            raise ValueError(f"methods must be among {', '.join(METHODS)}, not {self.methods}")


@dataclasses.dataclass(frozen=True)
class Settings:
    data: DataSettings
    agent: dict            # history.Config fields except method
    hparams: history.HParams
    table: TableSettings
    seeds: list[int]
    base_seed: int


def settings(cfg: dict) -> Settings:
    where = cfg.get("_path", "config")
    check_keys(cfg, {"experiment", "run", "data", "agent", "hparams", "table", "_path"}, where)
    agent = dict(cfg.get("agent", {}))
    if "method" in agent:
        raise ConfigError(f"{where}: [agent] method is set per row of the table ([table] methods)")
    if "eval_len" in agent:
        raise ConfigError(f"{where}: [agent] eval_len is fixed by the tables (T = {TABLE1_MOVES} test moves; "
                          f"Table II reads the first {TABLE2_MOVES})")
    dataclass_from_table(history.Config, agent, f"{where}: [agent]")           # checks keys and types
    if "task_set" in cfg.get("hparams", {}):
        raise ConfigError(f"{where}: [hparams] task_set is set per split of the table ([table] splits)")
    run = cfg["run"]
    return Settings(dataclass_from_table(DataSettings, cfg.get("data"), f"{where}: [data]"),
                    {k: tuple(v) if isinstance(v, list) else v for k, v in agent.items()},
                    dataclass_from_table(history.HParams, cfg.get("hparams"), f"{where}: [hparams]"),
                    dataclass_from_table(TableSettings, cfg.get("table"), f"{where}: [table]"),
                    seeds_of_slice(run["seeds"], run.get("slice")), int(run.get("base_seed", 0)))


# ---------------------------------------------------------------------------------- data
class SplitData:
    """A bundle's arrays for one split: env params over the training tasks, pooled maps and the training
    scans' views (they standardise the maps), and the known- and unknown-scene evaluation tasks with
    their scans and oracle distances."""

    def __init__(self, bundle, maps: np.ndarray, split: int, data: DataSettings):
        graph, scores = bundle.graph, bundle.scores
        test_scans = SPLITS[split]
        train_scans = [s for s in graph.scan_names if s not in test_scans]
        train_tasks = history.aod_tasks(graph, scores, train_scans, SUCCESS_SCORE)
        self.env = aod.make_env_params(graph, scores, tasks=train_tasks, success_score=SUCCESS_SCORE)
        self.maps = maps
        self.train_views = np.flatnonzero(np.isin(graph.scan_of_view,
                                                  [graph.scan_names.index(s) for s in train_scans]))
        distance = oracle.distances_to_score(graph.next, scores, SUCCESS_SCORE)     # [N, K] BFS moves
        rng = np.random.default_rng(split)
        self.tasks = {}
        for scenes, tasks in (("known", train_tasks), ("unknown", history.aod_tasks(graph, scores, test_scans,
                                                                                     SUCCESS_SCORE))):
            pick = np.sort(rng.permutation(tasks[0].size)[:data.max_eval_tasks])
            views, targets = tasks[0][pick], tasks[1][pick]
            self.tasks[scenes] = {"views": views, "targets": targets,
                                  "scan": np.asarray(graph.scan_names)[graph.scan_of_view[views]],
                                  "optimal": distance[views, targets]}

    def eval_tasks(self, scenes: str) -> tuple[np.ndarray, np.ndarray]:
        return self.tasks[scenes]["views"], self.tasks[scenes]["targets"]

    def train_tasks(self) -> tuple[np.ndarray, np.ndarray]:
        return np.asarray(self.env.task_view), np.asarray(self.env.task_target)


def agent_data(splits: list[SplitData], scenes: str) -> dict:
    """history.make_data with one task set per split (in `splits` order): the split's training tasks and
    its `scenes` evaluation tasks. The graph's tables are the same in every split's env."""
    return history.make_data(splits[0].env, splits[0].maps, [sd.eval_tasks(scenes) for sd in splits],
                             [sd.train_tasks() for sd in splits], [sd.train_views for sd in splits])


def load_bundle(data: DataSettings):
    bundle = load_avd_bundle(data.bundle)
    if bundle.spatial is None:
        raise ValueError(f"{data.bundle}: the bundle has no spatial map (spatial_rgb_resnet18.npy); "
                         "rerun `make precompute`")
    return bundle, history.pool_feature_maps(bundle.spatial, tuple(data.pooled_size))


# ---------------------------------------------------------------------------------- runs
def _cache_key(s: Settings, method: str, bundle) -> str:
    """A hash of what decides a (method)'s cached results: settings, bundle files (meta.json's sha256 of
    the scores, the graph and the spatial map used) and the source of RESULT_SOURCES."""
    files = bundle.meta.get("files", {})
    bundle_hashes = [files.get(name, {}).get("sha256")
                     for name in ("scores.npy", "graph.npz", bundle.meta.get("spatial"))]
    source = hashlib.sha256(b"".join(path.read_bytes() for path in RESULT_SOURCES)).hexdigest()
    text = json.dumps([dataclasses.asdict(s.data), s.agent, dataclasses.asdict(s.hparams), s.seeds, s.base_seed,
                       s.table.splits, method, bundle_hashes, source], sort_keys=True, default=str)
    return hashlib.sha256(text.encode()).hexdigest()[:16]


def run_method(s: Settings, splits: dict[int, SplitData], method: str, cfg: dict) -> dict:
    """Greedy test episodes of T = 16 moves: {"<split>-<scenes>": scores [seeds, M, 17]} (target score after
    each move). A learned method trains every split and seed in one sweep (the split is HParams.task_set)."""
    _, test_env = history.env_configs(history.Config(**s.agent))
    order = list(splits)
    data = {scenes: agent_data([splits[k] for k in order], scenes) for scenes in ("known", "unknown")}
    out = {}
    if method in baselines.BASELINES:
        keys = jax.vmap(lambda seed: jax.random.fold_in(jax.random.key(s.base_seed), seed))(jnp.asarray(s.seeds))
        for scenes in ("known", "unknown"):
            env = data[scenes]["env"].replace(max_steps=jnp.asarray(TABLE1_MOVES, jnp.int32))
            for i, split in enumerate(order):
                views, targets = splits[split].eval_tasks(scenes)
                run = jax.jit(jax.vmap(lambda key: baselines.run_tasks(
                    baselines.BASELINES[method], key, env, test_env, views, targets, TABLE1_MOVES).views))
                out[f"{split}-{scenes}"] = np.asarray(env.score)[np.asarray(run(keys)), targets[None, :, None]]
        return out
    trainer = history.make_train(history.Config(method=method, **{**s.agent, "eval_len": TABLE1_MOVES}))
    settings = [s.hparams.replace(task_set=i) for i in range(len(order))]
    checkpoint = cfg["run"].get("checkpoint_dir")
    result = run_sweep(trainer, data["unknown"], settings, s.seeds, base_seed=s.base_seed,
                       checkpoint_dir=None if checkpoint is None else Path(checkpoint) / method,
                       resume=bool(cfg["run"].get("resume")))
    evaluate = jax.jit(jax.vmap(trainer.evaluate, in_axes=(0, 0, None)))
    hparams = stack_settings(settings, result.runs)
    scores = {"unknown": np.asarray(result.evaluations["scores"][:, -1]),
              "known": np.asarray(evaluate(result.state, hparams, data["known"])["scores"])}
    for scenes, values in scores.items():                          # runs are setting-major: split, then seed
        values = values.reshape((len(order), len(s.seeds)) + values.shape[1:])
        for i, split in enumerate(order):
            out[f"{split}-{scenes}"] = values[i, :, :int(data[scenes]["num_eval"][i])]
    for name in TRAINING_CURVES:                                   # [runs, chunks]: mean over a chunk's updates
        curve = np.asarray(result.metrics[name.removeprefix("training_")]).mean(-1)
        out[name] = curve.reshape(len(order), len(s.seeds), -1)
    return out


def all_runs(cfg: dict, out_dir: Path) -> tuple[Settings, dict, dict, object, dict]:
    """{(split, method): {scenes: scores [seeds, M, 17]}}, the SplitData of each split, the bundle, and
    {method: {"wall_s", "cpu_s"}} of the runs done now (a cached run keeps the timing it was made with)."""
    s = settings(cfg)
    bundle, maps = load_bundle(s.data)
    cache = Path(out_dir) / "cache"
    cache.mkdir(parents=True, exist_ok=True)
    splits = {split: SplitData(bundle, maps, split, s.data) for split in s.table.splits}
    runs, timing = {}, {}
    for method in s.table.methods:
        path = cache / f"history-{method}-{_cache_key(s, method, bundle)}.npz"
        if not path.is_file():
            print(f"history: {method}: splits {list(s.table.splits)} x {len(s.seeds)} seeds", flush=True)
            wall, cpu = time.perf_counter(), time.process_time()
            out = run_method(s, splits, method, cfg)
            out["timing"] = np.asarray([time.perf_counter() - wall, time.process_time() - cpu])
            tmp = path.with_suffix(".tmp.npz")
            np.savez(tmp, **out)
            tmp.replace(path)
        with np.load(path) as z:
            out = {k: z[k] for k in z.files}
        timing[method] = {"wall_s": float(out["timing"][0]), "cpu_s": float(out["timing"][1])}
        for split in s.table.splits:
            runs[split, method] = {scenes: out[f"{split}-{scenes}"] for scenes in ("known", "unknown")}
            for name in TRAINING_CURVES:
                if name in out:
                    runs[split, method][name] = out[name][list(s.table.splits).index(split)]
    return s, runs, splits, bundle, timing


# ---------------------------------------------------------------------------------- metrics
def success_steps(scores: np.ndarray, moves: int) -> tuple[np.ndarray, np.ndarray]:
    """(success within `moves`, moves taken until the first success) from scores [..., T + 1]."""
    good = scores[..., 1:moves + 1] > SUCCESS_SCORE
    return good.any(-1), np.where(good.any(-1), good.argmax(-1) + 1, moves)


def per_seed(fn, scores: np.ndarray, select=None) -> np.ndarray:
    select = np.ones(scores.shape[1], bool) if select is None else select
    return np.asarray([float(fn(seed_scores[select])) for seed_scores in scores])


def _data_words(synthetic: bool) -> str:
    return "synthetic AVD" if synthetic else "AVD"


def _payload(s: Settings, bundle, reproduces: str, rows: list, published: list, timing: dict) -> dict:
    return {"timing": timing, "paper": "history", "reproduces": reproduces,
            "dataset": {"name": Path(s.data.bundle).name, "synthetic": bool(bundle.meta.get("synthetic", True)),
                        "splits": {str(k): list(v) for k, v in SPLITS.items() if k in s.table.splits}},
            "backbone": {"name": "resnet18 conv1..layer2", "weights": bundle.meta["backbone"]["weights"]},
            "seeds": len(s.seeds),
            "settings": {"data": dataclasses.asdict(s.data), "agent": s.agent,
                         "hparams": dataclasses.asdict(s.hparams)},
            "rows": rows, "published": published}


def table1(cfg: dict, out_dir: Path) -> Path:
    """Table I: SR at T = 16 per test scan and on average, three splits, six methods."""
    s, runs, splits, bundle, timing = all_runs(cfg, out_dir)
    rows = []
    for method in s.table.methods:
        averages = []
        for split in s.table.splits:
            scan_of_task = splits[split].tasks["unknown"]["scan"]
            scores = runs[split, method]["unknown"]
            per_scan = [per_seed(lambda x: success_steps(x, TABLE1_MOVES)[0].mean(), scores, scan_of_task == scan)
                        for scan in SPLITS[split]]
            rows += [row(method, "SR", sr, scan=scan, split=split) for scan, sr in zip(SPLITS[split], per_scan)]
            rows.append(row(method, "SR", np.mean(per_scan, 0), scan="split average", split=split))
            averages += per_scan
        rows.append(row(method, "SR", np.mean(averages, 0), scan="average"))
        for name in TRAINING_CURVES:                                   # learning curves: [seeds, chunks]
            if name in runs[s.table.splits[0], method]:
                curve = np.mean([runs[split, method][name] for split in s.table.splits], 0)
                rows += [row(method, name, curve[:, c], chunk=c + 1) for c in range(curve.shape[1])]
    published = [{"method": m, "scan": scan, "metric": "SR", "value": values[METHODS.index(m)], "data": "real AVD"}
                 for scan, values in PUBLISHED_TABLE1.items() for m in s.table.methods]
    return write_experiment(cfg["run"].get("results_name", "history_table1"),
                            _payload(s, bundle, "Table I", rows, published, timing), out_dir)


def table2(cfg: dict, out_dir: Path) -> Path:
    """Table II: APL and final score at T = 10 in known and unknown scenes (all splits' tasks together).
    The paper does not define its score; its Random 0.928 is out of reach of a mean over all tasks (a
    failed task ends at 0.8 or below, and Random fails most), so "score_given_success" (mean final
    score of the successful episodes) stands beside it and "score_all_tasks" is kept. Beyond the paper
    SR, SPL and the oracle's fewest moves to a good view (one value: the oracle is deterministic)."""
    s, runs, splits, bundle, timing = all_runs(cfg, out_dir)
    rows = []
    for method in s.table.methods:
        for scenes in ("known", "unknown"):
            scores = np.concatenate([runs[split, method][scenes] for split in s.table.splits], 1)
            optimal = np.concatenate([splits[split].tasks[scenes]["optimal"] for split in s.table.splits])
            success, steps = success_steps(scores, TABLE2_MOVES)
            final = scores[..., TABLE2_MOVES]                   # frozen after success: the good view's score
            for metric, values in (
                    ("APL", [metrics.average_path_length(a, b, TABLE2_MOVES) for a, b in zip(success, steps)]),
                    ("score_given_success", [f[a].mean() if a.any() else np.nan for f, a in zip(final, success)]),
                    ("score_all_tasks", final.mean(-1)),
                    ("SR", success.mean(-1)),
                    ("SPL", [metrics.spl(a, optimal, b) for a, b in zip(success, steps)]),
                    ("optimal_AS", [np.mean(optimal[optimal >= 0])])):
                rows.append(row(method, metric, np.asarray(values, np.float64), scenes=scenes))
    published = [{"method": m, "scenes": scenes, "metric": metric, "value": values[i], "data": "real AVD"}
                 for m, values in PUBLISHED_TABLE2.items() if m in s.table.methods
                 for i, (scenes, metric) in enumerate([("known", "APL"), ("known", "score"),
                                                       ("unknown", "APL"), ("unknown", "score")])]
    return write_experiment(cfg["run"].get("results_name", "history_table2"),
                            _payload(s, bundle, "Table II", rows, published, timing), out_dir)


def fig3(cfg: dict, out_dir: Path) -> Path:
    """Fig. 3: SR against the number of moves (1..16), known and unknown scenes; writes the PNG beside."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    s, runs, _, bundle, timing = all_runs(cfg, out_dir)
    words = _data_words(bool(bundle.meta.get("synthetic", True)))
    rows = []
    name = cfg["run"].get("results_name", "history_fig3")
    figure, axes = plt.subplots(1, 2, figsize=(10, 4), sharey=True)
    for ax, scenes in zip(axes, ("known", "unknown")):
        for method in s.table.methods:
            scores = np.concatenate([runs[split, method][scenes] for split in s.table.splits], 1)
            curve = np.stack([success_steps(scores, k)[0].mean(-1) for k in range(1, TABLE1_MOVES + 1)], 1)
            for k in range(TABLE1_MOVES):
                rows.append(row(method, "SR", curve[:, k], scenes=scenes, step=k + 1))
            mean = curve.mean(0)
            half = np.asarray([r["ci95"] for r in rows[-TABLE1_MOVES:]])
            steps = np.arange(1, TABLE1_MOVES + 1)
            ax.plot(steps, mean, marker="o", markersize=3, label=method)
            ax.fill_between(steps, mean - np.nan_to_num(half), mean + np.nan_to_num(half), alpha=0.2)
        ax.set_title(f"{scenes} scenes ({words}, {len(s.seeds)} seeds, 95% CI)")
        ax.set_xlabel("number of moves")
        ax.grid(alpha=0.3)
    axes[0].set_ylabel("success rate")
    axes[1].legend()
    figure.suptitle(f"Fig. 3 reproduced on {words}: SR against the number of moves")
    figure.tight_layout()
    png = save_figure(figure, Path(out_dir) / f"{name}.png", dpi=120)
    payload = _payload(s, bundle, "Fig. 3", rows, [], timing)
    payload["plot"] = png.name
    return write_experiment(name, payload, out_dir)


EXPERIMENTS = {"table1": table1, "table2": table2, "fig3": fig3}


# ---------------------------------------------------------------------------------- report
def _cell(rows, **where) -> str:
    for r in rows:
        if all(r.get(k) == v for k, v in where.items()):
            ci = "" if not np.isfinite(r["ci95"]) else f" ± {r['ci95']:.3f}"
            return f"{r['mean']:.3f}{ci}"
    return ""


def _published(doc, **where) -> str:
    for p in doc.get("published", []):
        if all(p.get(k) == v for k, v in where.items()):
            return f"{p['value']:.3f}"
    return ""


def report_section(results_dir) -> str:
    results_dir = Path(results_dir)
    docs = {}
    for name in ("history_table1", "history_table2", "history_fig3"):
        path = results_dir / f"{name}.json"
        if path.is_file():
            try:
                docs[name] = read_experiment(path)
            except ValueError:
                pass
    if not docs:
        return "_No history-paper results yet: run `aodjax train experiments/configs/history_*.toml`._\n"
    words = _data_words(next(iter(docs.values())).get("dataset", {}).get("synthetic", True))
    out = [f"Ours: mean ± 95% interval over seeds on {words}; published: the paper on the real AVD (a "
           "reference only, other data). Success = target detector score > 0.8. Random and Forward are not "
           "trained (one rollout per seed).", ""]
    any_doc = next(iter(docs.values()))
    out += [_choices(any_doc), ""]
    if "history_table1" in docs:
        doc = docs["history_table1"]
        methods = list(dict.fromkeys(r["method"] for r in doc["rows"]))
        out += [f"**Table I ({words}): SR at T = 16 per test scan, {doc['seeds']} seeds** "
                "(ours / published real-AVD)", "",
                "| split | scan | " + " | ".join(methods) + " |", "|---|---|" + "---|" * len(methods)]
        for split, scans in SPLITS.items():
            for scan in scans:
                out.append(f"| {split} | {scan} | " + " | ".join(
                    f"{_cell(doc['rows'], method=m, scan=scan)} / {_published(doc, method=m, scan=scan)}"
                    for m in methods) + " |")
        for split in SPLITS:
            out.append(f"| {split} | split average | " + " | ".join(
                _cell(doc["rows"], method=m, scan="split average", split=split) for m in methods) + " |")
        out.append("| | average | " + " | ".join(
            f"{_cell(doc['rows'], method=m, scan='average')} / {_published(doc, method=m, scan='average')}"
            for m in methods) + " |")
        for metric, what in (("training_success", "Training success (episodes of T = 5, the revisit rule"),
                             ("training_entropy", "Policy entropy in training (nats, uniform = 1.79")):
            chunks = sorted({r["chunk"] for r in doc["rows"] if r["metric"] == metric})
            if chunks:
                out += ["", f"{what}; mean over the splits and seeds), after each chunk of updates: " + "; ".join(
                    f"{m} " + ", ".join(_cell(doc["rows"], method=m, metric=metric, chunk=c).split(" ")[0]
                                         for c in chunks)
                    for m in methods if _cell(doc["rows"], method=m, metric=metric, chunk=chunks[0]))]
        out.append("")
    if "history_table2" in docs:
        doc = docs["history_table2"]
        methods = list(dict.fromkeys(r["method"] for r in doc["rows"]))
        out += [f"**Table II ({words}): APL and final score at T = 10, {doc['seeds']} seeds** "
                "(ours / published real-AVD; the all-tasks score, SR, SPL and the oracle's fewest moves are "
                "beyond the paper)", "",
                "The paper does not say what its score averages; we read it as the mean final score of the "
                "successful episodes: over all tasks Random's 0.928 is out of reach (its SR is 0.298 at T = 16 "
                "in Table I, and a failed task ends at 0.8 or below), so the mean over all tasks is beside it.", "",
                "| method | APL known | score given success, known | APL unknown | score given success, unknown "
                "| score all tasks, known | score all tasks, unknown | SR unknown | SPL unknown |",
                "|---|---|---|---|---|---|---|---|---|"]
        for m in methods:
            cells = [f"{_cell(doc['rows'], method=m, scenes=sc, metric=me)} / "
                     f"{_published(doc, method=m, scenes=sc, metric=paper_metric)}"
                     for sc, me, paper_metric in (("known", "APL", "APL"),
                                                  ("known", "score_given_success", "score"),
                                                  ("unknown", "APL", "APL"),
                                                  ("unknown", "score_given_success", "score"))]
            cells += [_cell(doc["rows"], method=m, scenes=sc, metric=me)
                      for sc, me in (("known", "score_all_tasks"), ("unknown", "score_all_tasks"),
                                     ("unknown", "SR"), ("unknown", "SPL"))]
            out.append(f"| {m} | " + " | ".join(cells) + " |")
        out += ["", "Oracle (BFS) fewest moves to a good view, mean over the evaluation tasks that have one: "
                "known "
                f"{_cell(doc['rows'], method=methods[0], scenes='known', metric='optimal_AS')}, unknown "
                f"{_cell(doc['rows'], method=methods[0], scenes='unknown', metric='optimal_AS')}.", ""]
    if "history_fig3" in docs:
        doc = docs["history_fig3"]
        out += [f"**Fig. 3 ({words}): SR against the number of moves** — ![fig3]({doc.get('plot')})", ""]
        methods = list(dict.fromkeys(r["method"] for r in doc["rows"]))
        for scenes in ("known", "unknown"):
            out += [f"{scenes} scenes:", "", "| moves | " + " | ".join(methods) + " |",
                    "|---|" + "---|" * len(methods)]
            for k in (1, 2, 4, 8, 12, 16):
                out.append(f"| {k} | " + " | ".join(_cell(doc["rows"], method=m, scenes=scenes, step=k)
                                                   for m in methods) + " |")
            out.append("")
    return "\n".join(out)


def _choices(doc: dict) -> str:
    st = doc.get("settings", {})
    data, agent, hp = st.get("data", {}), st.get("agent", {}), st.get("hparams", {})
    a = history.Config(**{k: tuple(v) if isinstance(v, list) else v for k, v in agent.items()})
    updates = a.num_chunks * a.updates_per_chunk
    timing = doc.get("timing", {})
    learned = [m for m in timing if m in history.METHODS]
    cost = ""
    if timing:
        wall, cpu = (sum(t[k] for t in timing.values()) for k in ("wall_s", "cpu_s"))
        cost = (f" Measured cost of these runs (training, compilation and test episodes, all splits and seeds): "
                f"{wall:.0f} s wall, {cpu:.0f} s CPU (the 2-core budget: 1200 s wall = 2400 s CPU; the wall "
                f"time is inflated when other jobs share the cores); learned methods "
                f"{sum(timing[m]['cpu_s'] for m in learned):.0f} s CPU.")
    return (f"Choices for the 20-minute 2-core budget: the stored ResNet-18 layer2 map (backbone weights "
            f"{doc.get('backbone', {}).get('weights')}) average-pooled to {tuple(data.get('pooled_size', ()))} "
            f"and standardised per channel; conv widths {a.conv_channels}, LSTM {a.lstm_size}, FC "
            f"{a.hidden_size}; {updates} REINFORCE updates of {a.batch_episodes} episodes (T = {a.episode_len}), "
            f"Adam lr {hp.get('learning_rate')}{_lr_schedule(hp)}, entropy bonus {hp.get('entropy_coef')} (not in "
            f"the paper), baseline = leave-one-out batch mean"
            f"{', advantages divided by their batch deviation' if hp.get('standardise_advantage') else ''}; test moves {a.test_policy!r} (\"argmax_unvisited\" is not in "
            f"the paper: argmax over the moves that do not lead back into the observed history); "
            f"{data.get('max_eval_tasks')} test tasks per split and scene kind. Why: the budget went into "
            "episodes and updates at a 4x4 map and narrow convs; the box (Eq. 5, per coordinate) and the "
            "pooled maps (per channel) are standardised with statistics of the split's training data only "
            "(its training tasks, its training scans' views; not in the paper), so that each input reaches "
            "the network at unit scale. The entropy bonus and the step size work against an early collapse "
            "of the softmax onto one move (the training-entropy curves below show how far from the uniform "
            "1.79 nats it stays). They were chosen in a one-off study (not a project command) with RM and "
            "Ours3 trained on split 1's training scans less two held out for validation (Home_002_1, Home_014_2; every scan is "
            "some split's test scan, these are split 3's), not on any test result; step-size decay and "
            "standardised advantages are offered and off. The paper's settings remain available "
            "(entropy_coef = 0, final_lr_fraction = 1, standardise_advantage = false). All splits and seeds "
            "of a method train in one compiled program (the split is a vmapped task-set index)." + cost)


def _lr_schedule(hp: dict) -> str:
    fraction = hp.get("final_lr_fraction", 1.0)
    return "" if fraction == 1.0 else f" falling linearly to {fraction}x over the updates (not in the paper)"
