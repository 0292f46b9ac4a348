"""The TAM experiments: each trains its methods x seeds in one sweep, tests them from every test task and
writes results/<name>.json with the paper's numbers beside ours in `published`.

The methods tables (Table 3 at 1x, 4x and 16x the paper's learning steps) keep their sweeps' test
evaluations in <out_dir>/cache/ under a hash of everything that decides the training but its length
(data, agent settings but num_chunks, methods, seeds, the bundle's files, the source of RESULT_SOURCES):
training does not depend on the number of chunks, so the first 40 chunks of a 160-chunk run are the
4x run, and a config whose evaluation points a cached run holds reads them instead of training. Beside
them the cache keeps each finished sweep's final state, under the same hash without the test settings
(TEST_SETTINGS) and with num_chunks: a config that differs only in how it tests (Table 3 under plain
argmax) tests that state instead of training it again. A longer run keeps, under the same hash, its
states after the chunk counts of [sweep] keep_states (the 16x run's state after the paper's 10 chunks).
`make clean-results` removes the cache."""

from __future__ import annotations

import dataclasses
import functools
import hashlib
import json
import time
from pathlib import Path

import jax
import numpy as np

import aodjax.sweep
import aodjax.trainer
from aodjax import evaluation, jax_helpers
from aodjax.agents import baselines, dqn, dqn_data, dqn_network
from aodjax.atomic import save_npz_atomic
from aodjax.bundle import load_avd_bundle
from aodjax.config import ConfigError
from aodjax.envs import aod
from aodjax.evaluation import evaluation_metrics, steps_to_end
from aodjax.results import paired_difference, row, write_experiment
from aodjax.sweep import KeptState, plan_runs
from experiments.context import RunContext
from experiments.tam.report import plot_fig7, plot_fig8, plot_learning_curves
from experiments.tam.settings import (PUBLISHED, TAM_TEST_SCANS, DataSettings, default_budget, method_hparams,
                                      read_settings)


def _load(data: DataSettings, state_space: str | None = None):
    bundle = load_avd_bundle(data.bundle)
    state_space = state_space or data.state_space
    missing = [m for m in dqn_data.STATE_SPACES[state_space] if m not in bundle.features]
    if missing:
        raise ConfigError(f"{data.bundle}: state space {state_space!r} needs {missing[0]!r} features; the bundle "
                          f"has {', '.join(sorted(bundle.features)) or 'none'}")
    tam_data, summary = dqn_data.make_data(
        bundle.graph, bundle.features, state_space, data.train_scans, data.test_scans,
        scores=bundle.scores, train_episode_steps=data.train_episode_steps,
        normalisation=data.normalisation, visibility=data.visibility,
        target_position=bundle.require_target_position() if state_space == "oracle" else None)
    return bundle, tam_data, summary


def _sweep(run: RunContext, agent: dqn.Config, tam_data, settings: list[dqn.HParams], label: str,
           evaluate_every: int | None = None, keep_states: tuple[int, ...] = ()):
    """(SweepResult, seconds it took); checkpoints of the sweep in <checkpoint_dir>/<label>."""
    start = time.perf_counter()
    result = run.sweep(dqn.make_train(agent), tam_data, settings, label.replace("+", "_"), label, evaluate_every,
                       keep_states)
    return result, time.perf_counter() - start


# The code whose source decides a sweep's cached test evaluations (the agent, its data preparation and
# network, the environment, the rollout, the sweep's seeding and chunk loop, this file): a change to any is a
# new cache key.
RESULT_SOURCES = tuple(Path(module.__file__) for module in (dqn, dqn_data, dqn_network, jax_helpers, aod, evaluation,
                                                             baselines, aodjax.sweep, aodjax.trainer)
                       ) + (Path(__file__),)


# The agent settings only Trainer.evaluate reads: a trained state serves every value of them.
TEST_SETTINGS = ("test_policy", "test_network")


