"""tam_ceilings: what each TAM state space can support apart from RL, and whether RL reaches it.

- Classifier ceilings (aodjax/ceilings.py): per state space of [sweep] state_spaces, the TAM network
  trained as a supervised classifier of a_max (Eq. 9) on the training scans' (view, target) pairs, its
  number of steps chosen on [ceilings] validation_scans (training scans held out from the classifier),
  then run from every test task under both test policies (dqn.TEST_POLICIES); its a_max accuracy too.
- The GMES walk as a policy (the Eq. 10 scores as logits): SR 1.0 under argmax_no_undo by construction.
- RL on [ceilings] rl_state_space ("oracle"): the [sweep] methods, each at every [ceilings] end_rewards
  value (dqn.end_state_reward: 1.0 is Eq. 8 as printed; the others are variants, not in the paper), tested
  under both test policies.
- Tabular Q-learning over (view, target) (aodjax/agents/tabular.py), tested on its own training tasks:
  can the reward and end states be learnt at all, at each end_rewards value.
- The floors of [sweep] floors.

Config tables: those of every TAM experiment (experiments/tam/settings.py) and [classifier]
(ceilings.ClassifierConfig), [ceilings] (CeilingSettings), [tabular] (TabularSettings).
"""

from __future__ import annotations

import dataclasses
import time
from pathlib import Path

import jax
import numpy as np

from aodjax import ceilings
from aodjax.agents import dqn, dqn_data, tabular
from aodjax.config import ConfigError, dataclass_from_table
from aodjax.results import row, write_experiment
from aodjax.sweep import evaluate_sweep, storable_leaves
from experiments.context import RunContext
from experiments.tam.runners import _load, _payload, _per_setting, _sweep, floor_rows, test_rows
from experiments.tam.settings import method_hparams, read_settings

GMES_WALK = "GMES walk"
CLASSIFIER = "a_max classifier"
TABULAR = "tabular Q"


@dataclasses.dataclass(frozen=True)
class CeilingSettings:
    validation_scans: tuple[str, ...] = ("Home_004_2", "Home_014_2")   # training scans held out
    rl_state_space: str = "oracle"
    end_rewards: tuple[float, ...] = (1.0,)     # 1.0 = Eq. 8; others are variants, not in the paper

    def __post_init__(self):
        if self.rl_state_space not in dqn_data.STATE_SPACES:
            raise ValueError(f"rl_state_space {self.rl_state_space!r} is not one of {', '.join(dqn_data.STATE_SPACES)}")
        if not self.end_rewards:
            raise ValueError("end_rewards is empty")


@dataclasses.dataclass(frozen=True)
class TabularSettings:
    num_envs: int = 256
    chunk_steps: int = 500
    num_chunks: int = 20
    lr: float = 0.5
    epsilon: float = 0.2


def read_ceiling_settings(cfg: dict):
    path = cfg.get("_path", "config")
    extra = {key: cfg.get(key) for key in ("classifier", "ceilings", "tabular")}
    data, agent, sweep, shared = read_settings({k: v for k, v in cfg.items() if k not in extra})
    classifier = dataclass_from_table(ceilings.ClassifierConfig, extra["classifier"], f"{path}: [classifier]")
    settings = dataclass_from_table(CeilingSettings, extra["ceilings"], f"{path}: [ceilings]")
    tabular_settings = dataclass_from_table(TabularSettings, extra["tabular"], f"{path}: [tabular]")
    outside = [s for s in settings.validation_scans if s not in data.train_scans]
    if outside:
        raise ConfigError(f"{path}: [ceilings] validation scan {outside[0]!r} is not one of [data] train_scans "
                          f"(settings are chosen on training scans only)")
    return data, agent, sweep, shared, classifier, settings, tabular_settings


def _both_policies(trainer_for, data, settings, result) -> dict:
    """Trainer.evaluate of a sweep's final states under each test policy, placed as the sweep placed them
    (aodjax.sweep.evaluate_sweep): {policy: leaves [R, ...]}."""
    seeds = list(dict.fromkeys(r.seed for r in result.runs))
    leaves = storable_leaves(result.state)
    return {policy: jax.tree.map(lambda x: x[:, 0], evaluate_sweep(trainer_for(policy), data, settings, seeds, leaves))
            for policy in dqn.TEST_POLICIES}


def _classifier_rows(run: RunContext, data, agent, classifier, settings, state_space):
    bundle, tam_data, summary = _load(data, state_space)
    ceiling_data = ceilings.make_ceiling_data(tam_data, bundle.graph.scan_of_view, bundle.graph.scan_names,
                                              data.train_scans, settings.validation_scans, data.test_scans)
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


