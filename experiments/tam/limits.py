"""tam_ceilings (runner "ceilings"): what each TAM state space can support apart from RL, and whether RL
reaches it.

- Classifier ceilings (aodjax/ceilings.py): per state space of [sweep] state_spaces, the TAM network
  trained as a supervised classifier of a_max (Eq. 9) on the training scans' (view, target) pairs, its
  number of steps chosen on [ceilings] validation_scans (training scans held out from the classifier),
  then run from every test task under both test policies (dqn.TEST_POLICIES); its a_max accuracy too.
- The GMES walk as a policy (the Eq. 10 scores as logits): SR 1.0 under argmax_no_undo by construction.
- The limits of each test rule on the graph (aodjax/limits.py): the shortest path to each test task's own end
  state, and the best fixed policy the rule can run (memoryless under argmax, one move of memory under
  argmax_no_undo), exact per block where it is solved, a lower and an upper bound elsewhere.
- RL on [ceilings] rl_state_space ("oracle"): the [sweep] methods, each at every [ceilings] end_rewards
  value (dqn.end_state_reward: 1.0 is Eq. 8 as printed; the others are variants, not in the paper), tested
  under both test policies.
- Tabular Q-learning over (view, target) (aodjax/agents/tabular.py), tested on its own training tasks:
  can the reward and end states be learnt at all, at each end_rewards value.
- The floors of [sweep] floors.

Settings: experiments.tam.settings.CeilingsSettings; the report's section: experiments.tam.report.
"""

from __future__ import annotations

import dataclasses
import time
from pathlib import Path

import jax
import numpy as np

from aodjax import ceilings, limits
from aodjax.agents import dqn, tabular
from aodjax.evaluation import evaluation_metrics
from aodjax.results import row, write_experiment
from aodjax.sweep import evaluate_sweep, storable_leaves
from experiments.context import RunContext
from experiments.tam.common import floor_rows, load_data, payload, per_setting, test_rows, train_sweep
from experiments.tam.settings import (BEST_POLICY, CLASSIFIER, GMES_WALK, SHORTEST_PATH, TABULAR, CeilingsSettings,
                                      method_hparams)


def _both_policies(trainer_for, data, hparams, result) -> dict:
    """Trainer.evaluate of a sweep's final states under each test policy, placed as the sweep placed them
    (aodjax.sweep.evaluate_sweep): {policy: leaves [R, ...]}."""
    seeds = list(dict.fromkeys(r.seed for r in result.runs))
    leaves = storable_leaves(result.state)
    return {policy: jax.tree.map(lambda x: x[:, 0], evaluate_sweep(trainer_for(policy), data, hparams, seeds, leaves))
            for policy in dqn.TEST_POLICIES}


def _classifier_rows(run: RunContext, data, agent, classifier, table, state_space):
    bundle, tam_data, summary = load_data(data, state_space)
    ceiling_data = ceilings.make_ceiling_data(tam_data, bundle.graph.scan_of_view, bundle.graph.scan_names,
                                              data.train_scans, table.validation_scans, data.test_scans)
    keys = run.keys()
    out = jax.device_get(ceilings.classifier_ceilings(keys, ceiling_data, classifier, agent.budgets,
                                                      agent.num_test_groups))
    rows = []
    for policy in dqn.TEST_POLICIES:
        rows += test_rows(out[policy], CLASSIFIER, data.test_scans, agent.budgets, state_space=state_space,
                          test_policy=policy)
    for split, values in out["accuracy"].items():
        rows.append(row(CLASSIFIER, "a_max_accuracy", values, state_space=state_space, split=split))
    rows.append(row(CLASSIFIER, "steps", (np.asarray(out["best_round"]) + 1) * classifier.eval_every,
                    state_space=state_space))
    pairs = {split: int(getattr(ceiling_data, split).label.shape[0]) for split in ("train", "validation", "test")}
    return rows, bundle, tam_data, summary, pairs


def _gmes_rows(bundle, tam_data, agent, scans):
    scores = ceilings.gmes_scores(tam_data.env, bundle.graph.image_size, bundle.graph.boxes)
    rows = []
    for policy in dqn.TEST_POLICIES:
        metrics = jax.device_get(ceilings.test_metrics(ceilings.gmes_policy(scores, policy), jax.random.key(0),
                                                       tam_data, agent.budgets, agent.num_test_groups))
        rows += test_rows(jax.tree.map(lambda x: np.asarray(x)[None], metrics), GMES_WALK, scans, agent.budgets,
                          state_space="true scores", test_policy=policy)
    return rows


