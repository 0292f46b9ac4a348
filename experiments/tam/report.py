"""The TAM experiments' figures and their section of results/report.md."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from aodjax.results import read_experiment, save_figure
from experiments.context import on_other_data, study_note
from experiments.departures import title_suffix
from aodjax.agents import dqn
from experiments.tam.settings import BEST_POLICY, CLASSIFIER, DEFAULT_BUDGET, GMES_WALK, SHORTEST_PATH, TABULAR


# ------------------------------------------------------------------------------------------- plots
def _curve(rows, method, metric, **where):
    selected = sorted((r for r in rows if r["method"] == method and r["metric"] == metric and "step" in r
                       and all(r.get(k) == v for k, v in where.items())), key=lambda r: r["step"])
    return (np.array([r["step"] for r in selected]), np.array([r["mean"] for r in selected]),
            np.array([r["ci95"] for r in selected]))


def plot_fig8(rows, scans, methods, path: Path) -> None:
    plot_learning_curves(rows, scans, methods, path, "Fig. 8")


def plot_learning_curves(rows, scans, methods, path: Path, title: str) -> None:
    """Test SR (rows with a step) of every method against learning steps, one panel per scan."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    fig, axes = plt.subplots(1, len(scans), figsize=(4.2 * len(scans), 3.4), sharey=True)
    for ax, scan in zip(np.atleast_1d(axes), scans):
        for method in methods:
            x, mean, ci = _curve(rows, method, "SR", scan=scan)
            ax.plot(x, mean, marker=".", label=method)
            ax.fill_between(x, mean - np.nan_to_num(ci), mean + np.nan_to_num(ci), alpha=0.2)
        ax.set_title(f"{scan} (synthetic AVD)")
        ax.set_xlabel("learning steps")
    np.atleast_1d(axes)[0].set_ylabel("SR (mean, 95% CI over seeds)")
    np.atleast_1d(axes)[0].legend()
    fig.suptitle(f"{title} on synthetic AVD: test SR of {', '.join(methods)} during training")
    fig.tight_layout()
    save_figure(fig, path, dpi=120)


def plot_fig7(rows, methods, path: Path) -> None:
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    fig, axes = plt.subplots(1, len(methods), figsize=(5 * len(methods), 3.6), squeeze=False)
    for ax, method in zip(axes[0], methods):
        for metric in ("T", "PT"):
            x, mean, _ = _curve(rows, method, metric)
            ax.plot(x, mean, label=metric)
        ax.set_xlabel("learning step")
        ax.set_ylabel("transitions learnt")
        twin = ax.twinx()
        for metric, style in (("PTPM", ":"), ("PTPB", "--")):
            x, mean, _ = _curve(rows, method, metric)
            twin.plot(x, mean, style, label=metric, color="tab:red" if metric == "PTPB" else "tab:green")
        twin.set_ylim(0, 0.5)
        twin.set_ylabel("proportion")
        ax.set_title(f"{method} (synthetic AVD)")
        lines = ax.get_legend_handles_labels()
        twins = twin.get_legend_handles_labels()
        ax.legend(lines[0] + twins[0], lines[1] + twins[1], loc="upper left", fontsize=8)
    fig.suptitle("Fig. 7 on synthetic AVD: T, PT, PTPM (Eq. 13), PTPB (Eq. 14)")
    fig.tight_layout()
    save_figure(fig, path, dpi=120)


# ------------------------------------------------------------------------------------------ report
def _cell(rows, interval: bool = True, **where) -> str:
    for r in rows:
        if all(r.get(k) == v for k, v in where.items()):
            if not np.isfinite(r["mean"]):
                return "n/a"
            ci = f" ± {r['ci95']:.2f}" if interval and np.isfinite(r["ci95"]) else ""
            return f"{r['mean']:.2f}{ci}"
    return ""


def _published_cell(published, **where) -> str:
    for p in published:
        if all(p.get(k) == v for k, v in where.items()):
            return f"{p['value']:.2f}"
    return ""