def _rl_rows(run: RunContext, data, agent, sweep, shared, settings):
    _, tam_data, _ = _load(data, settings.rl_state_space)
    grid = [(method, end_reward) for end_reward in settings.end_rewards for method in sweep.methods]
    hparams = [method_hparams(method, shared, end_reward=end_reward) for method, end_reward in grid]
    result, seconds = _sweep(run, agent, tam_data, hparams, f"rl_{settings.rl_state_space}")
    evaluations = _both_policies(lambda p: dqn.make_train(dataclasses.replace(agent, test_policy=p)), tam_data,
                                 hparams, result)
    rows = []
    for i, (method, end_reward) in enumerate(grid):
        for policy, evaluation in evaluations.items():
            rows += test_rows(_per_setting(evaluation, result.runs, i), method, data.test_scans, agent.budgets,
                              state_space=settings.rl_state_space, end_reward=end_reward, test_policy=policy)
    return rows, tam_data, seconds


def _tabular_rows(run: RunContext, data, agent, shared, settings, tabular_settings):
    """Tabular Q-learning on the training tasks, tested from the same tasks (test group = training scan)."""
    bundle, tam_data, _ = _load(dataclasses.replace(data, test_scans=data.train_scans, allow_overlap=True), "box")
    config = tabular.Config(num_envs=tabular_settings.num_envs, chunk_steps=tabular_settings.chunk_steps,
                            num_chunks=tabular_settings.num_chunks, budgets=agent.budgets,
                            num_test_groups=len(data.train_scans))
    hparams = [tabular.hparams(lr=tabular_settings.lr, epsilon=tabular_settings.epsilon,
                               gamma=shared.gamma, end_reward=end_reward)
               for end_reward in settings.end_rewards]
    result = run.sweep(tabular.make_train(config), tam_data, hparams, "tabular", "tabular")
    evaluations = _both_policies(lambda p: tabular.make_train(dataclasses.replace(config, test_policy=p)),
                                 tam_data, hparams, result)
    rows = []
    for i, end_reward in enumerate(settings.end_rewards):
        for policy, evaluation in evaluations.items():
            rows += test_rows(_per_setting(evaluation, result.runs, i), TABULAR, data.train_scans, agent.budgets,
                              state_space="(view, target)", end_reward=end_reward, test_policy=policy,
                              tasks="training")
    return rows


def tam_ceilings(cfg: dict, run: RunContext) -> Path:
    data, agent, sweep, shared, classifier, settings, tabular_settings = read_ceiling_settings(cfg)
    start = time.perf_counter()
    rows, pairs, timings = [], {}, {}
    for state_space in sweep.state_spaces:
        lap = time.perf_counter()
        space_rows, bundle, tam_data, summary, pairs[state_space] = _classifier_rows(
            run, data, agent, classifier, settings, state_space)
        rows += space_rows
        timings[f"classifier {state_space}"] = round(time.perf_counter() - lap, 1)
    rows += _gmes_rows(bundle, tam_data, agent, data.test_scans)
    # a floor stands beside the test policy whose move rule it shares (Random_no_undo: argmax_no_undo's)
    rows += [{**r, "test_policy": "argmax_no_undo" if r["method"].endswith("_no_undo") else "argmax"}
             for r in floor_rows(sweep.floors, tam_data, agent, shared, run, data.test_scans)]
    rl_rows, _, timings["rl"] = _rl_rows(run, data, agent, sweep, shared, settings)
    rows += rl_rows
    lap = time.perf_counter()
    rows += _tabular_rows(run, data, agent, shared, settings, tabular_settings)
    timings["tabular"] = round(time.perf_counter() - lap, 1)
    payload = _payload("ceilings (issue: TAM validity)", bundle, data, agent, run.seeds, rows, [], summary,
                       time.perf_counter() - start, classifier=dataclasses.asdict(classifier),
                       ceilings=dataclasses.asdict(settings), tabular=dataclasses.asdict(tabular_settings),
                       classifier_pairs=pairs, learning_steps=agent.chunk_steps * agent.num_chunks,
                       timings_s=timings)
    return write_experiment(run.results_name, payload, run.out_dir)


# ------------------------------------------------------------------------------------------ report
def _mean(rows, **where) -> float:
    for r in rows:
        if all(r.get(k) == v for k, v in where.items()):
            return float(r["mean"])
    return float("nan")


