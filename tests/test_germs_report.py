"""The GERMS results file's training rows and the Table 2 report text (labels that follow the run)."""

import json
import types

import numpy as np

from aodjax.results import row
from experiments.germs.report import report_section
from experiments.germs.runners import training_rows
from experiments.germs.settings import METHODS


def test_training_rows_per_arm_and_chunk_over_seeds():
    loss = np.array([[4.0, 2.0, 1.0], [6.0, 3.0, 2.0]])            # [seeds, chunks]
    accuracy = np.array([[0.5, 0.6, 0.7], [0.4, 0.5, 0.9]])
    run = {"config": types.SimpleNamespace(iterations=12, num_chunks=3),
           "training": {"left": {"train_loss": loss, "train_accuracy": accuracy}}}
    rows = {(r["metric"], r["chunk"]): r for r in training_rows(run)}
    assert set(rows) == {(m, c) for m in ("train_loss", "train_accuracy") for c in (1, 2, 3)}
    for c in range(3):
        assert rows[("train_loss", c + 1)]["per_seed"] == list(loss[:, c])
        assert rows[("train_loss", c + 1)]["mean"] == np.mean(loss[:, c])
        assert rows[("train_accuracy", c + 1)]["mean"] == np.mean(accuracy[:, c])
        assert rows[("train_accuracy", c + 1)]["iterations"] == 4 * (c + 1) and rows[("train_loss", 1)]["arm"] == "left"


def test_table2_text_names_the_horizon_and_no_seed_count_for_sequential(tmp_path):
    def steps(method, target, level, per_seed):
        return {**row(method, "steps_to_accuracy", per_seed, arm="left"), "target": target, "level": level,
                "threshold": level, "steps_of_mean_curve": per_seed[0], "reached": int(np.isfinite(per_seed).sum())}
    rows = [steps(m, "accuracy", 0.5, [2.0, 3.0, np.nan] if m != "Sequential" else [7.0]) for m in METHODS]
    rows += [steps(m, "fraction_of_best", 0.9, [4.0, 5.0, np.nan] if m != "Sequential" else [9.0]) for m in METHODS]
    rows.append({**row("DQL", "train_loss", [1.0, 2.0, 3.0], arm="left", chunk=1), "iterations": 10})
    doc = {"dataset": {"synthetic": True, "arms": ["left"]}, "seeds": 3, "eval_steps": 12, "rows": rows}
    (tmp_path / "germs_table2.json").write_text(json.dumps(doc))
    text = report_section(tmp_path)
    assert "- = not within 12 steps" in text and "30 steps" not in text
    assert "| left | Sequential | 9 |" in text                          # deterministic: the step alone
    assert "| left | DQL | 4 (4.5 ± 6.4, 2 of 3 seeds) |" in text and "n=" not in text
