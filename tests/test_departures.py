"""The report's departures check: every config setting that differs from the paper's protocol is labelled."""

import dataclasses
from pathlib import Path

import pytest

from aodjax.config import load_config
from experiments.departures import PAPER_PROTOCOL, SETTINGS_CLASSES, check, departures, effective_value, title_suffix

EXPERIMENTS = Path(__file__).parent.parent / "experiments"
CONFIGS = sorted(EXPERIMENTS.glob("configs/*.toml")) + sorted(EXPERIMENTS.glob("tuning/*.toml"))


@pytest.mark.parametrize("path", CONFIGS, ids=[p.stem for p in CONFIGS])
def test_every_departure_of_a_config_is_labelled(path):
    assert check(load_config(path)) == []


def test_each_paper_table_has_a_paper_protocol_config():
    papers = {load_config(p)["experiment"]["name"]: departures(load_config(p)) for p in CONFIGS}
    for name in ("tam_table3", "tam_table5_oda", "tam_table6_state", "tam_table7_fig8", "tam_fig7"):
        assert papers[name] == {}, name
        assert papers[f"{name}_variant"], f"{name}_variant"


def test_the_check_fails_on_an_unlabelled_departure_and_on_a_stale_label():
    cfg = {"experiment": {"name": "x", "paper": "TAM"}, "data": {"normalisation": "none", "train_episode_steps": 0},
           "agent": {"test_policy": "argmax", "test_network": "target"}}
    assert check(cfg) == []
    cfg["agent"]["test_policy"] = "argmax_no_undo"
    (problem,) = check(cfg)
    assert "agent.test_policy = 'argmax_no_undo' differs from the paper's 'argmax'" in problem
    cfg["departures"] = {"agent.test_policy": "test rule argmax_no_undo"}
    assert check(cfg) == []
    assert title_suffix(cfg["departures"]) == " (not in the paper: test rule argmax_no_undo)"
    cfg["departures"]["data.normalisation"] = "balanced"
    (problem,) = check(cfg)
    assert "data.normalisation labels a setting that does not depart" in problem
    # a key the config leaves out takes its settings class's default: the data defaults are the paper's
    del cfg["data"]["normalisation"]
    assert effective_value(cfg, "TAM", "data.normalisation") == "none"


def test_the_protocol_names_real_settings():
    """Every setting of PAPER_PROTOCOL is a field of its table's settings class (a misspelt key would
    never be compared)."""
    for paper, settings in PAPER_PROTOCOL.items():
        for setting in settings:
            table, key = setting.split(".")
            fields = {f.name for f in dataclasses.fields(SETTINGS_CLASSES[paper][table])}
            assert key in fields, (paper, setting)