def methods_table_lines(doc, label_key: str, labels, extra: dict | None = None) -> list[str]:
    rows, published = doc["rows"], doc.get("published", [])
    scans = doc["dataset"]["scans_test"]
    budget = doc.get("budget", DEFAULT_BUDGET)
    other_budgets = sorted({r["budget"] for r in rows if r["metric"] == "SR" and "budget" in r} - {budget})
    head = ([f"SR {s}" for s in scans] + ["SR average"] + [f"SR@{b} average" for b in other_budgets]
            + [f"AS {s}" for s in scans] + ["AS average", "SPL average", "optimal AS average"])
    has_published = bool(published)
    if has_published:
        head += ["paper SR average (real AVD)", "paper AS average (real AVD)"]
    lines = [f"| {label_key} | " + " | ".join(head) + " |", "|---" * (len(head) + 1) + "|"]
    for label in labels:
        where = {label_key: label, **(extra or {})}
        if label_key != "method":
            where.setdefault("method", "TAM")
        cells = [_cell(rows, metric="SR", scan=s, budget=budget, **where) for s in scans]
        cells.append(_cell(rows, metric="SR", scan="average", budget=budget, **where))
        cells += [_cell(rows, metric="SR", scan="average", budget=b, **where) for b in other_budgets]
        cells += [_cell(rows, metric="AS", scan=s, budget=budget, **where) for s in scans]
        cells += [_cell(rows, metric="AS", scan="average", budget=budget, **where),
                  _cell(rows, metric="SPL", scan="average", budget=budget, **where),
                  # the test tasks' shortest paths: the same for every seed, so no interval
                  _cell(rows, metric="optimal_AS", scan="average", interval=False, **where)]
        if has_published:
            key = {label_key: label} if label_key == "method" else {"method": "TAM", label_key: label}
            cells += [_published_cell(published, metric=m, scan="average", **key) for m in ("SR", "AS")]
        lines.append(f"| {label} | " + " | ".join(cells) + " |")
    return lines


def _data_words(doc) -> str:
    dataset = doc["dataset"]
    kind = "synthetic AVD" if dataset.get("synthetic", True) else "AVD"
    return kind


def _training_words(doc) -> str:
    cached = doc.get("cached_training")
    if cached and cached.get("tested_now"):
        return (f"its trained state after {cached['chunks']} chunks read from the cache of a training of the same "
                f"settings ({cached['seconds']:.0f} s until then) and tested now under this test policy")
    if cached:
        return (f"its test evaluations read from the cache of a training of the same settings run to "
                f"{cached['chunks']} chunks ({cached['seconds']:.0f} s), of which these are the first "
                f"{doc['learning_steps']:,} learning steps")
    return f"trained in {doc.get('train_seconds', 0):.0f} s"


def _caption(doc) -> str:
    d = doc["dataset"]
    tasks = d.get("tasks", {})
    if "train_tasks" not in tasks and tasks:
        tasks = next(iter(tasks.values()))
    return (f"{doc['seeds']} seeds, mean ± 95% CI; {doc['backbone']['name']} features "
            f"({doc['backbone']['weights']}), inputs normalised {d.get('normalisation', 'per_dimension')!r} "
            f"(aodjax.agents.dqn_data.NORMALISATIONS); test policy {doc.get('test_policy', 'argmax')!r} "
            f"(aodjax.agents.dqn.TEST_POLICIES) of the {doc.get('test_network', 'online')} network; {tasks.get('train_tasks', '?')} training tasks, test tasks "
            f"{tasks.get('test_tasks', '?')}; success = reaching the GMES end state within {doc.get('budget', DEFAULT_BUDGET)} moves "
            f"(SR@k: within k); AS = mean moves of the successes; {_training_words(doc)}. "
            "TAM = the per_state reading of the action memory (docs/decisions.md D3.5); RTA = DQN. "
            f"GMES visibility rule {tasks.get('gmes_visibility', 'any_box')!r}"
            + (f", {tasks['gmes_end_states_only_at_difficulty_5']} tasks end at a view that shows the target only "
               "at difficulty 5" if "gmes_end_states_only_at_difficulty_5" in tasks else "") + ".")


