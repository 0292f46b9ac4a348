"""Experiment configs: plain TOML files in experiments/configs/, checked key by key.

A config names its experiment and paper in an `[experiment]` table; every other table belongs to the
experiment's runner, which turns it into its agent's frozen `Config` / `HParams` with
`dataclass_from_table`, so an unknown key or a value of the wrong kind is an error that names the file,
the table and the key.
"""

from __future__ import annotations

import dataclasses
import math
import tomllib
import types
import typing
from pathlib import Path
from typing import NamedTuple

from aodjax.textfile import read_text

PAPERS = ("TAM", "history", "GERMS")
EXPERIMENT_KEYS = {"name", "paper", "reproduces", "runner", "description"}


class ConfigError(ValueError):
    """A config file that cannot be run; the message is one line naming file, table and key."""


class Interval(NamedTuple):
    """The values a hyperparameter may take: low..high, each end open or closed."""
    low: float
    low_closed: bool
    high: float = math.inf
    high_closed: bool = False

    def __contains__(self, value: float) -> bool:
        return (self.low < value or (self.low_closed and value == self.low)) and \
            (value < self.high or (self.high_closed and value == self.high))

    def __str__(self) -> str:
        return f"{'[' if self.low_closed else '('}{self.low:g}, {self.high:g}{']' if self.high_closed else ')'}"


POSITIVE, NON_NEGATIVE = Interval(0.0, False), Interval(0.0, True)
UNIT, UNIT_OPEN_ABOVE = Interval(0.0, True, 1.0, True), Interval(0.0, True, 1.0, False)


def check_ranges(values, ranges: dict[str, Interval]):
    """ValueError naming the first field of `values` that is not a number in its Interval; returns values.
    A function, not __post_init__: jit and vmap rebuild hyperparameters from tracers, which cannot be compared."""
    for name, interval in ranges.items():
        value = getattr(values, name)
        if isinstance(value, bool) or not isinstance(value, (int, float)) and not hasattr(value, "__float__"):
            raise ValueError(f"{name} = {value!r} is not a number")
        if float(value) not in interval:
            raise ValueError(f"{name} = {float(value):g} must lie in {interval}")
    return values


@dataclasses.dataclass(frozen=True)
class RunSettings:
    """[run]: the seeds 0..seeds-1 of every sweep, the base of their keys, and the chunks between checkpoints."""
    seeds: int = 10
    base_seed: int = 0
    checkpoint_every: int = 1

    def __post_init__(self):
        for key, least, kind in (("seeds", 1, "positive"), ("base_seed", 0, "non-negative"),
                                 ("checkpoint_every", 1, "positive")):
            if getattr(self, key) < least:
                raise ValueError(f"{key} = {getattr(self, key)!r}, expected a {kind} integer")


def load_config(path: str | Path) -> dict:
    """Read and check the common part of an experiment config; returns the whole table tree.

    The dict gains `"_path"` (the file), so runners can name it in their own errors; its "run" is the
    checked RunSettings."""
    path = Path(path)
    if not path.is_file():
        raise ConfigError(f"{path}: no such config file")
    try:
        cfg = tomllib.loads(read_text(path))
    except tomllib.TOMLDecodeError as e:
        raise ConfigError(f"{path}: not valid TOML ({e})") from None
    experiment = cfg.get("experiment")
    if not isinstance(experiment, dict):
        raise ConfigError(f"{path}: missing [experiment] table (name, paper, runner)")
    check_keys(experiment, EXPERIMENT_KEYS, f"{path}: [experiment]")
    for key in ("name", "paper", "runner"):
        if not isinstance(experiment.get(key), str) or not experiment[key]:
            raise ConfigError(f"{path}: [experiment] {key} must be a non-empty string")
    if experiment["paper"] not in PAPERS:
        raise ConfigError(f"{path}: [experiment] paper = {experiment['paper']!r}, expected one of {PAPERS}")
    cfg["run"] = dataclass_from_table(RunSettings, cfg.get("run"), f"{path}: [run]")
    cfg["_path"] = str(path)
    return cfg


def check_keys(table: dict, allowed: set[str] | typing.Iterable[str], where: str) -> None:
    unknown = sorted(set(table) - set(allowed))
    if unknown:
        raise ConfigError(f"{where}: unknown key '{unknown[0]}' (known: {', '.join(sorted(allowed))})")


def dataclass_from_table(cls, table: dict | None, where: str):
    """Build a (frozen) dataclass from a TOML table: unknown keys and wrongly typed values are errors.

    Dataclass defaults fill what the table leaves out; the dataclass's own __post_init__ checks the
    values that are impossible (and its ValueError becomes a ConfigError naming `where`)."""
    table = dict(table or {})
    fields = {f.name: f for f in dataclasses.fields(cls) if f.init}
    check_keys(table, fields, where)
    hints = typing.get_type_hints(cls)
    for key, value in table.items():
        expected = hints.get(key)
        if not _matches(value, expected):
            raise ConfigError(f"{where}: {key} = {value!r} is not a {_type_name(expected)}")
        if isinstance(value, list):
            table[key] = tuple(value)
    try:
        return cls(**table)
    except (TypeError, ValueError) as e:
        raise ConfigError(f"{where}: {e}") from None


def _matches(value, expected) -> bool:
    if expected is None or expected is typing.Any:
        return True
    origin = typing.get_origin(expected)
    if origin in (typing.Union, types.UnionType):
        return any(_matches(value, arg) for arg in typing.get_args(expected))
    if origin is typing.Literal:
        return value in typing.get_args(expected)
    if origin in (tuple, list):
        args = [a for a in typing.get_args(expected) if a is not Ellipsis]
        return isinstance(value, (list, tuple)) and all(_matches(v, args[0]) for v in value) if args else \
            isinstance(value, (list, tuple))
    if expected is float:
        return isinstance(value, (int, float)) and not isinstance(value, bool)
    if expected is int:
        return isinstance(value, int) and not isinstance(value, bool)
    if expected is type(None):
        return value is None
    if isinstance(expected, type):
        return isinstance(value, expected)
    return True


def _type_name(expected) -> str:
    if typing.get_origin(expected) is typing.Literal:
        return "one of " + ", ".join(repr(a) for a in typing.get_args(expected))
    return getattr(expected, "__name__", str(expected))
