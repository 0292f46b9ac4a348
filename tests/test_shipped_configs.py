"""Every shipped config passes its runner's settings checks (a table the runner does not read is an error)."""

from pathlib import Path

import pytest

from aodjax.config import load_config
from experiments.history import settings as history_settings
from experiments.tam import ceilings as tam_ceilings
from experiments.tam import settings as tam_settings

ROOT = Path(__file__).resolve().parents[1] / "experiments"
# GERMS configs are read into the runner's dataclasses by tests/test_germs_dql_config.py.
CONFIGS = [p for p in sorted((ROOT / "configs").glob("*.toml")) + sorted((ROOT / "tuning").glob("*.toml"))
           if not p.name.startswith("germs_")]


@pytest.mark.parametrize("path", CONFIGS, ids=lambda p: p.name)
def test_shipped_config_reads(path):
    cfg = load_config(path)
    paper, runner = cfg["experiment"]["paper"], cfg["experiment"]["runner"]
    if paper == "TAM":
        settings = (tam_ceilings.read_ceiling_settings if runner == "ceilings" else tam_settings.read_settings)(cfg)
    elif paper == "history":
        settings = history_settings.read_settings(cfg)
    else:
        raise AssertionError(f"{path.name}: paper {paper!r} has no settings reader here")
    assert settings is not None