def paired_difference_lines(doc) -> list[str]:
    """The table of `paired_differences` after the last chunk: TAM - baseline SR, each scan and the average."""
    final = [p for p in doc.get("paired_differences", []) if "step" not in p]
    if not final:
        return []
    scans = list(doc["dataset"]["scans_test"]) + ["average"]
    budget = doc.get("budget", DEFAULT_BUDGET)
    method = final[0]["method"]
    lines = ["", f"Paired differences {method} - baseline of SR@{budget} over the same seeds (mean ± 95% CI of "
             f"the per-seed differences; an interval that excludes 0 is a difference the seeds support):", "",
             "| baseline | " + " | ".join(f"{method} - baseline, SR {s}" for s in scans) + " | seeds |",
             "|---" * (len(scans) + 2) + "|"]
    for baseline in dict.fromkeys(p["baseline"] for p in final):
        cells = []
        for scan in scans:
            match = [p for p in final if p["baseline"] == baseline and p.get("scan") == scan]
            ci = match[0]["ci95"] if match else None
            cells.append("" if not match else f"{match[0]['mean']:+.3f}" +
                         (f" ± {ci:.3f}" if ci is not None and np.isfinite(ci) else ""))
        seeds = max((p["n"] for p in final if p["baseline"] == baseline), default=0)
        lines.append(f"| {baseline} | " + " | ".join(cells) + f" | {seeds} |")
    return lines


def report_section(results_dir) -> str:
    results_dir = Path(results_dir)
    docs = {}
    for path in sorted(results_dir.glob("tam_*.json")):
        if ".slice-" in path.name:
            continue
        try:
            docs[path.stem] = read_experiment(path)
        except ValueError:
            continue
    if not docs:
        return "_No TAM results yet: run `aodjax train experiments/configs/tam_*.toml`._\n"
    out = ["Published numbers are from the paper on the real AVD and are a reference only: ours are on the "
           "data named in each title. The same method, setting and seeds in two tables (TAM in Table 3 and "
           "Table 7, say) can differ: the runs draw the same random numbers, but batched with other runs their "
           "matmuls round differently in the last bits, and training amplifies that.", ""]
    for name, doc in docs.items():
        words, rows = _data_words(doc), doc["rows"]
        if name == "tam_ceilings":
            continue   # its own section, last (it compares with Table 3)
        methods = list(dict.fromkeys(r["method"] for r in rows))
        reproduces = doc.get("reproduces", "")
        if name.startswith("tam_table5_oda"):
            labels = sorted({r["oda"] for r in rows if "oda" in r})
            table = []
            for method in methods:
                for reading in dict.fromkeys(r["oda_reading"] for r in rows if "oda_reading" in r):
                    table += [f"{method}, ODA {'at test only' if reading == 'test' else 'in training and test'}:", ""]
                    table += methods_table_lines(doc, "oda", labels, {"method": method, "oda_reading": reading}) + [""]
        elif name.startswith("tam_table6_state"):
            labels = list(dict.fromkeys(r["state_space"] for r in rows if "state_space" in r))
            table = methods_table_lines(doc, "state_space", labels)
        elif name.startswith("tam_table7_fig8"):
            table = methods_table_lines(doc, "method", [m for m in methods if any(
                r.get("selection") == "best" and r["method"] == m for r in rows)], {"selection": "best"})
            table += ["", "Best evaluation of each seed by average SR; learning steps of the best: " + ", ".join(
                f"{m} {_cell(rows, method=m, metric='best_learning_steps')}" for m in methods
                if _cell(rows, method=m, metric='best_learning_steps'))]
        elif name.startswith("tam_fig7"):
            table = ["| method | PTPM mean over steps | PTPB at the last step | PT at the last step |",
                     "|---|---|---|---|"]
            for m in methods:
                last = max(r["step"] for r in rows if r["method"] == m)
                ptpm = [r["mean"] for r in rows if r["method"] == m and r["metric"] == "PTPM"]
                table.append(f"| {m} | {np.mean(ptpm):.3f} | {_cell(rows, method=m, metric='PTPB', step=last)} | "
                             f"{_cell(rows, method=m, metric='PT', step=last)} |")
        else:
            table = methods_table_lines(doc, "method", methods)
        table += paired_difference_lines(doc)
        title = f"### {reproduces or name} on {words} ({name}){title_suffix(doc)}"
        note = study_note(name, doc, docs)
        out += [title, "", *([note, ""] if note else []), _caption(doc), ""] + table + [""]
        for plot in doc.get("plots", []):
            out += [f"![{plot} ({words})]({plot})", ""]
    if "tam_ceilings" in docs:
        out += ceilings_section(docs["tam_ceilings"], docs, _data_words(docs["tam_ceilings"]))
    return "\n".join(out)


