"""The history experiments: per (split, method) greedy test episodes, cached, read into Table I, Table II
and Fig. 3."""

from __future__ import annotations

import dataclasses
import time
from functools import partial
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np

import aodjax.sweep
import aodjax.trainer
from aodjax import evaluation, jax_helpers, metrics, oracle
from aodjax.agents import baselines, history, history_data
from aodjax.atomic import save_npz_atomic
from aodjax.bundle import load_avd_bundle
from aodjax.envs import aod
from aodjax.results import row, write_experiment
from experiments.cache_key import cache_key
from experiments.context import RunContext, Runner
from experiments.history import settings as history_settings
from experiments.history.report import plot_fig3
from experiments.history.settings import (METHODS, PUBLISHED_TABLE1, PUBLISHED_TABLE2, SPLITS, SUCCESS_SCORE,
                                          TABLE1_MOVES, TABLE2_MOVES, TRAINING_CURVES, DataSettings, Settings,
                                          read_settings, validation_scans)

# The code whose source decides the cached per-task results (the agent and its data preparation, the
# environment, the baselines and the rollout, the sweep's seeding and chunk loop, this package's settings and data preparation): a change to
# any is a new cache key. What is computed from the cache (oracle distances, metrics) is recomputed every run.
RESULT_SOURCES = tuple(Path(module.__file__) for module in (history, history_data, jax_helpers, aod, baselines,
                                                             evaluation, aodjax.sweep, aodjax.trainer,
                                                             history_settings)) + (Path(__file__),)

# ---------------------------------------------------------------------------------- data
@dataclasses.dataclass(frozen=True)
class EvalTasks:
    """A fixed random subset of a split's tasks of one scene kind, for the test episodes."""
    views: np.ndarray           # int32 [M]: start views
    targets: np.ndarray         # int32 [M]: target instances
    scan: np.ndarray            # str [M]: the scan of each start view
    optimal: np.ndarray         # int [M]: the oracle's fewest moves to a good view, -1 where none


@dataclasses.dataclass(frozen=True)
class SplitData:
    """A bundle's arrays for one split: env params over the training tasks, pooled maps and the training
    scans' views (they standardise the maps), and the known- and unknown-scene evaluation tasks."""
    env: aod.EnvParams
    maps: np.ndarray
    train_views: np.ndarray
    tasks: dict[str, EvalTasks]     # "known" (training scans), "unknown" (test scans)

    def eval_tasks(self, scenes: str) -> tuple[np.ndarray, np.ndarray]:
        return self.tasks[scenes].views, self.tasks[scenes].targets

    def train_tasks(self) -> tuple[np.ndarray, np.ndarray]:
        return np.asarray(self.env.task_view), np.asarray(self.env.task_target)


def split_data(bundle, maps: np.ndarray, split: int, data: DataSettings, validation=()) -> SplitData:
    """validation: scans held out of the split's training scans; given, they take the test scans' place
    as the "unknown" scenes, and the split's test scans are in neither set (tuning)."""
    graph, scores = bundle.graph, bundle.scores
    test_scans = tuple(validation) or SPLITS[split]
    train_scans = [s for s in graph.scan_names if s not in test_scans and s not in SPLITS[split]]
    train_tasks = history_data.aod_tasks(graph, scores, train_scans, SUCCESS_SCORE)
    distance = oracle.distances_to_score(graph.next, scores, SUCCESS_SCORE)     # [N, K] BFS moves
    rng = np.random.default_rng(split)
    tasks = {}
    for scenes, (views, targets) in (("known", train_tasks),
                                     ("unknown", history_data.aod_tasks(graph, scores, test_scans, SUCCESS_SCORE))):
        pick = np.sort(rng.permutation(views.size)[:data.max_eval_tasks])
        views, targets = views[pick], targets[pick]
        tasks[scenes] = EvalTasks(views, targets, np.asarray(graph.scan_names)[graph.scan_of_view[views]],
                                  distance[views, targets])
    return SplitData(aod.make_env_params(graph, scores, tasks=train_tasks, success_score=SUCCESS_SCORE), maps,
                     np.flatnonzero(np.isin(graph.scan_of_view, [graph.scan_names.index(s) for s in train_scans])),
                     tasks)


