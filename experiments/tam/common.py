"""What the TAM experiments share: loading a bundle into the agents' arrays, training a sweep, the result
rows of per-seed evaluations, the floors and the results file's common fields."""

from __future__ import annotations

import time

import jax
import numpy as np

from aodjax.agents import baselines, dqn, dqn_data
from aodjax.bundle import load_avd_bundle
from aodjax.config import ConfigError
from aodjax.results import row
from experiments.context import RunContext
from experiments.tam.settings import PUBLISHED, TAM_TEST_SCANS, DataSettings, default_budget


def load_data(data: DataSettings, state_space: str | None = None):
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


def train_sweep(run: RunContext, agent: dqn.Config, tam_data, hparams: list[dqn.HParams], label: str,
                evaluate_every: int | None = None, keep_states: tuple[int, ...] = ()):
    """(SweepResult, seconds it took); checkpoints of the sweep in <checkpoint_dir>/<label>."""
    start = time.perf_counter()
    result = run.sweep(dqn.make_train(agent), tam_data, hparams, label.replace("+", "_"), label, evaluate_every,
                       keep_states)
    return result, time.perf_counter() - start


def per_setting(tree, runs, setting):
    """Leaves [R, ...] -> the rows of one setting, seeds in order: [S, ...]."""
    index = [i for i, r in enumerate(runs) if r.setting == setting]
    return jax.tree.map(lambda x: np.asarray(x)[index], tree)


def final_evaluations(result) -> dict:
    return jax.tree.map(lambda x: np.asarray(x)[:, -1], result.evaluations)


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


def payload(reproduces: str, bundle, data: DataSettings, agent: dqn.Config, seeds, rows, published, summary, seconds, **extra):
    return {"paper": "TAM", "reproduces": reproduces,
            "dataset": {"name": bundle.path.name, "synthetic": bool(bundle.meta.get("synthetic", True)),
                        "bundle": str(data.bundle), "scans_train": list(data.train_scans),
                        "scans_test": list(data.test_scans), "state_space": data.state_space,
                        "normalisation": data.normalisation, "tasks": summary},
            "backbone": {"name": bundle.backbone, "weights": bundle.weights},
            "test_policy": agent.test_policy, "test_network": agent.test_network,
            "budget": default_budget(agent.budgets), "seeds": len(seeds), "rows": rows, "published": published,
            "train_seconds": seconds, **extra}


def floor_rows(floors, tam_data: dqn_data.TamData, agent: dqn.Config, shared: dqn.HParams, run: RunContext,
               scans) -> list[dict]:
    """The floors (aodjax.agents.baselines.BASELINES) from every test task, one evaluation per seed."""
    def metrics(act, key, env, tam_data):
        return dqn_data.test_metrics(act, key, tam_data, agent.env, agent.budgets, agent.num_test_groups, env)

    return [r for name in floors
            for r in test_rows(floor_tests(name, metrics, tam_data, shared, run), name, scans, agent.budgets)]


def floor_tests(name: str, test, tam_data: dqn_data.TamData, shared: dqn.HParams, run: RunContext):
    """test(act, key, env, tam_data) of the floor `name` for every seed of the run (its key: run.keys()),
    on the env with boxes at [hparams] test_oda: the results' metrics (floor_rows) or the episodes drawn
    (experiments.tam.episodes); leaves [S, ...]."""
    act = baselines.BASELINES[name]
    env = tam_data.env.replace(oda=np.float32(shared.test_oda))
    return jax.jit(jax.vmap(lambda key, env, tam_data: test(act, key, env, tam_data), in_axes=(0, None, None)))(
        run.keys(), env, tam_data)