# ------------------------------------------------------------------------------------------ tam_ceilings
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


def _limit(rows, policy: str, budget) -> tuple[float, float]:
    """(lower, upper) average SR of the best policy of a test rule (aodjax.limits): equal where exact, NaN
    where the results file has no limit rows."""
    where = {"method": BEST_POLICY[policy], "scan": "average", "budget": budget, "test_policy": policy}
    return _mean(rows, metric="SR", **where), _mean(rows, metric="SR_upper", **where)


def _bounded(lower: float, upper: float) -> str:
    """A limit's cell: its value where exact (lower = upper), lower-upper where it is bracketed."""
    if not np.isfinite(lower):
        return ""
    return f"{lower:.2f}" if lower == upper else f"{lower:.2f}-{upper:.2f}"


def _of_limit(sr: float, limit: tuple[float, float]) -> str:
    """SR over the limit; a range where the limit is only bracketed."""
    lower, upper = limit
    if not (np.isfinite(sr) and np.isfinite(lower) and lower > 0):
        return ""
    return _bounded(sr / upper, sr / lower)


def _ceiling_lines(doc, table3: dict, policy: str) -> list[str]:
    rows = [r for r in doc["rows"] if r.get("test_policy") == policy]
    budgets = sorted({r["budget"] for r in rows if r["metric"] == "SR" and "budget" in r})
    budget = doc.get("budget", max(budgets))
    limit = _limit(rows, policy, budget)
    head = (["row", "state", "end reward", "a_max accuracy (test scans)"] + [f"SR@{b}" for b in budgets]
            + [f"AS@{budget}", f"SPL@{budget}", f"SR@{budget} / {BEST_POLICY[policy]}'s"])
    lines = ["| " + " | ".join(head) + " |", "|---" * len(head) + "|"]

    def line(label, source, where, accuracy="", state=None):
        cells = [_cell(source, metric="SR", scan="average", budget=b, **where) for b in budgets]
        cells += [_cell(source, metric=m, scan="average", budget=budget, **where) for m in ("AS", "SPL")]
        sr = _mean(source, metric="SR", scan="average", budget=budget, **where)
        lines.append(f"| {label} | {state or where.get('state_space', '')} | {where.get('end_reward', '')} | {accuracy} | "
                     + " | ".join(cells) + f" | {_of_limit(sr, limit)} |")

    if np.isfinite(limit[0]):
        line(SHORTEST_PATH, rows, {"method": SHORTEST_PATH})
        cells = [_bounded(*_limit(rows, policy, b)) for b in budgets] + ["", ""]
        lines.append(f"| {BEST_POLICY[policy]} |  |  |  | " + " | ".join(cells) + f" | {_of_limit(limit[0], limit)} |")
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
    limit_methods = {SHORTEST_PATH, BEST_POLICY[policy]}
    for method in dict.fromkeys(r["method"] for r in rows if "end_reward" not in r and "state_space" not in r
                                and r["method"] not in limit_methods):
        line(f"floor {method}", rows, {"method": method})
    return lines