def agent_data(splits: list[SplitData], scenes: str) -> history_data.HistoryData:
    """history_data.make_data with one task set per split (in `splits` order): the split's training tasks and
    its `scenes` evaluation tasks, padded to the most evaluation tasks of any split and scene kind, so that
    the known and unknown scenes' data have the same shapes (one compiled test serves both). The graph's
    tables are the same in every split's env."""
    size = max(tasks.views.size for sd in splits for tasks in sd.tasks.values())
    return history_data.make_data(splits[0].env, splits[0].maps, [sd.eval_tasks(scenes) for sd in splits],
                                  [sd.train_tasks() for sd in splits], [sd.train_views for sd in splits],
                                  eval_size=size)


def scenes_data(splits: dict[int, SplitData]) -> dict[str, history_data.HistoryData]:
    """agent_data of the known and of the unknown scenes, the splits in `splits` order: what every method of
    an experiment trains and tests on, built once."""
    return {scenes: agent_data(list(splits.values()), scenes) for scenes in ("known", "unknown")}


def load_bundle(data: DataSettings):
    bundle = load_avd_bundle(data.bundle)
    if bundle.spatial is None:
        raise ValueError(f"{data.bundle}: the bundle has no spatial map (spatial_rgb_resnet18.npy); "
                         "rerun `make precompute`")
    return bundle, history_data.pool_feature_maps(bundle.spatial, tuple(data.pooled_size))


# ---------------------------------------------------------------------------------- runs
def _cache_key(s: Settings, run: RunContext, method: str, bundle) -> str:
    """The key of a (method)'s cached results: settings, bundle files (meta.json's sha256 of the scores, the
    graph and the spatial map used) and the source of RESULT_SOURCES (experiments.cache_key)."""
    files = bundle.meta.get("files", {})
    bundle_hashes = [files.get(name, {}).get("sha256")
                     for name in ("scores.npy", "graph.npz", bundle.meta.get("spatial"))]
    return cache_key([dataclasses.asdict(s.data), s.agent, dataclasses.asdict(s.hparams), run.seeds,
                      run.settings.base_seed, s.table.splits, method, bundle_hashes], RESULT_SOURCES)


def run_method(s: Settings, run: RunContext, splits: dict[int, SplitData], method: str, data: dict) -> dict:
    """Greedy test episodes of T = 16 moves: {"<split>-<scenes>": scores [seeds, M, 17]} (target score after
    each move), data = scenes_data(splits). A learned method trains every split and seed in one sweep (the
    split is HParams.task_set)."""
    _, test_env = history.env_configs(history.Config(**s.agent))
    order = list(splits)
    out = {}
    if method in baselines.FLOORS:
        for scenes in ("known", "unknown"):
            for split in order:
                views, targets = splits[split].eval_tasks(scenes)
                episodes = floor_episodes(method, run.keys(), data[scenes].env, test_env, views, targets)
                out[f"{split}-{scenes}"] = np.asarray(data[scenes].env.score)[np.asarray(episodes.views),
                                                                              targets[None, :, None]]
        return out
    trainer = history.make_train(history.Config(method=method, **{**s.agent, "eval_len": TABLE1_MOVES}))
    hparams_per_set = [s.hparams.replace(task_set=i) for i in range(len(order))]
    result = run.sweep(trainer, data["unknown"], hparams_per_set, method, f"history {method}",
                       test_sets={"known": data["known"]})
    scores = {"unknown": np.asarray(result.evaluations["scores"][:, -1]),
              "known": np.asarray(result.final_tests["known"]["scores"])}
    for scenes, values in scores.items():                          # runs are setting-major: split, then seed
        values = values.reshape((len(order), len(run.seeds)) + values.shape[1:])
        for i, split in enumerate(order):
            out[f"{split}-{scenes}"] = values[i, :, :int(data[scenes].num_eval[i])]
    for name in TRAINING_CURVES:                                   # [runs, chunks]: mean over a chunk's updates
        curve = np.asarray(result.metrics[name.removeprefix("training_")]).mean(-1)
        out[name] = curve.reshape(len(order), len(run.seeds), -1)
    return out


@partial(jax.jit, static_argnames=("method", "test_env"))
def floor_episodes(method: str, keys: jax.Array, env: aod.EnvParams, test_env: aod.EnvConfig, views, targets):
    """The test episodes (T = 16) of the floor `method` from the tasks (views, targets), one draw per key
    (a run's: RunContext.keys()); leaves [S, M, ...]. One compiled program per floor and task count."""
    env = env.replace(max_steps=jnp.asarray(TABLE1_MOVES, jnp.int32))
    policy = baselines.floor_policy(method, env.next)
    return jax.vmap(lambda key: evaluation.run_tasks(policy, key, env, test_env, views, targets,
                                                      TABLE1_MOVES))(keys)