def _cache_key(data: DataSettings, agent: dqn.Config, settings: list[dqn.HParams], seeds, base_seed: int,
               bundle, ignored: tuple[str, ...] = ("num_chunks",)) -> str:
    files = bundle.meta.get("files", {})
    bundle_hashes = sorted((name, record.get("sha256")) for name, record in files.items())
    source = hashlib.sha256(b"".join(path.read_bytes() for path in RESULT_SOURCES)).hexdigest()
    agent_settings = {k: v for k, v in dataclasses.asdict(agent).items() if k not in ignored}
    text = json.dumps([dataclasses.asdict(data), agent_settings, [jax.tree.map(np.asarray, h) for h in settings],
                       list(seeds), base_seed, bundle_hashes, source], sort_keys=True, default=str)
    return hashlib.sha256(text.encode()).hexdigest()[:16]


@dataclasses.dataclass
class Evaluations:
    """Test evaluations of a sweep: leaves [R, E, ...] after each of `chunks` (E) chunks."""
    runs: list
    evaluations: dict
    chunks: list[int]
    seconds: float          # the training time of this run (0 when read from the cache)
    reused: bool            # read from the cache, not trained now
    cached_training: dict | None = None   # on reuse: {"chunks", "seconds"} of the training that made them;
    # "tested_now": its trained state after that many chunks was read from the cache and tested now


def cached_sweep(run: RunContext, agent: dqn.Config, tam_data, settings, label: str, evaluate_every: int, data,
                 bundle, keep_states: tuple[int, ...] = ()) -> Evaluations:
    """The sweep's evaluations after every `evaluate_every` chunks and the last, from the cache when a run
    with the same key (module docstring) holds them all; else, when only the last is wanted and a run that
    differs only in TEST_SETTINGS left its trained state after this many chunks, that state tested now;
    else trained, its evaluations merged into the cache and its final state, and those after the chunk
    counts of keep_states, kept there."""
    runs = plan_runs(len(settings), run.seeds)
    key = functools.partial(_cache_key, data, agent, settings, run.seeds, run.settings.base_seed, bundle)
    path = run.out_dir / "cache" / f"tam-sweep-{key()}.npz"

    def state_path(num_chunks: int) -> Path:
        trained = dataclasses.replace(agent, num_chunks=num_chunks)
        state_key = _cache_key(data, trained, settings, run.seeds, run.settings.base_seed, bundle, TEST_SETTINGS)
        return run.out_dir / "cache" / f"tam-state-{state_key}.npz"
    wanted = aodjax.sweep.evaluation_points(agent.num_chunks, evaluate_every or None)
    cached, seconds = {}, 0.0
    if path.is_file():
        with np.load(path) as z:
            names = [k.removeprefix("eval/") for k in z.files if k.startswith("eval/")]
            cached = {int(c): {n: z[f"eval/{n}"][:, e] for n in names} for e, c in enumerate(z["chunks"])}
            seconds = float(z["seconds"])
    if all(c in cached for c in wanted):
        print(f"{label}: evaluations after chunks {wanted[0]}..{wanted[-1]} from {path}", flush=True)
        return Evaluations(runs, _stacked(cached, wanted), wanted, 0.0, True,
                           {"chunks": max(cached), "seconds": seconds})
    final_state = state_path(agent.num_chunks)
    if wanted == [agent.num_chunks] and final_state.is_file():
        with np.load(final_state) as z:
            leaves = [z[f"leaf/{i}"] for i in range(len(z.files) - 1)]
            trained_seconds = float(z["seconds"])
        print(f"{label}: the trained state of {final_state} tested under this config's test settings", flush=True)
        new = aodjax.sweep.evaluate_sweep(dqn.make_train(agent), tam_data, settings, run.seeds, leaves)
        _merge_into_cache(path, cached, new, wanted, trained_seconds)
        return Evaluations(runs, new, wanted, 0.0, True,
                           {"chunks": agent.num_chunks, "seconds": trained_seconds, "tested_now": True})
    result, seconds = _sweep(run, agent, tam_data, settings, label, evaluate_every or None, keep_states)
    new = jax.tree.map(np.asarray, result.evaluations)
    _merge_into_cache(path, cached, new, list(result.evaluation_chunks), seconds)
    kept = {**result.kept_states, agent.num_chunks: KeptState(aodjax.sweep.storable_leaves(result.state), seconds)}
    for num_chunks, state in kept.items():
        save_npz_atomic(state_path(num_chunks), seconds=np.float64(max(state.seconds, 0.0)),
                        **{f"leaf/{i}": x for i, x in enumerate(state.leaves)})
    return Evaluations(runs, new, list(result.evaluation_chunks), seconds, False)