def _tabular_lines(doc) -> list[str]:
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
        limit = _limit(rows, policy, budget)
        if np.isfinite(limit[0]):
            bracket = "" if limit[0] == limit[1] else " (lower-upper bound)"
            parts.append(f"Under {policy}, the limit, the {BEST_POLICY[policy]}, reaches SR@{budget} "
                         f"{_bounded(*limit)}{bracket}, the shortest path to the known end state "
                         f"{sr(method=SHORTEST_PATH, test_policy=policy):.2f}.")
        else:
            parts.append(f"Under {policy}, this results file has no limit rows (rerun tam_ceilings).")
        imitation = sr(method=CLASSIFIER, state_space=oracle, test_policy=policy)
        parts.append(f"The GMES walk reaches {sr(method=GMES_WALK, test_policy=policy):.2f} "
                     f"({_of_limit(sr(method=GMES_WALK, test_policy=policy), limit)} of the limit) and the {oracle} "
                     f"a_max imitation (a_max accuracy {acc(oracle):.2f}) {imitation:.2f} "
                     f"({_of_limit(imitation, limit)} of the limit).")
        for end_reward in end_rewards:
            best = max(methods, key=lambda m: sr(method=m, end_reward=end_reward, test_policy=policy))
            value = sr(method=best, end_reward=end_reward, test_policy=policy)
            parts.append(f"RL on the {oracle} state with end reward {end_reward:g} "
                         f"({'Eq. 8' if end_reward == 1.0 else 'a variant, not in the paper'}): best {best} "
                         f"{value:.2f} ({_of_limit(value, limit)} of the limit).")
        if policy in table3:
            t3_rows = table3[policy]["rows"]
            t3 = {m: _mean(t3_rows, method=m, metric="SR", scan="average", budget=budget)
                  for m in dict.fromkeys(r["method"] for r in t3_rows) if m in methods}
            space = table3[policy]["dataset"].get("state_space", "rgb+box")
            if t3 and space in spaces:
                best = max(t3, key=t3.get)
                parts.append(f"Table 3's best ({best}, {space}) reaches {t3[best]:.2f} "
                             f"({_of_limit(t3[best], limit)} of the limit) against the {space} a_max imitation's "
                             f"{sr(method=CLASSIFIER, state_space=space, test_policy=policy):.2f}.")
                for name in TABLE3_LONGER:
                    longer = docs.get(name)
                    if longer is None or longer.get("test_policy") != policy:
                        continue
                    if on_other_data(longer, docs):
                        parts.append(f"{name} ran on other data than these ceilings: not compared.")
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


def _limits_words(doc) -> str:
    """The caption's account of the limits rows (aodjax/limits.py) and of the last column."""
    exact = "; ".join(policy + ": " + ", ".join(f"{n['exact_blocks']} of {n['blocks']} at SR@{budget}"
                                               for budget, n in solved.items() if budget != "seconds")
                      for policy, solved in doc.get("limits", {}).items())
    return (f"Limits (aodjax/limits.py), under each test rule: {SHORTEST_PATH} = the fewest moves to each test "
            f"task's own end state (under argmax_no_undo without undoing the last move), a bound on every policy; "
            f"{BEST_POLICY['argmax']} / {BEST_POLICY['argmax_no_undo']} = the largest share of test tasks that one "
            f"fixed policy of (view, target), or of (view, last move, target) over the moves argmax_no_undo allows, "
            f"brings to their own end states within the budget, solved per (scan, target) by an integer programme "
            f"(scipy.optimize.milp, HiGHS); a cell reads lower-upper where some (scan, target) was only bracketed"
            + (f" (the (scan, target) blocks solved exactly: {exact})" if exact else "") + ". The last column is SR "
            "over that best policy's SR under the same test rule (a range where it is bracketed).")


def ceilings_section(doc, docs: dict, words: str) -> list[str]:
    """The report's "TAM: what limits SR" from tam_ceilings.json and Table 3's results files."""
    table3 = _table3_docs(docs)
    c = doc["classifier"]
    runs = (f"The Table 3 rows are {', '.join(f'{TABLE3_BY_POLICY[p]} under {p}' for p in table3)}. "
            if table3 else "")
    out = [f"### TAM: what limits SR, on {words} (tam_ceilings){title_suffix(doc)}", "",
           f"{doc['seeds']} seeds, mean ± 95% CI; {doc['backbone']['name']} features ({doc['backbone']['weights']}). "
           f"a_max imitation: the TAM network (hidden {c['hidden']}) trained by cross-entropy on a_max (Eq. 9) at "
           f"the training scans' visible (view, target) pairs ({doc['classifier_pairs']}), its steps (up to "
           f"{c['rounds'] * c['eval_every']}) chosen on the validation scans {', '.join(doc['ceilings']['validation_scans'])} "
           f"(training scans held out), then run from every test task as a policy. RL: the Table 3 methods with "
           f"this run's settings (its title's; {doc['learning_steps']} learning steps) on the "
           f"{doc['ceilings']['rl_state_space']} state (the target's camera-frame position from the depth at its "
           f"box, and the move mask). {runs}{_limits_words(doc)}", ""]
    for policy in dqn.TEST_POLICIES:
        out += [f"Test policy {policy}:", ""] + _ceiling_lines(doc, table3, policy) + [""]
    out += ["Tabular Q-learning over (view, target), tested from its own training tasks (the training scans):", ""]
    out += _tabular_lines(doc) + ["", "**Conclusions** (every number from the results files): " + _conclusions(doc, table3, docs), ""]
    return out
