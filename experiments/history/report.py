"""The history experiments' Fig. 3 plot and their section of results/report.md."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from aodjax.agents import history
from aodjax.results import read_experiment, save_figure
from experiments.departures import title_suffix
from experiments.history.settings import SPLITS


def data_words(synthetic: bool) -> str:
    return "synthetic AVD" if synthetic else "AVD"


def plot_fig3(rows: list[dict], methods, seeds: int, synthetic: bool, path: Path) -> Path:
    """Fig. 3 from its rows: SR (mean and 95% interval over seeds) against the number of moves."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    words = data_words(synthetic)
    figure, axes = plt.subplots(1, 2, figsize=(10, 4), sharey=True)
    for ax, scenes in zip(axes, ("known", "unknown")):
        for method in methods:
            curve = sorted((r for r in rows if r["method"] == method and r["scenes"] == scenes),
                           key=lambda r: r["step"])
            steps = np.asarray([r["step"] for r in curve])
            mean = np.asarray([r["mean"] for r in curve])
            half = np.nan_to_num(np.asarray([r["ci95"] for r in curve]))
            ax.plot(steps, mean, marker="o", markersize=3, label=method)
            ax.fill_between(steps, mean - half, mean + half, alpha=0.2)
        ax.set_title(f"{scenes} scenes ({words}, {seeds} seeds, 95% CI)")
        ax.set_xlabel("number of moves")
        ax.grid(alpha=0.3)
    axes[0].set_ylabel("success rate")
    axes[1].legend()
    figure.suptitle(f"Fig. 3 reproduced on {words}: SR against the number of moves")
    figure.tight_layout()
    return save_figure(figure, path, dpi=120)



# ---------------------------------------------------------------------------------- report
RESULTS = ("history_table1", "history_table1_variant", "history_table2", "history_table2_variant",
           "history_fig3", "history_fig3_variant")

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
    for name in RESULTS:                     # each table under the paper's protocol, then its variant
        path = results_dir / f"{name}.json"
        if path.is_file():
            try:
                docs[name] = read_experiment(path)
            except ValueError:
                pass
    if not docs:
        return "_No history-paper results yet: run `aodjax train experiments/configs/history_*.toml`._\n"
    words = data_words(next(iter(docs.values())).get("dataset", {}).get("synthetic", True))
    out = [f"Ours: mean ± 95% interval over seeds on {words}; published: the paper on the real AVD (a "
           "reference only, other data). Success = target detector score > 0.8. Random and Forward are not "
           "trained (one rollout per seed). RM = the reference policy of the AVD authors: the same image "
           "encoder, box and move-mask inputs and move scores without the history branch, trained the same "
           "way (docs/decisions.md D1.4). The history branch is an LSTM over vectors (each past view's "
           "encoder output, flattened, with its move), where the paper describes a ConvLSTM: a departure "
           "(docs/decisions.md D4.1).", ""]
    out += [_choices(next(iter(docs.values()))), ""]
    tune = _tune_line(results_dir)
    if tune:
        out += [tune, ""]
    for name, doc in docs.items():
        out += {"table1": _table1_lines, "table2": _table2_lines, "fig3": _fig3_lines}[name.split("_")[1]](doc, words)
    return "\n".join(out)


def _table1_lines(doc: dict, words: str) -> list[str]:
    methods = list(dict.fromkeys(r["method"] for r in doc["rows"]))
    out = [f"**Table I ({words}): SR at T = 16 per test scan, {doc['seeds']} seeds"
            f"{title_suffix(doc)}** "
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
    return out


def _table2_lines(doc: dict, words: str) -> list[str]:
    methods = list(dict.fromkeys(r["method"] for r in doc["rows"]))
    out = [f"**Table II ({words}): APL and final score at T = 10, {doc['seeds']} seeds"
            f"{title_suffix(doc)}** "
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
    return out


def _fig3_lines(doc: dict, words: str) -> list[str]:
    out = [f"**Fig. 3 ({words}): SR against the number of moves{title_suffix(doc)}** "
            f"— ![fig3]({doc.get('plot')})", ""]
    methods = list(dict.fromkeys(r["method"] for r in doc["rows"]))
    for scenes in ("known", "unknown"):
        out += [f"{scenes} scenes:", "", "| moves | " + " | ".join(methods) + " |",
                "|---|" + "---|" * len(methods)]
        for k in (1, 2, 4, 8, 12, 16):
            out.append(f"| {k} | " + " | ".join(_cell(doc["rows"], method=m, scenes=scenes, step=k)
                                               for m in methods) + " |")
        out.append("")
    return out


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
            f"Adam lr {hp.get('lr')}{_lr_schedule(hp)}, entropy bonus {hp.get('entropy_coef')}"
            f"{' (the paper has none)' if hp.get('entropy_coef') else ''}, baseline = leave-one-out batch mean"
            f"{', advantages divided by their batch deviation' if hp.get('standardise_advantage') else ''}; "
            f"test moves {a.test_policy!r}; {data.get('max_eval_tasks')} test tasks per split and scene kind. "
            "Why: the budget went into episodes and updates at a 4x4 map and narrow convs; the box (Eq. 5, per "
            "coordinate) and the pooled maps (per channel) are standardised with statistics of the split's "
            "training data only (its training tasks, its training scans' views; not in the paper), so that each "
            "input reaches the network at unit scale. Each table comes first under the paper's protocol (plain "
            "argmax, Eq. 6; no entropy bonus), then as a variant (not in the paper): the test rule "
            "\"argmax_unvisited\" (argmax over the moves that do not lead back into the observed history; a "
            "memoryless argmax loops once it revisits a view) with its matched floor Random_unvisited (a "
            "uniform draw over the same moves), and an entropy bonus against an early collapse of the softmax "
            "onto one move, its value chosen by `aodjax train experiments/tuning/history_tune.toml` on "
            "validation scans drawn from each split's training scans, never a test scan (docs/decisions.md "
            "D4.6). All splits and seeds of a method train in one compiled program (the split is a vmapped "
            "task-set index)." + cost)


def _tune_line(results_dir: Path) -> str:
    """The history_tune result in one paragraph: validation SR per entropy_coef and the value chosen."""
    path = results_dir / "history_tune.json"
    if not path.is_file():
        return ("_The variant's entropy bonus has no validation run yet: run `aodjax train "
                "experiments/tuning/history_tune.toml`._")
    doc = read_experiment(path)
    average = [r for r in doc["rows"] if r.get("split") == "average"]
    cells = "; ".join(f"{r['method']} at {r['entropy_coef']:g}: {_cell(average, method=r['method'], entropy_coef=r['entropy_coef'])}"
                      for r in average)
    scans = ", ".join(f"split {k}: {' and '.join(v)}" for k, v in doc.get("validation_scans", {}).items())
    return (f"**Settings chosen on validation scans** (results/history_tune.json, {doc['seeds']} seeds; held out "
            f"of the training scans: {scans}): validation SR at T = 16, {cells}. Chosen: entropy_coef = "
            f"{doc['chosen']['entropy_coef']:g}, used by the variant tables.")


def _lr_schedule(hp: dict) -> str:
    fraction = hp.get("final_lr_fraction", 1.0)
    return "" if fraction == 1.0 else f" falling linearly to {fraction}x over the updates (not in the paper)"
