"""The TAM experiments' config tables, checked, and the paper's published numbers.

Config tables (experiments/configs/tam_*.toml): [data] (DataSettings), [agent] (dqn.Config), [hparams]
(dqn.HParams scalars shared by every method: lr, gamma, epsilon, oda, test_oda) and [sweep] (SweepSettings:
the methods, and the ODA values, state spaces or floors the experiment varies; a key the runner does not
use is an error), read into one TamSettings; tam_ceilings adds [classifier], [ceilings] and [tabular]
(CeilingsSettings).
"""

from __future__ import annotations

import dataclasses

from aodjax import ceilings
from aodjax.agents import baselines, dqn, dqn_data
from aodjax.config import ConfigError, check_keys, dataclass_from_table
from aodjax.defaults import AVD_BUNDLE, TAM_TEST_SCANS, TAM_TRAIN_SCANS
from aodjax.gmes import VISIBILITY_RULES

DEFAULT_BUDGET = 100
ODA_READINGS = ("test", "train_and_test")  # Table 5: boxes drawn at the ODA at test only (the paper's words:
# "our model was tested with different ODAs"; one model trained at [hparams] oda), or in training and test


@dataclasses.dataclass(frozen=True)
class DataSettings:
    bundle: str = str(AVD_BUNDLE)
    state_space: str = "rgb+box"
    train_scans: tuple[str, ...] = TAM_TRAIN_SCANS
    test_scans: tuple[str, ...] = TAM_TEST_SCANS
    train_episode_steps: int = 0         # truncation of a training episode; 0 = none (Algorithm 1)
    normalisation: str = "none"          # dqn_data.NORMALISATIONS; "none" is the paper's printed model
    visibility: str = "any_box"          # the GMES visibility rule (aodjax.gmes.VISIBILITY_RULES)
    allow_overlap: bool = False          # true: train_scans and test_scans may share scans (not a test on new scans)

    def __post_init__(self):
        if not self.train_scans or not self.test_scans:
            raise ValueError("train_scans and test_scans must each name at least one scan")
        shared = [scan for scan in self.test_scans if scan in self.train_scans]
        if shared and not self.allow_overlap:
            raise ValueError(f"test scan {shared[0]!r} is also in train_scans: the test would be on a scan trained "
                             f"on; remove it, or set allow_overlap = true to mean it")
        if self.normalisation not in dqn_data.NORMALISATIONS:
            raise ValueError(f"normalisation {self.normalisation!r} is not one of {', '.join(dqn_data.NORMALISATIONS)}")
        if self.train_episode_steps < 0:
            raise ValueError(f"train_episode_steps = {self.train_episode_steps}: 0 (no truncation) or more")
        if self.visibility not in VISIBILITY_RULES:
            raise ValueError(f"visibility {self.visibility!r} is not one of {', '.join(VISIBILITY_RULES)}")
        if self.state_space not in dqn_data.STATE_SPACES:
            raise ValueError(f"state_space {self.state_space!r} is not one of {', '.join(dqn_data.STATE_SPACES)}")


@dataclasses.dataclass(frozen=True)
class SweepSettings:
    methods: tuple[str, ...] = ("TAM",)
    oda: tuple[float, ...] = ()            # Table 5: one setting per (method, ODA, reading)
    oda_readings: tuple[str, ...] = ODA_READINGS   # Table 5: ODA_READINGS
    state_spaces: tuple[str, ...] = ()     # Table 6: one sweep per state space
    floors: tuple[str, ...] = ()           # "Random", "Forward": evaluated, not trained
    evaluate_every: int = 0                # chunks between test evaluations (Fig. 8); 0 = at the end
    keep_states: tuple[int, ...] = ()      # chunk counts whose trained state the cache keeps (runners.py)

    def __post_init__(self):
        if not self.methods:
            raise ValueError("methods is empty")
        for chunks in self.keep_states:
            if chunks < 1:
                raise ValueError(f"keep_states {chunks!r}: a number of chunks, 1 or more")
        for value in self.oda:
            if not 0.0 <= value <= 1.0:
                raise ValueError(f"oda {value!r} is not in [0, 1]")
        for reading in self.oda_readings:
            if reading not in ODA_READINGS:
                raise ValueError(f"oda reading {reading!r} is not one of {', '.join(ODA_READINGS)}")
        for method in self.methods:
            if method not in dqn.METHODS:
                raise ValueError(f"method {method!r} is not one of {', '.join(dqn.METHODS)}")
        for floor in self.floors:
            if floor not in baselines.BASELINES:
                raise ValueError(f"floor {floor!r} is not one of {', '.join(baselines.BASELINES)}")
        for space in self.state_spaces:
            if space not in dqn_data.STATE_SPACES:
                raise ValueError(f"state space {space!r} is not one of {', '.join(dqn_data.STATE_SPACES)}")