def _merge_into_cache(path: Path, cached: dict, new: dict, chunks: list[int], seconds: float) -> None:
    """The cache file of a sweep's evaluations: those held before and the new ones (leaves [R, E, ...])."""
    merged = {**cached, **{c: {n: v[:, e] for n, v in new.items()} for e, c in enumerate(chunks)}}
    order = sorted(merged)
    save_npz_atomic(path, chunks=np.asarray(order), seconds=np.float64(max(seconds, 0.0)),
                    **{f"eval/{n}": v for n, v in _stacked(merged, order).items()})


def _stacked(by_chunk: dict, chunks: list[int]) -> dict:
    return {n: np.stack([by_chunk[c][n] for c in chunks], axis=1) for n in by_chunk[chunks[0]]}


def _per_setting(tree, runs, setting):
    """Leaves [R, ...] -> the rows of one setting, seeds in order: [S, ...]."""
    index = [i for i, r in enumerate(runs) if r.setting == setting]
    return jax.tree.map(lambda x: np.asarray(x)[index], tree)


# ------------------------------------------------------------------------------------------- rows
def test_rows(evaluation: dict, method: str, scans, budgets, **where) -> list[dict]:
    """Result rows of one method from per-seed evaluations (leaves [S, G, B] or [S, G]): SR at every budget,
    AS and SPL at the default budget, per test scan and for the scans' average (the paper's "Average" is
    the mean of the two scans), and optimal_AS per scan."""
    rows = []
    for metric in ("SR", "AS", "SPL"):
        values = np.asarray(evaluation[metric], np.float64)
        for bi, budget in enumerate(budgets):
            if metric != "SR" and budget != default_budget(budgets):
                continue
            per_scan = values[:, :, bi]
            for g, scan in enumerate(scans):
                rows.append(row(method, metric, per_scan[:, g], scan=scan, budget=budget, **where))
            with np.errstate(all="ignore"):
                average = np.nanmean(per_scan, 1) if metric == "AS" else per_scan.mean(1)
            rows.append(row(method, metric, average, scan="average", budget=budget, **where))
    optimal = np.asarray(evaluation["optimal_AS"], np.float64)
    for g, scan in enumerate(scans):
        rows.append(row(method, "optimal_AS", optimal[:, g], scan=scan, **where))
    rows.append(row(method, "optimal_AS", optimal.mean(1), scan="average", **where))
    return rows



def published_rows(table: str, label_key: str, scans) -> list[dict]:
    """The paper's cells of `table` (real AVD), keyed like our rows (label_key: method, oda, state_space)."""
    out = []
    for label, values in PUBLISHED[table].items():
        where = {"method": "TAM", label_key: label} if label_key != "method" else {"method": label}
        for m, metric in enumerate(("SR", "AS")):
            for s, scan in enumerate(list(TAM_TEST_SCANS) + ["average"]):
                if scan in scans or scan == "average":
                    out.append({**where, "scan": scan, "metric": metric, "value": values[3 * m + s],
                                "dataset": "real AVD"})
    return out


def _payload(reproduces: str, bundle, data: DataSettings, agent: dqn.Config, seeds, rows, published, summary, seconds, **extra):
    return {"paper": "TAM", "reproduces": reproduces,
            "dataset": {"name": bundle.path.name, "synthetic": bool(bundle.meta.get("synthetic", True)),
                        "bundle": str(data.bundle), "scans_train": list(data.train_scans),
                        "scans_test": list(data.test_scans), "state_space": data.state_space,
                        "normalisation": data.normalisation, "tasks": summary},
            "backbone": {"name": bundle.backbone, "weights": bundle.weights},
            "test_policy": agent.test_policy, "test_network": agent.test_network,
            "budget": default_budget(agent.budgets), "seeds": len(seeds), "rows": rows, "published": published,
            "train_seconds": seconds, **extra}


def _final(result) -> dict:
    return jax.tree.map(lambda x: np.asarray(x)[:, -1], result.evaluations)


