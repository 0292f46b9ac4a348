"""One run of an experiment config: its [experiment] table, its [run] settings and what the command adds,
built once by experiments.run.run_config and handed to the runner beside the runner's own settings;
`sweep` is the one way the runners train. Runner: how a paper's package lists its runners."""

from __future__ import annotations

import dataclasses
from pathlib import Path
from typing import Any, Callable, NamedTuple

import jax

from aodjax.config import RunSettings
from aodjax.sweep import SweepResult, run_keys, run_sweep, seeds_of_slice
from experiments.cache_key import read_other_data

CONFIG_DIR = Path(__file__).parent / "configs"     # the main job's configs (make train-all)
# Runs that only deepen one table of the main job (`make studies`; train-all does not run them).
STUDIES_DIR = Path(__file__).parent / "studies"


def is_study(name: str) -> bool:
    return (STUDIES_DIR / f"{name}.toml").is_file()


def on_other_data(doc: dict, docs: dict) -> bool:
    """Did this results file's run read other data than the main job's results of its paper in docs (those
    of the same data folders)? False where nothing tells."""
    return any(read_other_data(doc, other) for name, other in docs.items()
               if not is_study(name) and other.get("paper") == doc.get("paper"))


def study_note(name: str, doc: dict, docs: dict | None = None) -> str:
    """For a results file of a study, the line a report puts under its title: when and on which code it ran,
    that train-all leaves it as committed, and whether it read other data than the main job's results in
    docs; "" for the main job's results."""
    if not is_study(name):
        return ""
    return (f"A study (`make studies`, experiments/studies/{name}.toml): ran on commit "
            f"{doc.get('code_commit') or '(not recorded in this file)'}, written {doc.get('written') or '(not recorded)'}; "
            f"`make train-all` does not regenerate it."
            + (" **It ran on other data than this report's tables** (the data files its fingerprint records are not "
               "theirs): `make studies` makes it again on the current data." if docs and on_other_data(doc, docs) else ""))


class NoTrainedState(Exception):
    """A run whose trained state is not on disk (no finished checkpoint): `aodjax episodes` says where it
    looked and how to make one."""


@dataclasses.dataclass(frozen=True)
class Experiment:
    """A config's [experiment] table."""
    name: str
    paper: str
    runner: str
    reproduces: str = ""
    description: str = ""
    path: str = "config"        # the config file, for errors that name it

    @classmethod
    def of(cls, cfg: dict) -> "Experiment":
        return cls(**cfg["experiment"], path=cfg.get("_path", "config"))


class Runner(NamedTuple):
    """One runner of a paper: `read` checks a loaded config's tables into its settings (a ConfigError names
    the file and key), `run(settings, context)` runs the experiment and returns the results file."""
    read: Callable[[dict], Any]
    run: Callable[[Any, "RunContext"], Path]


@dataclasses.dataclass(frozen=True)
class RunContext:
    settings: RunSettings
    out_dir: Path                           # the results folder
    results_name: str                       # results/<results_name>.json: the experiment, or its seed slice
    slice: tuple[int, int] | None = None    # (i, n): the i-th of n seed blocks (`aodjax sweep --slice`)
    resume: bool = False                    # continue from the checkpoints in checkpoint_dir
    checkpoint_dir: Path | None = None      # None: no checkpoints
    start_checkpoints: Callable[[], None] | None = None   # a fresh run's claim of checkpoint_dir, at its first sweep
    experiment: Experiment | None = None    # None: a sweep run outside a config (tests, benchmarks)
    evaluate_only: bool = False             # `aodjax eval`: every sweep tests its finished checkpoint, none trains
    identity: dict | None = None            # the run's identity (experiments.run.run_identity)

    @property
    def seeds(self) -> list[int]:
        return seeds_of_slice(self.settings.seeds, self.slice)

    def keys(self, offset: int = 0) -> jax.Array:
        """One key per seed of this run: the sweep's run keys (offset 0), or those of base_seed + offset
        for a second, independent draw."""
        return run_keys(self.settings.base_seed + offset, self.seeds)

    def sweep(self, trainer, data, settings: list[Any], part: str, label: str,
              evaluate_every: int | None = None, keep_states: tuple[int, ...] = (),
              test_sets: dict[str, Any] | None = None) -> SweepResult:
        """aodjax.sweep.run_sweep over these seeds, checkpointed in <checkpoint_dir>/<part>, with a progress bar."""
        if self.start_checkpoints is not None:
            self.start_checkpoints()
        return run_sweep(trainer, data, settings, self.seeds, base_seed=self.settings.base_seed,
                         checkpoint_dir=None if self.checkpoint_dir is None else self.checkpoint_dir / part,
                         resume=self.resume, checkpoint_every=self.settings.checkpoint_every,
                         evaluate_every=evaluate_every, on_chunk=_progress(label), keep_states=keep_states,
                         evaluate_only=self.evaluate_only, test_sets=test_sets)

    def test_episodes(self, trainer, data, settings: list[Any], part: str, label: str,
                      test_sets: dict[str, Any] | None = None) -> SweepResult:
        """`aodjax episodes`: the finished sweep of `sweep(trainer, data, settings, part, label)`, restored
        from its checkpoint and tested again as `aodjax eval` does, with Trainer.episodes in evaluate's
        place: SweepResult.evaluations holds the test episodes (leaves [R, 1, ...]) that the sweep's final
        evaluation scored, placed and keyed as it was (SweepResult.final_tests: those of test_sets)."""
        return self.sweep(trainer._replace(evaluate=trainer.episodes), data, settings, part, label,
                          test_sets=test_sets)


def _progress(label: str):
    from tqdm import tqdm
    bar = tqdm(desc=label, unit="chunk", leave=False)

    def on_chunk(done, total):
        bar.total = total
        bar.n = done
        bar.refresh()
        if done == total:
            bar.close()
    return on_chunk