# Published numbers (real AVD): (SR Home_001_2, SR Home_005_2, SR average, AS ..., AS ..., AS average)
PUBLISHED = {
    "Table 3": {"DQN": (0.1984, 0.7229, 0.4607, 26.1421, 21.6625, 23.9023),
                "DDQN": (0.3669, 0.8705, 0.6187, 28.5379, 18.2388, 23.3884),
                "D3QN": (0.1294, 0.8223, 0.4759, 28.1935, 19.7875, 23.9905),
                "DQN_dueling": (0.2559, 0.9494, 0.6027, 23.0592, 18.0036, 20.5314),
                "TAM": (0.6020, 0.9849, 0.7935, 24.1997, 17.8532, 21.0265)},
    "Table 5": {0.7: (0.47, 0.69, 0.58, 22.94, 13.88, 18.41), 0.8: (0.54, 0.80, 0.67, 22.80, 13.86, 18.33),
                0.9: (0.61, 0.88, 0.75, 22.81, 13.80, 18.31), 1.0: (0.67, 1.00, 0.84, 22.79, 13.88, 18.34)},
    "Table 6": {"rgb+box": (0.6747, 0.9970, 0.8359, 22.7858, 13.8761, 18.3310),
                "depth+box": (0.4730, 0.9398, 0.7064, 26.4076, 19.5962, 23.0019),
                "rgb+depth+box": (0.5815, 0.8102, 0.6959, 26.5360, 19.4572, 22.9966)},
    "Table 7": {"RTA": (0.58, 0.99, 0.79, 22.77, 13.98, 18.38), "TAM": (0.67, 1.00, 0.84, 22.79, 13.88, 18.34)},
}


RUNNER_SWEEP_KEYS = {   # runner: ([sweep] keys it uses, those that must be given and non-empty)
    "table3": (("methods", "floors", "evaluate_every", "keep_states"), ()), "readings": (("methods", "floors"), ()),
    "table5_oda": (("methods", "oda", "oda_readings"), ("oda",)),
    "table6_state": (("methods", "state_spaces"), ("state_spaces",)),
    "table7_fig8": (("methods", "evaluate_every"), ()), "fig7": (("methods",), ()),
    "ceilings": (("methods", "state_spaces", "floors"), ("state_spaces",))}


@dataclasses.dataclass(frozen=True)
class TamSettings:
    """A TAM config's tables, read once (read_settings) and handed to its runner."""
    data: DataSettings
    agent: dqn.Config
    sweep: SweepSettings
    shared: dqn.HParams          # [hparams]: the scalars every method shares (method_hparams adds the rest)


def read_settings(cfg: dict, extra_tables: tuple[str, ...] = ()) -> TamSettings:
    """The config's tables, checked; [sweep] may hold only the keys its runner uses (RUNNER_SWEEP_KEYS).

    [hparams] holds the scalars every method shares (dqn.SHARED_HPARAMS; test_oda is oda unless given);
    method_hparams adds each method's own fields. extra_tables: the tables a runner reads beside these."""
    path = cfg.get("_path", "config")
    sweep_keys, required = RUNNER_SWEEP_KEYS[cfg["experiment"]["runner"]]
    check_keys(cfg, {"experiment", "run", "data", "agent", "hparams", "sweep", "departures", "_path", *extra_tables},
               path)
    data = dataclass_from_table(DataSettings, cfg.get("data"), f"{path}: [data]")
    check_keys(cfg.get("sweep", {}), sweep_keys, f"{path}: [sweep] ({cfg['experiment']['runner']} runner)")
    sweep = dataclass_from_table(SweepSettings, cfg.get("sweep"), f"{path}: [sweep]")
    for key in required:
        if not cfg.get("sweep", {}).get(key):
            raise ConfigError(f"{path}: [sweep] {key} is missing or empty ({cfg['experiment']['runner']} runner)")
    table = cfg.get("hparams", {})
    check_keys(table, dqn.SHARED_HPARAMS, f"{path}: [hparams]")
    hparams = dataclass_from_table(dqn.HParams, dqn.with_test_oda(table), f"{path}: [hparams]")
    try:
        dqn.check_hparams(hparams)
    except ValueError as e:
        raise ConfigError(f"{path}: [hparams] {e}") from None
    if "num_test_groups" in cfg.get("agent", {}):
        raise ConfigError(f"{path}: [agent] num_test_groups is the number of [data] test_scans; leave it out")
    agent = dataclass_from_table(dqn.Config, cfg.get("agent"), f"{path}: [agent]")
    beyond = [c for c in sweep.keep_states if c > agent.num_chunks]
    if beyond:
        raise ConfigError(f"{path}: [sweep] keep_states {beyond[0]} is beyond [agent] num_chunks = {agent.num_chunks}")
    return TamSettings(data, dataclasses.replace(agent, num_test_groups=len(data.test_scans)), sweep, hparams)


