"""The TAM experiments, one function per runner ([experiment] runner, RUNNERS): each trains its methods x
seeds in one sweep, tests them from every test task and writes results/<name>.json with the paper's numbers
beside ours in `published`. The methods tables (Table 3 at 1x, 4x and 16x the paper's learning steps) go
through the cache of trained sweeps (experiments.tam.cache)."""

from __future__ import annotations

from pathlib import Path

import jax
import numpy as np

import aodjax.sweep
from aodjax.agents import dqn
from aodjax.results import paired_difference, row, write_experiment
from aodjax.placement import plan_runs
from experiments.context import RunContext, Runner
from experiments.tam import limits
from experiments.tam.cache import cached_sweep
from experiments.tam.common import (final_evaluations, floor_rows, load_data, payload, per_setting, published_rows,
                                    test_rows, train_sweep)
from experiments.tam.report import plot_fig7, plot_fig8, plot_learning_curves
from experiments.tam.settings import TamSettings, default_budget, method_hparams, read_ceilings_settings, read_settings


def methods_table(s: TamSettings, run: RunContext) -> Path:
    """Methods trained side by side and tested after the last chunk, with the floors: Table 3 (the five
    DQN-based methods after 4650 learning steps, or k times as many) and the readings of the action memory.
    With [sweep] evaluate_every, also the learning curves (SR at the default budget after every
    evaluate_every chunks) of every method, in one figure. Paired differences TAM - baseline over the same
    seeds: in `paired_differences` (paired_difference_rows)."""
    data, agent, varied, shared = s.data, s.agent, s.sweep, s.shared
    bundle, tam_data, summary = load_data(data)
    hparams = [method_hparams(m, shared) for m in varied.methods]
    trained = cached_sweep(run, agent, tam_data, hparams, "methods", varied.evaluate_every, data, bundle,
                           varied.keep_states)
    final = jax.tree.map(lambda x: x[:, -1], trained.evaluations)
    rows = [r for i, m in enumerate(varied.methods)
            for r in test_rows(per_setting(final, trained.runs, i), m, data.test_scans, agent.budgets)]
    budget = default_budget(agent.budgets)
    steps = [c * agent.chunk_steps for c in trained.chunks]
    extra = {}
    if varied.evaluate_every:
        for i, m in enumerate(varied.methods):
            curve = per_setting(trained.evaluations, trained.runs, i)                        # [S, E, G, B]
            for e, step in enumerate(steps):
                rows += [r for r in test_rows(jax.tree.map(lambda x: x[:, e], curve), m, data.test_scans,
                                              agent.budgets, step=step)
                         if r["metric"] == "SR" and r["budget"] == budget]
        plot = f"{run.experiment.name}_curves.png"
        plot_learning_curves(rows, list(data.test_scans) + ["average"], varied.methods, run.out_dir / plot,
                             run.experiment.reproduces or run.experiment.name)
        extra = {"plots": [plot], "evaluation_steps": steps}
    paired = paired_difference_rows(rows, "TAM", [m for m in varied.methods if m != "TAM"], budget) \
        if "TAM" in varied.methods else []
    rows += floor_rows(varied.floors, tam_data, agent, shared, run, data.test_scans)
    reproduces = run.experiment.reproduces
    published = published_rows("Table 3", "method", data.test_scans) if reproduces == "Table 3" else []
    doc = payload(reproduces, bundle, data, agent, run.seeds, rows, published, summary, trained.seconds,
                       learning_steps=agent.chunk_steps * agent.num_chunks, paired_differences=paired,
                       reused_cached_training=trained.reused, cached_training=trained.cached_training, **extra)
    return write_experiment(run.results_name, doc, run.out_dir)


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


def table5_oda(s: TamSettings, run: RunContext) -> Path:
    """Table 5: the detector accuracy (ODA) of the observed box, 0.7 .. 1.0, in both ODA_READINGS. "test":
    one model per (method, seed), trained at [hparams] oda, tested at every ODA; "train_and_test": one
    model per (method, ODA, seed), trained and tested at that ODA."""
    data, agent, varied, shared = s.data, s.agent, s.sweep, s.shared
    bundle, tam_data, summary = load_data(data)
    trained = [(m, reading, oda) for m in varied.methods for reading in varied.oda_readings
               for oda in ((None,) if reading == "test" else varied.oda)]
    hparams = [method_hparams(m, shared) if oda is None else method_hparams(m, shared, oda=oda, test_oda=oda)
                for m, _, oda in trained]
    result, seconds = train_sweep(run, agent, tam_data, hparams, "oda")
    final = final_evaluations(result)
    # The models trained at [hparams] oda, each tested again at every ODA of the sweep: one evaluation of
    # their final states, copied once per test ODA and placed as the sweep placed them.
    retested = [(i, test_oda) for i, (_, _, oda) in enumerate(trained) if oda is None for test_oda in varied.oda]
    if retested:
        index = {(r.setting, r.seed): k for k, r in enumerate(result.runs)}
        order = [index[i, seed] for i, _ in retested for seed in run.seeds]
        evaluations = aodjax.sweep.evaluate_sweep(
            dqn.make_train(agent), tam_data, [hparams[i].replace(test_oda=np.float32(o)) for i, o in retested],
            run.seeds, [x[order] for x in aodjax.sweep.storable_leaves(result.state)])
        retest_final = jax.tree.map(lambda x: x[:, 0], evaluations)
        retest_runs = plan_runs(len(retested), run.seeds)
    rows = []
    for i, (m, reading, oda) in enumerate(trained):
        if oda is not None:
            rows += test_rows(per_setting(final, result.runs, i), m, data.test_scans, agent.budgets, oda=oda,
                              oda_reading=reading)
            continue
        for k in [k for k, (j, _) in enumerate(retested) if j == i]:
            rows += test_rows(per_setting(retest_final, retest_runs, k), m, data.test_scans, agent.budgets,
                              oda=retested[k][1], oda_reading=reading)
    doc = payload("Table 5", bundle, data, agent, run.seeds, rows, published_rows("Table 5", "oda", data.test_scans),
                       summary, seconds)
    return write_experiment(run.results_name, doc, run.out_dir)