# The Table 3 results set beside the ceilings of each test policy: the runs with the ceilings' own settings
# (balanced inputs, training cut at 100 steps, online network), and the longer trainings of the variant.
TABLE3_BY_POLICY = {"argmax": "tam_table3_argmax", "argmax_no_undo": "tam_table3_variant"}
TABLE3_LONGER = ("tam_table3_4x", "tam_table3_16x")


def _table3_docs(docs: dict) -> dict:
    """Table 3's results files by test policy (TABLE3_BY_POLICY), those present in docs."""
    return {policy: docs[name] for policy, name in TABLE3_BY_POLICY.items()
            if name in docs and docs[name].get("test_policy") == policy}


def _ceiling_lines(doc, table3: dict, policy: str) -> list[str]:
    from experiments.tam.report import _cell
    rows = [r for r in doc["rows"] if r.get("test_policy") == policy]
    budgets = sorted({r["budget"] for r in rows if r["metric"] == "SR" and "budget" in r})
    budget = doc.get("budget", max(budgets))
    ceiling = _mean(rows, method=CLASSIFIER, state_space=doc["ceilings"]["rl_state_space"], metric="SR",
                    scan="average", budget=budget)
    head = (["row", "state", "end reward", "a_max accuracy (test scans)"] + [f"SR@{b}" for b in budgets]
            + [f"AS@{budget}", f"SPL@{budget}", f"SR@{budget} / oracle classifier's"])
    lines = ["| " + " | ".join(head) + " |", "|---" * len(head) + "|"]

    def line(label, source, where, accuracy="", state=None):
        cells = [_cell(source, metric="SR", scan="average", budget=b, **where) for b in budgets]
        cells += [_cell(source, metric=m, scan="average", budget=budget, **where) for m in ("AS", "SPL")]
        sr = _mean(source, metric="SR", scan="average", budget=budget, **where)
        ratio = f"{sr / ceiling:.2f}" if np.isfinite(sr) and ceiling > 0 else ""
        lines.append(f"| {label} | {state or where.get('state_space', '')} | {where.get('end_reward', '')} | {accuracy} | "
                     + " | ".join(cells) + f" | {ratio} |")

    line(GMES_WALK, rows, {"method": GMES_WALK})
    accuracy_rows = [r for r in doc["rows"] if r["metric"] == "a_max_accuracy" and r.get("split") == "test"]
    for space in dict.fromkeys(r["state_space"] for r in rows if r["method"] == CLASSIFIER):
        line(CLASSIFIER, rows, {"method": CLASSIFIER, "state_space": space},
             _cell(accuracy_rows, method=CLASSIFIER, state_space=space))
    rl = [r for r in rows if "end_reward" in r and r["method"] != TABULAR]
    for end_reward in dict.fromkeys(r["end_reward"] for r in rl):
        for method in dict.fromkeys(r["method"] for r in rl):
            line(f"RL {method}", rows, {"method": method, "state_space": doc["ceilings"]["rl_state_space"],
                                        "end_reward": end_reward})
    if policy in table3:
        other = table3[policy]
        rl_methods = {r["method"] for r in rl}
        for method in [m for m in dict.fromkeys(r["method"] for r in other["rows"]) if m in rl_methods]:
            line(f"Table 3 {method}", other["rows"], {"method": method}, state=other["dataset"].get("state_space"))
    for method in dict.fromkeys(r["method"] for r in rows if "end_reward" not in r and "state_space" not in r):
        line(f"floor {method}", rows, {"method": method})
    return lines


def _tabular_lines(doc) -> list[str]:
    from experiments.tam.report import _cell
    rows = [r for r in doc["rows"] if r["method"] == TABULAR]
    budgets = sorted({r["budget"] for r in rows if r["metric"] == "SR"})
    head = ["test policy", "end reward"] + [f"SR@{b} (training tasks)" for b in budgets]
    lines = ["| " + " | ".join(head) + " |", "|---" * len(head) + "|"]
    for policy in dqn.TEST_POLICIES:
        for end_reward in dict.fromkeys(r["end_reward"] for r in rows):
            where = {"test_policy": policy, "end_reward": end_reward}
            lines.append(f"| {policy} | {end_reward} | " + " | ".join(
                _cell(rows, metric="SR", scan="average", budget=b, **where) for b in budgets) + " |")
    return lines