# ------------------------------------------------------------------------- tam_ceilings (runner "ceilings")
# Its rows' method labels, beside the RL methods and the floors.
GMES_WALK = "GMES walk"
CLASSIFIER = "a_max imitation"
TABULAR = "tabular Q"
SHORTEST_PATH = "shortest path, end state known"
BEST_POLICY = {"argmax": "best memoryless policy",            # aodjax.limits.best_policies, by test rule
               "argmax_no_undo": "best policy with one move of memory"}


@dataclasses.dataclass(frozen=True)
class CeilingsTable:
    """[ceilings] of tam_ceilings."""
    validation_scans: tuple[str, ...] = ("Home_004_2", "Home_014_2")   # training scans held out
    rl_state_space: str = "oracle"
    end_rewards: tuple[float, ...] = (1.0,)     # 1.0 = Eq. 8; others are variants, not in the paper

    def __post_init__(self):
        if self.rl_state_space not in dqn_data.STATE_SPACES:
            raise ValueError(f"rl_state_space {self.rl_state_space!r} is not one of {', '.join(dqn_data.STATE_SPACES)}")
        if not self.end_rewards:
            raise ValueError("end_rewards is empty")


@dataclasses.dataclass(frozen=True)
class TabularSettings:
    """[tabular] of tam_ceilings: aodjax.agents.tabular on the training tasks."""
    num_envs: int = 256
    chunk_steps: int = 500
    num_chunks: int = 20
    lr: float = 0.5
    epsilon: float = 0.2


@dataclasses.dataclass(frozen=True)
class CeilingsSettings:
    """tam_ceilings' tables: those of every TAM experiment, [classifier], [ceilings] and [tabular]."""
    tam: TamSettings
    classifier: ceilings.ClassifierConfig
    ceilings: CeilingsTable
    tabular: TabularSettings


def read_ceilings_settings(cfg: dict) -> CeilingsSettings:
    path = cfg.get("_path", "config")
    tam = read_settings(cfg, extra_tables=("classifier", "ceilings", "tabular"))
    classifier = dataclass_from_table(ceilings.ClassifierConfig, cfg.get("classifier"), f"{path}: [classifier]")
    settings = dataclass_from_table(CeilingsTable, cfg.get("ceilings"), f"{path}: [ceilings]")
    tabular = dataclass_from_table(TabularSettings, cfg.get("tabular"), f"{path}: [tabular]")
    outside = [s for s in settings.validation_scans if s not in tam.data.train_scans]
    if outside:
        raise ConfigError(f"{path}: [ceilings] validation scan {outside[0]!r} is not one of [data] train_scans "
                          f"(settings are chosen on training scans only)")
    return CeilingsSettings(tam, classifier, settings, tabular)


def method_hparams(method: str, shared: dqn.HParams, **overrides) -> dqn.HParams:
    """The HParams of one method (dqn.METHODS) with the shared scalars of [hparams], and overrides."""
    return dqn.hparams_for(method, **{**{key: getattr(shared, key) for key in dqn.SHARED_HPARAMS}, **overrides})


def default_budget(budgets) -> int:
    return DEFAULT_BUDGET if DEFAULT_BUDGET in budgets else max(budgets)

