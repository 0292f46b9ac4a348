"""The GERMS experiments' Fig. 7 plot and their section of results/report.md."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np

from aodjax.agents import dql
from aodjax.results import mean_ci95, read_experiment, save_figure
from experiments.context import study_note
from experiments.departures import describe, doc_labels, title_suffix
from experiments.germs.settings import METHODS, PAPER_TABLE2, PAPER_THRESHOLDS, RANDOM_NEW, TRAINING_METRICS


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


# ------------------------------------------------------------------------------------------ report
def _fmt_steps(value) -> str:
    return "-" if value is None or not np.isfinite(value) else f"{value:.3g}"


def _fmt_ci(r: dict, scale: float) -> str:
    return f"{scale * r['mean']:.3g} ± {scale * r['ci95']:.2g}" if np.isfinite(r["ci95"]) else f"{scale * r['mean']:.3g}"


def _fig7_lines(doc: dict, image: str, docs: dict) -> list[str]:
    """Markdown of one Fig. 7 result: accuracy and distinct frames at some steps, settings, timings, data;
    a study's note (experiments.context.study_note, against the other results files in docs)."""
    note = study_note(doc["experiment"], doc, docs)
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
              f"`{doc['config']['reward']}`, DQL variant `{dql_config['variant']}`{changed})"
              f"{title_suffix(doc)}", "", *([note, ""] if note else []),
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
    lines += ["", "DQL settings that differ from the defaults of aodjax/agents/dql.py (the config file says why "
              "each differs): " + (", ".join(departures) or "none") + ". Where those defaults come from "
              "(docs/decisions.md D5.2): the paper gives the layers, actions, reward, game length, minibatch, "
              "learning-rate schedule and iterations; gamma = 0.9, the width 512 and the weight initialisation "
              "come from the public code; Boltzmann selection at temperature 1 and greedy test moves are this "
              "project's readings of \"probabilistic action selection\" and of a test the paper does not "
              "describe."]
    labels = doc_labels(doc)
    if labels:
        text = describe(labels, "GERMS")
        lines += ["", text[0].upper() + text[1:] + "."]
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


def _table2_lines(doc: dict) -> list[str]:
    """Markdown of one Table 2 result: steps to the paper's accuracy levels and to fractions of the best."""
    data = "synthetic GERMS" if doc["dataset"]["synthetic"] else "GERMS"
    suffix = title_suffix(doc)
    rows = [r for r in doc["rows"] if r.get("target") == "accuracy"]
    levels = sorted({r["level"] for r in rows})
    head = "| arm | method | " + " | ".join(f"{100 * l:g}%" for l in levels) + " |"
    rule = "|---|---|" + "---|" * len(levels)
    lines = [f"### Table 2 on {data}{suffix}: steps to reach an accuracy (mean curve over {doc['seeds']} seeds; "
             f"- = not within {doc['eval_steps']} steps)", "", head, rule]
    for arm in doc["dataset"]["arms"]:
        for method in METHODS:
            cells = {r["level"]: r for r in rows if r["arm"] == arm and r["method"] == method}
            lines.append(f"| {arm} | {method} | " + " | ".join(
                _fmt_steps(cells[l]["steps_of_mean_curve"]) for l in levels) + " |")
    fractions = [r for r in doc["rows"] if r.get("target") == "fraction_of_best"]
    levels = sorted({r["level"] for r in fractions})
    lines += ["", f"### Table 2 on {data}{suffix}, relative: steps to reach a fraction of each arm's best mean "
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
    return lines + [""]


def report_section(results_dir) -> str:
    """The paper's protocol first (germs_fig7_paper and its longer game plays, germs_table2_paper), then the
    variants."""
    results_dir = Path(results_dir)
    lines = []
    names = ("germs_fig7_paper", "germs_fig7_game10", "germs_fig7_game20", "germs_fig7")
    docs = {name: read_experiment(results_dir / f"{name}.json") for name in names
            if (results_dir / f"{name}.json").is_file()}
    for name, doc in docs.items():
        lines += _fig7_lines(doc, f"{name}.png", docs)
    tables = [results_dir / f"{name}.json" for name in ("germs_table2_paper", "germs_table2")]
    for path in tables:
        if path.is_file():
            lines += _table2_lines(read_experiment(path))
    if any(path.is_file() for path in tables):
        lines += ["### Table 2 as published (real GERMS, 136 objects, VGG/AlexNet beliefs; not comparable "
                  "to the synthetic numbers above)", "",
                  "| arm | method | " + " | ".join(f"{100 * l:g}%" for l in PAPER_THRESHOLDS) + " |",
                  "|---|---|" + "---|" * len(PAPER_THRESHOLDS)]
        for (arm, method), values in PAPER_TABLE2.items():
            lines.append(f"| {arm} | {method} | " + " | ".join(_fmt_steps(v) for v in values) + " |")
        lines.append("")
    return "\n".join(lines)
