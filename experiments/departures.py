"""Settings of an experiment config that depart from the paper's protocol, and their labels.

PAPER_PROTOCOL holds, per paper, the value the paper (or docs/decisions.md, where the paper is silent
and the code takes a reading of it) gives each setting a config can change, as "table.key". A config's
effective value is its own, else the default of the settings class of that table (SETTINGS_CLASSES).
Each setting that differs must be named in the config's `[departures]` table with a label saying what
it is and why ("not in the paper: ..."); report titles print these labels, and
tests/test_departures.py fails on an unlabelled departure, or on a label of a setting that does not
depart.
"""

from __future__ import annotations

import dataclasses

from aodjax.agents import dql, dqn, history
from experiments.tam.settings import DataSettings as TamDataSettings

PAPER_PROTOCOL = {
    "TAM": {   # Table 2, Algorithm 1, Sec. 3.1; docs/decisions.md D3
        "data.state_space": "rgb+box", "data.normalisation": "none", "data.train_episode_steps": 0,
        "data.allow_overlap": False,
        "agent.hidden": 64, "agent.batch_size": 64, "agent.memory_size": 2000, "agent.random_steps": 200,
        "agent.learning_starts": 2000, "agent.target_sync": 2000, "agent.test_policy": "argmax",
        "agent.test_network": "target", "hparams.lr": 0.001, "hparams.gamma": 0.9,
    },
    "history": {   # Sec. III-IV; docs/decisions.md D4
        "agent.history_len": 3, "agent.episode_len": 5, "agent.eval_len": 16, "agent.test_policy": "argmax",
        "hparams.entropy_coef": 0.0, "hparams.final_lr_fraction": 1.0, "hparams.standardise_advantage": False,
    },
    "GERMS": {   # Sec. 3; docs/decisions.md D5
        "dql.variant": "paper", "dql.batch_size": 128, "dql.game_length": 5, "dql.iterations": 3500,
        "dql.range_rule": "clamp", "dql.reward": "paper", "dql.batch_gradient": "sum",
        "dql.fusion": "every_move", "dql.observation": "belief", "dql.revisits": "allowed",
        "dql.hidden": 512, "hparams.lr": 0.01, "hparams.lr_decay": 0.1, "hparams.lr_decay_every": 1000.0,
        "hparams.gamma": 0.9, "hparams.temperature": 1.0,
    },
}

SETTINGS_CLASSES = {
    "TAM": {"data": TamDataSettings, "agent": dqn.Config, "hparams": dqn.HParams},
    "history": {"agent": history.Config, "hparams": history.HParams},
    "GERMS": {"dql": dql.Config, "hparams": dql.HParams},
}


def _default(paper: str, table: str, key: str):
    cls = SETTINGS_CLASSES[paper].get(table)
    fields = {f.name: f for f in dataclasses.fields(cls)} if cls else {}
    if key not in fields or fields[key].default is dataclasses.MISSING:
        return dataclasses.MISSING
    return fields[key].default


def effective_value(cfg: dict, paper: str, setting: str):
    """The value a run of `cfg` uses for "table.key": the config's, else its settings class's default."""
    table, key = setting.split(".", 1)
    section = cfg.get(table, {})
    return section[key] if key in section else _default(paper, table, key)


def _same(value, paper_value) -> bool:
    if isinstance(paper_value, bool) or isinstance(value, bool):
        return value is paper_value or value == paper_value
    if isinstance(paper_value, (int, float)) and isinstance(value, (int, float)):
        return float(value) == float(paper_value)
    return value == paper_value


def departures(cfg: dict) -> dict[str, tuple]:
    """{"table.key": (value, paper's value)} of every setting of `cfg` that differs from PAPER_PROTOCOL."""
    paper = cfg["experiment"]["paper"]
    found = {}
    for setting, paper_value in PAPER_PROTOCOL[paper].items():
        value = effective_value(cfg, paper, setting)
        if not _same(value, paper_value):
            found[setting] = (value, paper_value)
    return found


def check(cfg: dict) -> list[str]:
    """Problems with a config's `[departures]` labels: an unlabelled departure, or a label without one."""
    labels = cfg.get("departures", {})
    found = departures(cfg)
    path = cfg.get("_path", cfg["experiment"]["name"])
    problems = [f"{path}: {s} = {v!r} differs from the paper's {p!r} without a [departures] label"
                for s, (v, p) in found.items() if s not in labels]
    problems += [f"{path}: [departures] {s} labels a setting that does not depart from the paper"
                 for s in labels if s not in found]
    return problems


def title_suffix(labels: dict | None) -> str:
    """A table title's list of the settings that differ from the paper (a results file's `departures`;
    None, a file written before departures were recorded: nothing said)."""
    if labels is None:
        return ""
    if not labels:
        return " (the paper's protocol)"
    return " (not in the paper: " + "; ".join(labels[s] for s in sorted(labels)) + ")"