def all_runs(s: Settings, run: RunContext) -> tuple[dict, dict, object, dict]:
    """{(split, method): {scenes: scores [seeds, M, 17]}}, the SplitData of each split, the bundle, and
    {method: {"wall_s", "cpu_s"}} of the runs done now (a cached run keeps the timing it was made with)."""
    bundle, maps = load_bundle(s.data)
    cache = run.out_dir / "cache"
    cache.mkdir(parents=True, exist_ok=True)
    splits = {split: split_data(bundle, maps, split, s.data) for split in s.table.splits}
    runs, timing, data = {}, {}, None
    for method in s.table.methods:
        path = cache / f"history-{method}-{_cache_key(s, run, method, bundle)}.npz"
        if not path.is_file():
            print(f"history: {method}: splits {list(s.table.splits)} x {len(run.seeds)} seeds", flush=True)
            data = data or scenes_data(splits)                     # not built when every method is cached
            wall, cpu = time.perf_counter(), time.process_time()
            out = run_method(s, run, splits, method, data)
            out["timing"] = np.asarray([time.perf_counter() - wall, time.process_time() - cpu])
            save_npz_atomic(path, **out)
        with np.load(path) as z:
            out = {k: z[k] for k in z.files}
        timing[method] = {"wall_s": float(out["timing"][0]), "cpu_s": float(out["timing"][1])}
        for split in s.table.splits:
            runs[split, method] = {scenes: out[f"{split}-{scenes}"] for scenes in ("known", "unknown")}
            for name in TRAINING_CURVES:
                if name in out:
                    runs[split, method][name] = out[name][list(s.table.splits).index(split)]
    return runs, splits, bundle, timing


# ---------------------------------------------------------------------------------- metrics
def success_steps(scores: np.ndarray, moves: int) -> tuple[np.ndarray, np.ndarray]:
    """(success within `moves`, moves taken until the first success) from scores [..., T + 1]."""
    good = scores[..., 1:moves + 1] > SUCCESS_SCORE
    return good.any(-1), np.where(good.any(-1), good.argmax(-1) + 1, moves)


def per_seed(fn, scores: np.ndarray, select=None) -> np.ndarray:
    select = np.ones(scores.shape[1], bool) if select is None else select
    return np.asarray([float(fn(seed_scores[select])) for seed_scores in scores])



def _payload(s: Settings, run: RunContext, bundle, reproduces: str, rows: list, published: list, timing: dict) -> dict:
    return {"timing": timing, "paper": "history", "reproduces": reproduces,
            "dataset": {"name": Path(s.data.bundle).name, "synthetic": bool(bundle.meta.get("synthetic", True)),
                        "splits": {str(k): list(v) for k, v in SPLITS.items() if k in s.table.splits}},
            "backbone": {"name": "resnet18 conv1..layer2", "weights": bundle.meta["backbone"]["weights"]},
            "seeds": len(run.seeds), "devices": jax.device_count(),   # the per_seed values depend on it (README)
            "settings": {"data": dataclasses.asdict(s.data), "agent": s.agent,
                         "hparams": dataclasses.asdict(s.hparams)},
            "rows": rows, "published": published}


def table1(s: Settings, run: RunContext) -> Path:
    """Table I: SR at T = 16 per test scan and on average, three splits, six methods."""
    runs, splits, bundle, timing = all_runs(s, run)
    rows = []
    for method in s.table.methods:
        averages = []
        for split in s.table.splits:
            scan_of_task = splits[split].tasks["unknown"].scan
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
                 for scan, values in PUBLISHED_TABLE1.items() for m in s.table.methods if m in METHODS]
    return write_experiment(run.results_name, _payload(s, run, bundle, "Table I", rows, published, timing), run.out_dir)


