"""The GERMS experiments' config tables and the paper's published numbers.

Config tables (experiments/configs/germs_*.toml): [data] (DataSettings), [dql] (aodjax.agents.dql.Config),
[hparams] (dql.HParams), [table2] (Table2Settings).
"""

from __future__ import annotations

import dataclasses

from aodjax.agents import dql
from aodjax.defaults import GERMS_BELIEFS, SYNTHETIC_GERMS
from aodjax.config import ConfigError, check_keys, dataclass_from_table

METHODS = ("DQL", "Random", "Sequential", "Random-new")
# Random-new: uniform over the rotations that reach a frame not fused yet: Random on DQL's action set when
# [dql] revisits = "masked" (beyond the paper, which compares with Random and Sequential only).
RANDOM_NEW = ("Random-new = uniformly random over the rotations that reach a frame not fused yet (any rotation "
              "when none does): Random on DQL's action set under `revisits = \"masked\"`; not in the paper")
# results metric -> key of dql's Trainer.chunk metrics (one value per chunk)
TRAINING_METRICS = {"train_loss": "loss", "train_accuracy": "train_accuracy"}
# The paper's Table 2 (real GERMS; rows assigned to the arms by the paper's own text): steps to reach each accuracy, None = not within 30.
PAPER_TABLE2 = {
    ("right", "Sequential"): (18, 30, None, None, None), ("right", "Random"): (2, 4, 6, 10, None),
    ("right", "DQL"): (1, 2, 2, 3, 10),
    ("left", "Sequential"): (15, 24, None, None, None), ("left", "Random"): (3, 10, 18, None, None),
    ("left", "DQL"): (1, 3, 3, 7, None),
}
PAPER_THRESHOLDS = (0.48, 0.53, 0.55, 0.58, 0.62)


@dataclasses.dataclass(frozen=True)
class DataSettings:
    beliefs: str = str(GERMS_BELIEFS)   # folder of {split}-{arm}.pickle
    # true: render + precompute the synthetic beliefs into `beliefs` unless built there already; a folder
    # holding belief files no synthetic build wrote (the real GERMS ones) is an error, never overwritten
    synthetic: bool = True
    frames: str = str(SYNTHETIC_GERMS)  # where the synthetic frames go
    arms: tuple[str, ...] = ("left", "right")


@dataclasses.dataclass(frozen=True)
class Table2Settings:
    thresholds: tuple[float, ...] = PAPER_THRESHOLDS
    fractions: tuple[float, ...] = (0.8, 0.9, 0.95, 0.99)  # of each arm's best mean accuracy


@dataclasses.dataclass(frozen=True)
class GermsSettings:
    """A GERMS config's tables, read once (read_settings) and handed to its runner."""
    data: DataSettings
    dql: dql.Config
    hparams: dql.HParams
    table2: Table2Settings


def read_settings(cfg: dict) -> GermsSettings:
    """The config's tables, checked (an unknown table, key or impossible value names the file and key)."""
    path = cfg.get("_path", "config")
    check_keys(cfg, {"experiment", "run", "data", "dql", "hparams", "table2", "departures", "_path"}, path)
    data = dataclass_from_table(DataSettings, cfg.get("data"), f"{path}: [data]")
    config = dataclass_from_table(dql.Config, cfg.get("dql"), f"{path}: [dql]")
    hparams = dataclass_from_table(dql.HParams, cfg.get("hparams"), f"{path}: [hparams]")
    try:
        dql.check_hparams(hparams)
    except ValueError as e:
        raise ConfigError(f"{path}: [hparams]: {e}") from None
    return GermsSettings(data, config, hparams, dataclass_from_table(Table2Settings, cfg.get("table2"),
                                                                     f"{path}: [table2]"))
