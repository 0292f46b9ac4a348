"""The history settings are chosen on validation scans drawn from each split's training scans only."""

import pytest

from aodjax.config import ConfigError, dataclass_from_table, load_config
from experiments.history.settings import SPLITS, TuneSettings, read_settings, validation_scans

PUBLIC_SCANS = ("Home_001_1", "Home_001_2", "Home_002_1", "Home_003_1", "Home_003_2", "Home_004_1", "Home_004_2",
                "Home_005_1", "Home_005_2", "Home_006_1", "Home_008_1", "Home_014_1", "Home_014_2", "Office_001_1")


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_validation_scans_are_training_scans_of_their_split_and_reproducible(seed):
    for split, test_scans in SPLITS.items():
        held_out = validation_scans(PUBLIC_SCANS, split, 2, seed)
        assert len(set(held_out)) == 2 and not set(held_out) & set(test_scans)
        assert set(held_out) <= set(PUBLIC_SCANS)
        assert validation_scans(reversed(PUBLIC_SCANS), split, 2, seed) == held_out


def test_the_tuning_config_reads_and_checks_its_table():
    cfg = load_config("experiments/tuning/history_tune.toml")
    assert read_settings(cfg).hparams.entropy_coef == 0.0
    assert TuneSettings(**{k: tuple(v) if isinstance(v, list) else v for k, v in cfg["tune"].items()}).methods
    cfg["tune"] = {"entropy_coefs": [-1.0]}
    with pytest.raises(ConfigError, match="entropy_coefs"):
        dataclass_from_table(TuneSettings, cfg["tune"], "history_tune.toml: [tune]")


def test_the_variant_tables_use_the_value_the_committed_tuning_chose_and_the_paper_tables_none():
    """The entropy bonus of every history variant is the one results/history_tune.json chose on validation
    scans; the paper-protocol tables have none, and test with plain argmax."""
    import json
    from pathlib import Path
    chosen = json.loads(Path("results/history_tune.json").read_text())["chosen"]["entropy_coef"]
    for name in ("history_table1", "history_table2", "history_fig3"):
        paper = read_settings(load_config(f"experiments/configs/{name}.toml"))
        variant = read_settings(load_config(f"experiments/configs/{name}_variant.toml"))
        assert paper.hparams.entropy_coef == 0.0 and paper.agent["test_policy"] == "argmax"
        assert variant.hparams.entropy_coef == chosen and variant.agent["test_policy"] == "argmax_unvisited"
        assert "Random_unvisited" in variant.table.methods and "Random_unvisited" not in paper.table.methods