# ------------------------------------------------------------------------------------- experiments
def methods_table(cfg: dict, run: RunContext) -> Path:
    """Methods trained side by side and tested after the last chunk, with the floors: Table 3 (the five
    DQN-based methods after 4650 learning steps, or k times as many) and the readings of the action memory.
    With [sweep] evaluate_every, also the learning curves (SR at the default budget after every
    evaluate_every chunks) of every method, in one figure. Paired differences TAM - baseline over the same
    seeds: in `paired_differences` (paired_difference_rows)."""
    data, agent, sweep, shared = read_settings(cfg)
    bundle, tam_data, summary = _load(data)
    settings = [method_hparams(m, shared) for m in sweep.methods]
    trained = cached_sweep(run, agent, tam_data, settings, "methods", sweep.evaluate_every, data, bundle,
                           sweep.keep_states)
    final = jax.tree.map(lambda x: x[:, -1], trained.evaluations)
    rows = [r for i, m in enumerate(sweep.methods)
            for r in test_rows(_per_setting(final, trained.runs, i), m, data.test_scans, agent.budgets)]
    budget = default_budget(agent.budgets)
    steps = [c * agent.chunk_steps for c in trained.chunks]
    extra = {}
    if sweep.evaluate_every:
        for i, m in enumerate(sweep.methods):
            curve = _per_setting(trained.evaluations, trained.runs, i)                        # [S, E, G, B]
            for e, step in enumerate(steps):
                rows += [r for r in test_rows(jax.tree.map(lambda x: x[:, e], curve), m, data.test_scans,
                                              agent.budgets, step=step)
                         if r["metric"] == "SR" and r["budget"] == budget]
        plot = f"{cfg['experiment']['name']}_curves.png"
        plot_learning_curves(rows, list(data.test_scans) + ["average"], sweep.methods, run.out_dir / plot,
                             cfg["experiment"].get("reproduces", "") or cfg["experiment"]["name"])
        extra = {"plots": [plot], "evaluation_steps": steps}
    paired = paired_difference_rows(rows, "TAM", [m for m in sweep.methods if m != "TAM"], budget) \
        if "TAM" in sweep.methods else []
    rows += floor_rows(sweep.floors, tam_data, agent, shared, run, data.test_scans)
    reproduces = cfg["experiment"].get("reproduces", "")
    published = published_rows("Table 3", "method", data.test_scans) if reproduces == "Table 3" else []
    payload = _payload(reproduces, bundle, data, agent, run.seeds, rows, published, summary, trained.seconds,
                       learning_steps=agent.chunk_steps * agent.num_chunks, paired_differences=paired,
                       reused_cached_training=trained.reused, cached_training=trained.cached_training, **extra)
    return write_experiment(run.results_name,
                            {**payload, "departures": dict(cfg.get("departures", {}))}, run.out_dir)


def paired_difference_rows(rows: list[dict], method: str, baselines_: list[str], budget: int) -> list[dict]:
    """SR at `budget` of `method` minus each baseline's, seed by seed (aodjax.results.paired_difference), for
    every row of `method` at that budget (each scan, the average, each evaluation step): rows with the
    method, baseline, metric "SR_difference", the where-keys of the SR rows, mean, ci95, n and per_seed
    (the per-seed differences)."""
    def where(r):
        return {k: v for k, v in r.items() if k not in ("method", "metric", "mean", "ci95", "n", "per_seed")}

    ours = [r for r in rows if r["method"] == method and r["metric"] == "SR" and r.get("budget") == budget]
    out = []
    for baseline in baselines_:
        for r in ours:
            other = next((b for b in rows if b["method"] == baseline and b["metric"] == "SR"
                          and where(b) == where(r)), None)
            if other is None:
                continue
            mean, ci, n = paired_difference(r["per_seed"], other["per_seed"])
            out.append({"method": method, "baseline": baseline, "metric": "SR_difference", **where(r),
                        "mean": mean, "ci95": ci, "n": n,
                        "per_seed": [a - b for a, b in zip(r["per_seed"], other["per_seed"])]})
    return out


