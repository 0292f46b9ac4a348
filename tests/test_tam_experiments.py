"""The TAM experiment runners' config checks (experiments/tam.py): one-line errors naming file and key."""

import pytest

from aodjax.config import ConfigError
from experiments import tam


def cfg(runner="table3", sweep=None, hparams=None):
    return {"_path": "exp.toml", "experiment": {"name": "x", "paper": "TAM", "runner": runner},
            "run": {"seeds": 2}, "sweep": sweep or {}, "hparams": hparams or {}}


@pytest.mark.parametrize("runner, sweep, hparams, message", [
    ("table3", {"methods": []}, None, r"\[sweep\]: methods is empty"),
    ("table3", {"oda": [0.7]}, None, r"\[sweep\] \(table3 runner\): unknown key 'oda'"),
    ("table5_oda", {"methods": ["TAM"]}, None, r"\[sweep\] oda is missing or empty"),
    ("table5_oda", {"oda": [70.0]}, None, r"oda 70.0 is not in \[0, 1\]"),
    ("table5_oda", {"oda": [0.7], "oda_readings": ["train"]}, None, r"oda reading 'train'"),
    ("table5_oda", {"oda": [0.7], "floors": ["Random"]}, None, r"unknown key 'floors'"),
    ("table6_state", {"state_spaces": []}, None, r"\[sweep\] state_spaces is missing or empty"),
    ("table3", None, {"epsilon": 1.5}, r"\[hparams\] epsilon = 1.5 is out of range \(\[0, 1\]\)"),
    ("table3", None, {"lr": 0.0}, r"\[hparams\] lr = 0.0 is out of range \(> 0\)"),
    ("table3", None, {"test_oda": -0.1}, r"test_oda = -0.1 is out of range"),
])
def test_impossible_sweeps_and_hparams_are_one_line_errors(runner, sweep, hparams, message):
    with pytest.raises(ConfigError, match=message) as err:
        tam._settings(cfg(runner, sweep, hparams))
    assert "\n" not in str(err.value) and str(err.value).startswith("exp.toml")


def test_every_runner_declares_its_sweep_keys():
    assert set(tam.RUNNER_SWEEP_KEYS) == set(tam.EXPERIMENTS)
    for runner, (keys, required) in tam.RUNNER_SWEEP_KEYS.items():
        tam._settings(cfg(runner, {key: value for key, value in
                                   {"oda": [0.8], "state_spaces": ["rgb+box"]}.items() if key in required}))
