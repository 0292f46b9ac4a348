"""Impossible DQL settings in a GERMS config: one-line errors naming the file, the table and the key."""

import re

import pytest

from aodjax.agents import dql
from aodjax.config import ConfigError, load_config
from experiments.context import Experiment, RunContext
from experiments.germs.runners import accuracy_curves
from experiments.germs.settings import read_settings

HEADER = '[experiment]\nname = "germs_bad"\npaper = "GERMS"\nrunner = "fig7"\n[run]\nseeds = 2\n'


@pytest.mark.parametrize("table, line, message", [
    ("hparams", "temperature = 0.0", "[hparams]: temperature = 0 must lie in (0, inf)"),
    ("hparams", "temperature = -1.0", "[hparams]: temperature = -1 must lie in (0, inf)"),
    ("hparams", "gamma = 1.0", "[hparams]: gamma = 1 must lie in [0, 1)"),
    ("hparams", "gamma = -0.5", "[hparams]: gamma = -0.5 must lie in [0, 1)"),
    ("hparams", "lr_decay_every = 0.0", "[hparams]: lr_decay_every = 0 must lie in (0, inf)"),
    ("hparams", "lr = nan", "[hparams]: lr = nan must lie in (0, inf)"),
    ("hparams", "momentum = 1.0", "[hparams]: momentum = 1 must lie in [0, 1)"),
    ("hparams", "epsilon_min = 1.5", "[hparams]: epsilon_min = 1.5 must lie in [0, 1]"),
    ("dql", "batch_size = 0", "[dql]: batch_size = 0 must be at least 1"),
    ("dql", "game_length = 0", "[dql]: game_length = 0 must be at least 1"),
    ("dql", "hidden = 0", "[dql]: hidden = 0 must be at least 1"),
    ("dql", "num_chunks = 0", "[dql]: num_chunks = 0 must be at least 1"),
])
def test_impossible_values_name_file_table_and_key(tmp_path, table, line, message):
    path = tmp_path / "germs_bad.toml"
    path.write_text(HEADER + f"[{table}]\n{line}\n[data]\nbeliefs = '{tmp_path / 'absent'}'\nsynthetic = false\n")
    with pytest.raises(ConfigError, match=re.escape(f"{path}: {message}")) as err:
        cfg = load_config(path)
        accuracy_curves(read_settings(cfg), RunContext(cfg["run"], tmp_path, "germs_bad",
                                                       experiment=Experiment.of(cfg)))   # raised before any data is read
    assert "\n" not in str(err.value)


def test_the_shipped_settings_pass():
    for hparams in (dql.HParams(), dql.public_code_hparams(), dql.HParams(gamma=0.0, lr_decay=1.0)):
        assert dql.check_hparams(hparams) is hparams
