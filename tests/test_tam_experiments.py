"""The TAM experiment runners' config checks (experiments/tam/): one-line errors naming file and key."""

import pytest

from aodjax.config import ConfigError
from experiments.tam.report import methods_table_lines
from experiments.run import RUNNERS
from experiments.tam.settings import RUNNER_SWEEP_KEYS, read_settings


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
    ("table3", None, {"epsilon": 1.5}, r"\[hparams\] epsilon = 1.5 must lie in \[0, 1\]"),
    ("table3", None, {"lr": 0.0}, r"\[hparams\] lr = 0 must lie in \(0, inf\)"),
    ("table3", None, {"test_oda": -0.1}, r"test_oda = -0.1 must lie in \[0, 1\]"),
])
def test_impossible_sweeps_and_hparams_are_one_line_errors(runner, sweep, hparams, message):
    with pytest.raises(ConfigError, match=message) as err:
        read_settings(cfg(runner, sweep, hparams))
    assert "\n" not in str(err.value) and str(err.value).startswith("exp.toml")


def test_every_runner_declares_its_sweep_keys():
    assert set(RUNNER_SWEEP_KEYS) == set(RUNNERS["TAM"])
    for runner, (keys, required) in RUNNER_SWEEP_KEYS.items():
        read_settings(cfg(runner, {key: value for key, value in
                                   {"oda": [0.8], "state_spaces": ["rgb+box"]}.items() if key in required}))


def test_methods_table_cells_intervals_and_the_bare_optimal_path():
    """SR and AS carry their 95% interval, an AS with no success reads n/a, and the test tasks' shortest
    path (the same for every seed) prints without an interval."""
    from aodjax.results import row
    scans = ["A", "B"]
    rows = [row("TAM", "SR", [0.4, 0.6], scan=s, budget=100) for s in scans + ["average"]]
    rows += [row("TAM", "AS", [5.0, 7.0], scan="A", budget=100),
             row("TAM", "AS", [float("nan")] * 2, scan="B", budget=100),
             row("TAM", "AS", [5.0, 7.0], scan="average", budget=100),
             row("TAM", "SPL", [0.2, 0.3], scan="average", budget=100),
             row("TAM", "optimal_AS", [3.93, 3.93], scan="average")]
    doc = {"rows": rows, "dataset": {"scans_test": scans}, "budget": 100}
    header, _, line = methods_table_lines(doc, "method", ["TAM"])
    cells = dict(zip(header.strip("| ").split(" | ")[1:], line.strip("| ").split(" | ")[1:]))
    assert cells["SR A"].startswith("0.50 ± ") and cells["AS average"].startswith("6.00 ± ")
    assert cells["AS B"] == "n/a" and cells["optimal AS average"] == "3.93"