def limit_rows(graph, tam_data, agent, scans) -> tuple[list[dict], dict]:
    """The limits of each test rule from every test task (aodjax.limits): the shortest path's rows (as a
    policy's, test_rows) and the best policy's SR (the best policy found) and SR_upper (its upper bound) per
    test scan, budget and their average; and per rule the seconds taken and, per budget, the blocks solved
    exactly."""
    views, targets = np.asarray(tam_data.test_view), np.asarray(tam_data.test_target)
    ends = np.asarray(tam_data.env.end_view)[views, targets]
    group, num_groups, budgets = np.asarray(tam_data.test_group), agent.num_test_groups, tuple(agent.budgets)
    rows, info = [], {}
    for rule in dqn.TEST_POLICIES:
        lap = time.perf_counter()
        decisions = limits.DECISION_GRAPHS[rule](graph.next)
        shortest = limits.shortest_steps(decisions, views, ends)
        steps = np.where(shortest >= 0, shortest, max(budgets) + 1)
        metrics = evaluation_metrics(steps, tam_data.test_optimal, tam_data.test_group, num_groups, budgets)
        rows += test_rows(jax.tree.map(lambda x: np.asarray(x)[None], metrics), SHORTEST_PATH, scans, budgets,
                          test_policy=rule)
        info[rule] = {}
        for limit in limits.best_policies(decisions, views, targets, ends, budgets, graph.num_instances):
            for metric, rates in zip(("SR", "SR_upper"), limits.success_bounds(limit, group, num_groups)):
                rows += [row(BEST_POLICY[rule], metric, [rate], scan=scan, budget=limit.budget, test_policy=rule)
                         for scan, rate in zip(scans, rates)]
                rows.append(row(BEST_POLICY[rule], metric, [rates.mean()], scan="average", budget=limit.budget,
                                test_policy=rule))
            info[rule][str(limit.budget)] = {"blocks": int(limit.block_exact.size),
                                             "exact_blocks": int(limit.block_exact.sum())}
        info[rule]["seconds"] = round(time.perf_counter() - lap, 1)
    return rows, info


def _rl_rows(run: RunContext, data, agent, varied, shared, table):
    _, tam_data, _ = load_data(data, table.rl_state_space)
    grid = [(method, end_reward) for end_reward in table.end_rewards for method in varied.methods]
    hparams = [method_hparams(method, shared, end_reward=end_reward) for method, end_reward in grid]
    result, seconds = train_sweep(run, agent, tam_data, hparams, f"rl_{table.rl_state_space}")
    evaluations = _both_policies(lambda p: dqn.make_train(dataclasses.replace(agent, test_policy=p)), tam_data,
                                 hparams, result)
    rows = []
    for i, (method, end_reward) in enumerate(grid):
        for policy, evaluation in evaluations.items():
            rows += test_rows(per_setting(evaluation, result.runs, i), method, data.test_scans, agent.budgets,
                              state_space=table.rl_state_space, end_reward=end_reward, test_policy=policy)
    return rows, tam_data, seconds


def _tabular_rows(run: RunContext, data, agent, shared, table, tabular_table):
    """Tabular Q-learning on the training tasks, tested from the same tasks (test group = training scan)."""
    bundle, tam_data, _ = load_data(dataclasses.replace(data, test_scans=data.train_scans, allow_overlap=True), "box")
    config = tabular.Config(num_envs=tabular_table.num_envs, chunk_steps=tabular_table.chunk_steps,
                            num_chunks=tabular_table.num_chunks, budgets=agent.budgets,
                            num_test_groups=len(data.train_scans))
    hparams = [tabular.hparams(lr=tabular_table.lr, epsilon=tabular_table.epsilon,
                               gamma=shared.gamma, end_reward=end_reward)
               for end_reward in table.end_rewards]
    result = run.sweep(tabular.make_train(config), tam_data, hparams, "tabular", "tabular")
    evaluations = _both_policies(lambda p: tabular.make_train(dataclasses.replace(config, test_policy=p)),
                                 tam_data, hparams, result)
    rows = []
    for i, end_reward in enumerate(table.end_rewards):
        for policy, evaluation in evaluations.items():
            rows += test_rows(per_setting(evaluation, result.runs, i), TABULAR, data.train_scans, agent.budgets,
                              state_space="(view, target)", end_reward=end_reward, test_policy=policy,
                              tasks="training")
    return rows


def tam_ceilings(s: CeilingsSettings, run: RunContext) -> Path:
    data, agent, varied, shared = s.tam.data, s.tam.agent, s.tam.sweep, s.tam.shared
    start = time.perf_counter()
    rows, pairs, timings = [], {}, {}
    for state_space in varied.state_spaces:
        lap = time.perf_counter()
        space_rows, bundle, tam_data, summary, pairs[state_space] = _classifier_rows(
            run, data, agent, s.classifier, s.ceilings, state_space)
        rows += space_rows
        timings[f"classifier {state_space}"] = round(time.perf_counter() - lap, 1)
    rows += _gmes_rows(bundle, tam_data, agent, data.test_scans)
    rule_rows, limits_info = limit_rows(bundle.graph, tam_data, agent, data.test_scans)
    rows += rule_rows
    # a floor stands beside the test policy whose move rule it shares (Random_no_undo: argmax_no_undo's)
    rows += [{**r, "test_policy": "argmax_no_undo" if r["method"].endswith("_no_undo") else "argmax"}
             for r in floor_rows(varied.floors, tam_data, agent, shared, run, data.test_scans)]
    rl_rows, _, timings["rl"] = _rl_rows(run, data, agent, varied, shared, s.ceilings)
    rows += rl_rows
    lap = time.perf_counter()
    rows += _tabular_rows(run, data, agent, shared, s.ceilings, s.tabular)
    timings["tabular"] = round(time.perf_counter() - lap, 1)
    doc = payload(run.experiment.reproduces, bundle, data, agent, run.seeds, rows, [], summary,
                  time.perf_counter() - start, classifier=dataclasses.asdict(s.classifier),
                  ceilings=dataclasses.asdict(s.ceilings), tabular=dataclasses.asdict(s.tabular),
                  classifier_pairs=pairs, learning_steps=agent.chunk_steps * agent.num_chunks, timings_s=timings,
                  limits=limits_info)
    return write_experiment(run.results_name, doc, run.out_dir)