def table5_oda(cfg: dict, run: RunContext) -> Path:
    """Table 5: the detector accuracy (ODA) of the observed box, 0.7 .. 1.0, in both ODA_READINGS. "test":
    one model per (method, seed), trained at [hparams] oda, tested at every ODA; "train_and_test": one
    model per (method, ODA, seed), trained and tested at that ODA."""
    data, agent, sweep, shared = read_settings(cfg)
    bundle, tam_data, summary = _load(data)
    trained = [(m, reading, oda) for m in sweep.methods for reading in sweep.oda_readings
               for oda in ((None,) if reading == "test" else sweep.oda)]
    settings = [method_hparams(m, shared) if oda is None else method_hparams(m, shared, oda=oda, test_oda=oda)
                for m, _, oda in trained]
    result, seconds = _sweep(run, agent, tam_data, settings, "oda")
    final = _final(result)
    # The models trained at [hparams] oda, each tested again at every ODA of the sweep: one evaluation of
    # their final states, copied once per test ODA and placed as the sweep placed them.
    retested = [(i, test_oda) for i, (_, _, oda) in enumerate(trained) if oda is None for test_oda in sweep.oda]
    if retested:
        index = {(r.setting, r.seed): k for k, r in enumerate(result.runs)}
        order = [index[i, seed] for i, _ in retested for seed in run.seeds]
        evaluations = aodjax.sweep.evaluate_sweep(
            dqn.make_train(agent), tam_data, [settings[i].replace(test_oda=np.float32(o)) for i, o in retested],
            run.seeds, [x[order] for x in aodjax.sweep.storable_leaves(result.state)])
        retest_final = jax.tree.map(lambda x: x[:, 0], evaluations)
        retest_runs = plan_runs(len(retested), run.seeds)
    rows = []
    for i, (m, reading, oda) in enumerate(trained):
        if oda is not None:
            rows += test_rows(_per_setting(final, result.runs, i), m, data.test_scans, agent.budgets, oda=oda,
                              oda_reading=reading)
            continue
        for k in [k for k, (j, _) in enumerate(retested) if j == i]:
            rows += test_rows(_per_setting(retest_final, retest_runs, k), m, data.test_scans, agent.budgets,
                              oda=retested[k][1], oda_reading=reading)
    payload = _payload("Table 5", bundle, data, agent, run.seeds, rows, published_rows("Table 5", "oda", data.test_scans),
                       summary, seconds)
    return write_experiment(run.results_name,
                            {**payload, "departures": dict(cfg.get("departures", {}))}, run.out_dir)


def table6_state(cfg: dict, run: RunContext) -> Path:
    """Table 6: the state space, rgb+box, depth+box, rgb+depth+box (one sweep each: the input width differs)."""
    data, agent, sweep, shared = read_settings(cfg)
    rows, seconds, summaries = [], 0.0, {}
    for space in sweep.state_spaces:
        bundle, tam_data, summaries[space] = _load(data, space)
        settings = [method_hparams(m, shared) for m in sweep.methods]
        result, took = _sweep(run, agent, tam_data, settings, space)
        seconds += took
        final = _final(result)
        rows += [r for i, m in enumerate(sweep.methods) for r in
                 test_rows(_per_setting(final, result.runs, i), m, data.test_scans, agent.budgets, state_space=space)]
    payload = _payload("Table 6", bundle, data, agent, run.seeds, rows,
                       published_rows("Table 6", "state_space", data.test_scans), summaries, seconds)
    payload["dataset"]["state_space"] = list(sweep.state_spaces)       # the file covers every swept space
    return write_experiment(run.results_name,
                            {**payload, "departures": dict(cfg.get("departures", {}))}, run.out_dir)


