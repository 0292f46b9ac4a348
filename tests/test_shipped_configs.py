"""Every shipped config passes its runner's settings checks (a table the runner does not read is an error)."""

from pathlib import Path

import pytest

from aodjax.config import load_config
from experiments.run import check_config

ROOT = Path(__file__).resolve().parents[1] / "experiments"
CONFIGS = [path for folder in ("configs", "studies", "tuning") for path in sorted((ROOT / folder).glob("*.toml"))]


@pytest.mark.parametrize("path", CONFIGS, ids=lambda p: p.name)
def test_shipped_config_reads(path):
    assert check_config(load_config(path)) is not None