def _conclusions(doc, table3: dict, docs: dict) -> str:
    rows, budget, oracle = doc["rows"], doc.get("budget", 100), doc["ceilings"]["rl_state_space"]
    end_rewards = doc["ceilings"]["end_rewards"]
    sr = lambda **w: _mean(rows, metric="SR", scan="average", budget=budget, **w)  # noqa: E731
    acc = lambda space: _mean(rows, method=CLASSIFIER, metric="a_max_accuracy", split="test", state_space=space)  # noqa: E731
    methods = list(dict.fromkeys(r["method"] for r in rows if "end_reward" in r and r["method"] != TABULAR))
    spaces = list(dict.fromkeys(r["state_space"] for r in rows if r["method"] == CLASSIFIER and "budget" in r))
    parts = []
    for policy in dqn.TEST_POLICIES:
        ceiling = sr(method=CLASSIFIER, state_space=oracle, test_policy=policy)
        parts.append(f"Under {policy}, the GMES walk itself reaches SR@{budget} "
                     f"{sr(method=GMES_WALK, test_policy=policy):.2f} and the {oracle} classifier "
                     f"(a_max accuracy {acc(oracle):.2f}) {ceiling:.2f}.")
        for end_reward in end_rewards:
            best = max(methods, key=lambda m: sr(method=m, end_reward=end_reward, test_policy=policy))
            value = sr(method=best, end_reward=end_reward, test_policy=policy)
            parts.append(f"RL on the {oracle} state with end reward {end_reward:g} "
                         f"({'Eq. 8' if end_reward == 1.0 else 'a variant, not in the paper'}): best {best} "
                         f"{value:.2f}, {value / ceiling:.2f} of that ceiling.")
        if policy in table3:
            t3_rows = table3[policy]["rows"]
            t3 = {m: _mean(t3_rows, method=m, metric="SR", scan="average", budget=budget)
                  for m in dict.fromkeys(r["method"] for r in t3_rows) if m in methods}
            space = table3[policy]["dataset"].get("state_space", "rgb+box")
            if t3 and space in spaces:
                best = max(t3, key=t3.get)
                parts.append(f"Table 3's best ({best}, {space}) reaches {t3[best]:.2f} against the {space} "
                             f"classifier's {sr(method=CLASSIFIER, state_space=space, test_policy=policy):.2f}.")
                for name in TABLE3_LONGER:
                    longer = docs.get(name)
                    if longer is None or longer.get("test_policy") != policy:
                        continue
                    t3 = {m: _mean(longer["rows"], method=m, metric="SR", scan="average", budget=budget)
                          for m in t3}
                    best = max(t3, key=t3.get)
                    parts.append(f"Trained {longer['learning_steps']:,} steps ({name}), its best ({best}) "
                                 f"reaches {t3[best]:.2f}.")
    parts.append("a_max accuracy on the test scans per state space: " + ", ".join(
        f"{space} {acc(space):.2f}" for space in spaces) + ".")
    for end_reward in end_rewards:
        parts.append(f"Tabular Q-learning on its own training tasks, end reward {end_reward:g}: SR@{budget} " + ", ".join(
            f"{sr(method=TABULAR, end_reward=end_reward, test_policy=p):.2f} ({p})" for p in dqn.TEST_POLICIES) + ".")
    return " ".join(parts)


def ceilings_section(doc, docs: dict, words: str) -> list[str]:
    """The report's "TAM: what limits SR" from tam_ceilings.json and Table 3's results files."""
    table3 = _table3_docs(docs)
    c = doc["classifier"]
    out = [f"### TAM: what limits SR, on {words} (tam_ceilings)", "",
           f"{doc['seeds']} seeds, mean ± 95% CI; {doc['backbone']['name']} features ({doc['backbone']['weights']}). "
           f"a_max classifier: the TAM network (hidden {c['hidden']}) trained by cross-entropy on a_max (Eq. 9) at "
           f"the training scans' visible (view, target) pairs ({doc['classifier_pairs']}), its steps (up to "
           f"{c['rounds'] * c['eval_every']}) chosen on the validation scans {', '.join(doc['ceilings']['validation_scans'])} "
           f"(training scans held out), then run from every test task as a policy. RL: the Table 3 methods and "
           f"settings ({doc['learning_steps']} learning steps) on the {doc['ceilings']['rl_state_space']} state "
           f"(the target's camera-frame position from the depth at its box, and the move mask). The last column "
           f"is SR over the {doc['ceilings']['rl_state_space']} classifier's SR under the same test policy.", ""]
    for policy in dqn.TEST_POLICIES:
        out += [f"Test policy {policy}:", ""] + _ceiling_lines(doc, table3, policy) + [""]
    out += ["Tabular Q-learning over (view, target), tested from its own training tasks (the training scans):", ""]
    out += _tabular_lines(doc) + ["", "**Conclusions** (every number from the results files): " + _conclusions(doc, table3, docs), ""]
    return out