def table7_fig8(cfg: dict, run: RunContext) -> Path:
    """Table 7 and Fig. 8: RTA vs TAM tested every `chunk_steps` (465) learning steps; Table 7 = the best
    evaluation of each seed (by average SR), Fig. 8 = SR against learning steps."""
    data, agent, sweep, shared = read_settings(cfg)
    bundle, tam_data, summary = _load(data)
    settings = [method_hparams(m, shared) for m in sweep.methods]
    result, seconds = _sweep(run, agent, tam_data, settings, "curves", sweep.evaluate_every or 1)
    steps = [c * agent.chunk_steps for c in result.evaluation_chunks]
    rows = []
    for i, m in enumerate(sweep.methods):
        curve = _per_setting(jax.tree.map(np.asarray, result.evaluations), result.runs, i)   # [S, E, G, B]
        best = curve["SR"][..., agent.budgets.index(default_budget(agent.budgets))].mean(-1).argmax(1)
        best_eval = jax.tree.map(lambda x: x[np.arange(x.shape[0]), best], curve)
        rows += test_rows(best_eval, m, data.test_scans, agent.budgets, selection="best")
        rows.append(row(m, "best_learning_steps", np.asarray(steps)[best], scan="average"))
        for e, step in enumerate(steps):
            at = jax.tree.map(lambda x: x[:, e], curve)
            rows += [r for r in test_rows(at, m, data.test_scans, agent.budgets, step=step)
                     if r["metric"] == "SR" and r["budget"] == default_budget(agent.budgets)]
    out = run.out_dir
    plot = f"{cfg['experiment']['name'].replace('tam_table7_fig8', 'tam_fig8')}.png"   # one per variant
    plot_fig8(rows, list(data.test_scans) + ["average"], sweep.methods, out / plot)
    payload = _payload("Table 7, Fig. 8", bundle, data, agent, run.seeds, rows,
                       published_rows("Table 7", "method", data.test_scans), summary, seconds,
                       plots=[plot], evaluation_steps=steps)
    return write_experiment(run.results_name,
                            {**payload, "departures": dict(cfg.get("departures", {}))}, run.out_dir)


def fig7(cfg: dict, run: RunContext) -> Path:
    """Fig. 7: per learning step t, transitions learnt T = t * n_bs, positive ones PT = sum Numb(PT_t),
    PTPM = Numb(PT_t) / n_bs (Eq. 13) and PTPB = PT / T (Eq. 14), for RTA and TAM."""
    data, agent, sweep, shared = read_settings(cfg)
    bundle, tam_data, summary = _load(data)
    settings = [method_hparams(m, shared) for m in sweep.methods]
    result, seconds = _sweep(run, agent, tam_data, settings, "transitions")
    rows = []
    for i, m in enumerate(sweep.methods):
        positives = _per_setting(result.metrics["batch_positives"], result.runs, i)
        positives = positives.reshape(positives.shape[0], -1).astype(np.float64)   # [S, learning steps]
        t = np.arange(1, positives.shape[1] + 1)
        curves = {"T": np.broadcast_to(t * agent.batch_size, positives.shape), "PT": positives.cumsum(1),
                  "PTPM": positives / agent.batch_size,
                  "PTPB": positives.cumsum(1) / (t * agent.batch_size)}
        for metric, values in curves.items():
            rows += [row(m, metric, values[:, k], step=int(t[k])) for k in range(len(t))]
    out = run.out_dir
    plot = f"{cfg['experiment']['name']}.png"
    plot_fig7(rows, sweep.methods, out / plot)
    payload = _payload("Fig. 7", bundle, data, agent, run.seeds, rows, [], summary, seconds, plots=[plot])
    return write_experiment(run.results_name,
                            {**payload, "departures": dict(cfg.get("departures", {}))}, run.out_dir)


def floor_rows(floors, tam_data: dqn_data.TamData, agent: dqn.Config, shared: dqn.HParams, run: RunContext,
               scans) -> list[dict]:
    """The floors (aodjax.agents.baselines.BASELINES) from every test task, one evaluation per seed."""
    rows = []
    keys = run.keys()
    env = tam_data.env.replace(oda=np.float32(shared.test_oda))
    for name in floors:
        act = baselines.BASELINES[name]

        def evaluate(key, env, tam_data, act=act):
            steps = steps_to_end(act, key, env, agent.env, tam_data.test_view, tam_data.test_target,
                                 max(agent.budgets))
            return evaluation_metrics(steps, tam_data.test_optimal, tam_data.test_group, agent.num_test_groups,
                                      agent.budgets)

        evaluations = jax.jit(jax.vmap(evaluate, in_axes=(0, None, None)))(keys, env, tam_data)
        rows += test_rows(evaluations, name, scans, agent.budgets)
    return rows


EXPERIMENTS = {"table3": methods_table, "readings": methods_table, "table5_oda": table5_oda,
               "table6_state": table6_state, "table7_fig8": table7_fig8, "fig7": fig7}
