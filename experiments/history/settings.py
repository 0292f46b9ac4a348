"""The history experiments' config tables, checked, the official splits and the paper's published numbers.

Config tables (experiments/configs/history_*.toml): [data] (DataSettings), [agent] (history.Config
without `method`), [hparams] (history.HParams), [table] (TableSettings).
"""

from __future__ import annotations

import dataclasses

import numpy as np

from aodjax.agents import history
from aodjax.config import ConfigError, check_keys, dataclass_from_table
from aodjax.defaults import AVD_BUNDLE, HISTORY_SPLITS

SPLITS = HISTORY_SPLITS     # the official splits: each one's test scans
METHODS = ("Random", "Forward") + history.METHODS           # the paper's rows
# and the floor matched to the test rule "argmax_unvisited" (not in the paper)
TABLE_METHODS = METHODS + ("Random_unvisited",)
SUCCESS_SCORE = 0.8      # Sec. IV-C: a detection task succeeds when the classifier's score passes 0.8
TABLE1_MOVES, TABLE2_MOVES = 16, 10
# the policy's mean entropy (nats; log 6 = 1.79 is uniform), Trainer metrics "success" and "entropy".
TRAINING_CURVES = ("training_success", "training_entropy")
TEST_DATA_SETTINGS = ("max_eval_tasks",)    # the [data] settings only testing reads

# Published numbers (real AVD), Table I: SR at T = 16 per test scan, in METHODS order.
PUBLISHED_TABLE1 = {
    "Home_001_1": (0.242, 0.169, 0.323, 0.406, 0.375, 0.384),
    "Home_001_2": (0.259, 0.145, 0.463, 0.695, 0.545, 0.628),
    "Home_008_1": (0.289, 0.239, 0.540, 0.688, 0.666, 0.667),
    "Home_003_1": (0.284, 0.178, 0.379, 0.475, 0.477, 0.489),
    "Home_003_2": (0.267, 0.163, 0.403, 0.446, 0.459, 0.520),
    "Office_001_1": (0.249, 0.174, 0.332, 0.332, 0.339, 0.334),
    "Home_002_1": (0.314, 0.285, 0.563, 0.776, 0.789, 0.728),
    "Home_014_1": (0.331, 0.207, 0.306, 0.417, 0.449, 0.538),
    "Home_014_2": (0.444, 0.267, 0.653, 0.665, 0.613, 0.672),
    "average": (0.298, 0.203, 0.440, 0.544, 0.526, 0.551),
}
# Table II at T = 10: (APL known, score known, APL unknown, score unknown).
PUBLISHED_TABLE2 = {
    "Random": (8.262, 0.9278, 8.333, 0.9302), "Forward": (8.135, 0.9295, 8.531, 0.9306),
    "RM": (6.252, 0.9289, 7.220, 0.9319), "Ours1": (5.847, 0.9322, 6.575, 0.9294),
    "Ours2": (5.826, 0.9300, 6.828, 0.9339), "Ours3": (5.810, 0.9317, 6.828, 0.9350),
}


@dataclasses.dataclass(frozen=True)
class DataSettings:
    bundle: str = str(AVD_BUNDLE)
    pooled_size: tuple[int, ...] = (4, 4)   # the stored ResNet-18 layer2 map, average-pooled to this
    max_eval_tasks: int = 500               # test episodes per split and scene kind (a fixed random subset)

    def __post_init__(self):
        if len(self.pooled_size) != 2 or min(self.pooled_size) < 4:
            raise ValueError(f"pooled_size must be two sizes >= 4 (two 2x2 pools), not {self.pooled_size}")
        if self.max_eval_tasks < 1:
            raise ValueError("max_eval_tasks must be positive")


def validation_scans(scan_names, split: int, count: int, seed: int = 0) -> tuple[str, ...]:
    """`count` scans drawn (seeded) from split `split`'s training scans among `scan_names` (a bundle's):
    the held-out validation scans settings are chosen on, never a test scan of the split (D4.6)."""
    training = sorted(scan for scan in scan_names if scan not in SPLITS[split])
    rng = np.random.default_rng([seed, split])
    return tuple(sorted(rng.choice(training, size=count, replace=False).tolist()))


@dataclasses.dataclass(frozen=True)
class TuneSettings:
    """[tune] of history_tune.toml: entropy_coef values tried, the methods trained on each, the number of
    validation scans held out of each split's training scans and the seed of their draw."""
    entropy_coefs: tuple[float, ...] = (0.0, 0.03, 0.1)
    methods: tuple[str, ...] = ("RM", "Ours3")
    validation_count: int = 2
    validation_seed: int = 0

    def __post_init__(self):
        if not self.entropy_coefs or min(self.entropy_coefs) < 0:
            raise ValueError(f"entropy_coefs must be non-negative values, not {self.entropy_coefs}")
        if not set(self.methods) <= set(history.METHODS):
            raise ValueError(f"methods must be among {', '.join(history.METHODS)}, not {self.methods}")
        if not 1 <= self.validation_count <= 5:
            raise ValueError(f"validation_count must lie in 1..5, not {self.validation_count}")


@dataclasses.dataclass(frozen=True)
class TableSettings:
    splits: tuple[int, ...] = (1, 2, 3)
    methods: tuple[str, ...] = METHODS

    def __post_init__(self):
        if not set(self.splits) <= set(SPLITS):
            raise ValueError(f"splits must be among {sorted(SPLITS)}, not {self.splits}")
        if not set(self.methods) <= set(TABLE_METHODS):
            raise ValueError(f"methods must be among {', '.join(TABLE_METHODS)}, not {self.methods}")


@dataclasses.dataclass(frozen=True)
class Settings:
    data: DataSettings
    agent: dict            # history.Config fields except method
    hparams: history.HParams
    table: TableSettings
    tune: TuneSettings     # [tune]: read by the tune runner only


def read_settings(cfg: dict) -> Settings:
    where = cfg.get("_path", "config")
    check_keys(cfg, {"experiment", "run", "data", "agent", "hparams", "table", "tune", "departures", "_path"},
               where)
    agent = dict(cfg.get("agent", {}))
    if "method" in agent:
        raise ConfigError(f"{where}: [agent] method is set per row of the table ([table] methods)")
    if "eval_len" in agent:
        raise ConfigError(f"{where}: [agent] eval_len is fixed by the tables (T = {TABLE1_MOVES} test moves; "
                          f"Table II reads the first {TABLE2_MOVES})")
    dataclass_from_table(history.Config, agent, f"{where}: [agent]")           # checks keys and types
    if "task_set" in cfg.get("hparams", {}):
        raise ConfigError(f"{where}: [hparams] task_set is set per split of the table ([table] splits)")
    return Settings(dataclass_from_table(DataSettings, cfg.get("data"), f"{where}: [data]"),
                    {k: tuple(v) if isinstance(v, list) else v for k, v in agent.items()},
                    dataclass_from_table(history.HParams, cfg.get("hparams"), f"{where}: [hparams]"),
                    dataclass_from_table(TableSettings, cfg.get("table"), f"{where}: [table]"),
                    dataclass_from_table(TuneSettings, cfg.get("tune"), f"{where}: [tune]"))