def table6_state(s: TamSettings, run: RunContext) -> Path:
    """Table 6: the state space, rgb+box, depth+box, rgb+depth+box (one sweep each: the input width differs)."""
    data, agent, varied, shared = s.data, s.agent, s.sweep, s.shared
    rows, seconds, summaries = [], 0.0, {}
    for space in varied.state_spaces:
        bundle, tam_data, summaries[space] = load_data(data, space)
        hparams = [method_hparams(m, shared) for m in varied.methods]
        result, took = train_sweep(run, agent, tam_data, hparams, space)
        seconds += took
        final = final_evaluations(result)
        rows += [r for i, m in enumerate(varied.methods) for r in
                 test_rows(per_setting(final, result.runs, i), m, data.test_scans, agent.budgets, state_space=space)]
    doc = payload("Table 6", bundle, data, agent, run.seeds, rows,
                       published_rows("Table 6", "state_space", data.test_scans), summaries, seconds)
    doc["dataset"]["state_space"] = list(varied.state_spaces)       # the file covers every swept space
    return write_experiment(run.results_name, doc, run.out_dir)


def table7_fig8(s: TamSettings, run: RunContext) -> Path:
    """Table 7 and Fig. 8: RTA vs TAM tested every `chunk_steps` (465) learning steps; Table 7 = the best
    evaluation of each seed (by average SR), Fig. 8 = SR against learning steps."""
    data, agent, varied, shared = s.data, s.agent, s.sweep, s.shared
    bundle, tam_data, summary = load_data(data)
    hparams = [method_hparams(m, shared) for m in varied.methods]
    result, seconds = train_sweep(run, agent, tam_data, hparams, "curves", varied.evaluate_every or 1)
    steps = [c * agent.chunk_steps for c in result.evaluation_chunks]
    rows = []
    for i, m in enumerate(varied.methods):
        curve = per_setting(jax.tree.map(np.asarray, result.evaluations), result.runs, i)   # [S, E, G, B]
        best = curve["SR"][..., agent.budgets.index(default_budget(agent.budgets))].mean(-1).argmax(1)
        best_eval = jax.tree.map(lambda x: x[np.arange(x.shape[0]), best], curve)
        rows += test_rows(best_eval, m, data.test_scans, agent.budgets, selection="best")
        rows.append(row(m, "best_learning_steps", np.asarray(steps)[best], scan="average"))
        for e, step in enumerate(steps):
            at = jax.tree.map(lambda x: x[:, e], curve)
            rows += [r for r in test_rows(at, m, data.test_scans, agent.budgets, step=step)
                     if r["metric"] == "SR" and r["budget"] == default_budget(agent.budgets)]
    out = run.out_dir
    plot = f"{run.experiment.name.replace('tam_table7_fig8', 'tam_fig8')}.png"   # one per variant
    plot_fig8(rows, list(data.test_scans) + ["average"], varied.methods, out / plot)
    doc = payload("Table 7, Fig. 8", bundle, data, agent, run.seeds, rows,
                       published_rows("Table 7", "method", data.test_scans), summary, seconds,
                       plots=[plot], evaluation_steps=steps)
    return write_experiment(run.results_name, doc, run.out_dir)


def fig7(s: TamSettings, run: RunContext) -> Path:
    """Fig. 7: per learning step t, transitions learnt T = t * n_bs, positive ones PT = sum Numb(PT_t),
    PTPM = Numb(PT_t) / n_bs (Eq. 13) and PTPB = PT / T (Eq. 14), for RTA and TAM."""
    data, agent, varied, shared = s.data, s.agent, s.sweep, s.shared
    bundle, tam_data, summary = load_data(data)
    hparams = [method_hparams(m, shared) for m in varied.methods]
    result, seconds = train_sweep(run, agent, tam_data, hparams, "transitions")
    rows = []
    for i, m in enumerate(varied.methods):
        positives = per_setting(result.metrics["batch_positives"], result.runs, i)
        positives = positives.reshape(positives.shape[0], -1).astype(np.float64)   # [S, learning steps]
        t = np.arange(1, positives.shape[1] + 1)
        curves = {"T": np.broadcast_to(t * agent.batch_size, positives.shape), "PT": positives.cumsum(1),
                  "PTPM": positives / agent.batch_size,
                  "PTPB": positives.cumsum(1) / (t * agent.batch_size)}
        for metric, values in curves.items():
            rows += [row(m, metric, values[:, k], step=int(t[k])) for k in range(len(t))]
    out = run.out_dir
    plot = f"{run.experiment.name}.png"
    plot_fig7(rows, varied.methods, out / plot)
    doc = payload("Fig. 7", bundle, data, agent, run.seeds, rows, [], summary, seconds, plots=[plot])
    return write_experiment(run.results_name, doc, run.out_dir)


RUNNERS = {"table3": Runner(read_settings, methods_table), "readings": Runner(read_settings, methods_table),
           "table5_oda": Runner(read_settings, table5_oda), "table6_state": Runner(read_settings, table6_state),
           "table7_fig8": Runner(read_settings, table7_fig8), "fig7": Runner(read_settings, fig7),
           "ceilings": Runner(read_ceilings_settings, limits.tam_ceilings)}