def table2(s: Settings, run: RunContext) -> Path:
    """Table II: APL and final score at T = 10 in known and unknown scenes (all splits' tasks together).
    The paper does not define its score; its Random 0.928 is out of reach of a mean over all tasks (a
    failed task ends at 0.8 or below, and Random fails most), so "score_given_success" (mean final
    score of the successful episodes) stands beside it and "score_all_tasks" is kept. Beyond the paper
    SR, SPL and the oracle's fewest moves to a good view (one value: the oracle is deterministic)."""
    runs, splits, bundle, timing = all_runs(s, run)
    rows = []
    for method in s.table.methods:
        for scenes in ("known", "unknown"):
            scores = np.concatenate([runs[split, method][scenes] for split in s.table.splits], 1)
            optimal = np.concatenate([splits[split].tasks[scenes].optimal for split in s.table.splits])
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
    return write_experiment(run.results_name, _payload(s, run, bundle, "Table II", rows, published, timing),
                            run.out_dir)


def fig3(s: Settings, run: RunContext) -> Path:
    """Fig. 3: SR against the number of moves (1..16), known and unknown scenes; writes the PNG beside."""
    runs, _, bundle, timing = all_runs(s, run)
    rows = []
    for scenes in ("known", "unknown"):
        for method in s.table.methods:
            scores = np.concatenate([runs[split, method][scenes] for split in s.table.splits], 1)
            curve = np.stack([success_steps(scores, k)[0].mean(-1) for k in range(1, TABLE1_MOVES + 1)], 1)
            rows += [row(method, "SR", curve[:, k], scenes=scenes, step=k + 1) for k in range(TABLE1_MOVES)]
    png = plot_fig3(rows, s.table.methods, len(run.seeds), bool(bundle.meta.get("synthetic", True)),
                    run.out_dir / f"{run.results_name}.png")
    payload = _payload(s, run, bundle, "Fig. 3", rows, [], timing)
    payload["plot"] = png.name
    return write_experiment(run.results_name, payload, run.out_dir)


def tune(s: Settings, run: RunContext) -> Path:
    """The settings not in the paper chosen on validation scans only (docs/decisions.md D4.6): for each
    split, [tune] validation_count scans drawn from its training scans are held out; each [tune] method
    trains on the rest with each entropy_coef and is tested greedily (T = 16, the config's test policy) on
    the held-out scans. The chosen value has the best validation SR averaged over the splits and methods."""
    t = s.tune
    bundle, maps = load_bundle(s.data)
    held_out = {split: validation_scans(bundle.graph.scan_names, split, t.validation_count, t.validation_seed)
                for split in s.table.splits}
    splits = {split: split_data(bundle, maps, split, s.data, validation=held_out[split]) for split in s.table.splits}
    rows, score, timing, data = [], {}, {}, scenes_data(splits)
    for coef in t.entropy_coefs:
        tried = dataclasses.replace(s, hparams=s.hparams.replace(entropy_coef=float(coef)))
        run_of_coef = dataclasses.replace(run, checkpoint_dir=None if run.checkpoint_dir is None
                                          else run.checkpoint_dir / f"entropy_{coef:g}")
        for method in t.methods:
            wall, cpu = time.perf_counter(), time.process_time()
            out = run_method(tried, run_of_coef, splits, method, data)
            timing[f"{method} entropy_coef={coef:g}"] = {"wall_s": time.perf_counter() - wall,
                                                          "cpu_s": time.process_time() - cpu}
            per_split = [per_seed(lambda x: success_steps(x, TABLE1_MOVES)[0].mean(), out[f"{split}-unknown"])
                         for split in s.table.splits]
            rows += [row(method, "SR", sr, split=split, scenes="validation", entropy_coef=float(coef))
                     for split, sr in zip(s.table.splits, per_split)]
            average = np.mean(per_split, axis=0)
            rows.append(row(method, "SR", average, split="average", scenes="validation", entropy_coef=float(coef)))
            score.setdefault(float(coef), []).append(float(average.mean()))
    chosen = max(score, key=lambda coef: (np.mean(score[coef]), -coef))   # ties: the smaller bonus
    payload = _payload(s, run, bundle, "settings chosen on validation scans (not a table of the paper)", rows, [],
                       timing)
    payload.update(validation_scans={str(k): list(v) for k, v in held_out.items()},
                   chosen={"entropy_coef": chosen}, tune=dataclasses.asdict(t))
    return write_experiment(run.results_name, payload, run.out_dir)


RUNNERS = {name: Runner(read_settings, run) for name, run in
           (("table1", table1), ("table2", table2), ("fig3", fig3), ("tune", tune))}
