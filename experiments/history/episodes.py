"""The history experiments' test episodes, for `aodjax episodes` (experiments/episodes.py): a split's test
episodes (T = 16) of a learned method, read from the method's finished sweep, or of a floor."""

from __future__ import annotations

import jax
import numpy as np

from aodjax.agents import baselines, history
from experiments.context import NoTrainedState, RunContext
from experiments.episode_plots import AvdRollouts, avd_rollouts
from experiments.history.runners import floor_episodes, load_bundle, scenes_data, split_data
from experiments.history.settings import TABLE1_MOVES, Settings

RUNNERS = ("table1", "table2", "fig3")
HEADLINE = "Ours3"
SCENES = ("unknown", "known")     # the split's test scans, its training scans


def methods(s: Settings) -> tuple[str, ...]:
    return s.table.methods


def rollouts(s: Settings, run: RunContext, methods: list[str], seed_index: int, split: int | None = None,
             scenes: str = "unknown") -> dict[str, AvdRollouts]:
    """Every evaluation task's episode of each method in `split` (default the first of [table] splits) and
    `scenes`, for the run's seed_index-th seed: the rollouts its results score, with the same keys."""
    order = list(s.table.splits)
    split = order[0] if split is None else split
    if split not in order:
        raise ValueError(f"--split {split}: the config's splits are {', '.join(map(str, order))}")
    if scenes not in SCENES:
        raise ValueError(f"--scenes {scenes!r}: one of {', '.join(SCENES)}")
    bundle, maps = load_bundle(s.data)
    splits = {k: split_data(bundle, maps, k, s.data) for k in order}
    data = scenes_data(splits)
    _, test_env = history.env_configs(history.Config(**s.agent))
    tasks = splits[split].tasks[scenes]
    out = {}
    for method in methods:
        if method in baselines.FLOORS:
            episodes = floor_episodes(method, run.keys(), data[scenes].env, test_env, tasks.views, tasks.targets)
            episodes = jax.tree.map(lambda x: np.asarray(x)[seed_index], episodes)
        else:
            every = trained_episodes(s, run, method, data, scenes)
            index = order.index(split) * len(run.seeds) + seed_index          # runs: setting (split)-major
            episodes = jax.tree.map(lambda x: np.asarray(x)[index, :len(tasks.views)], every)
        rule = method if method in baselines.FLOORS else s.agent.get("test_policy", history.Config.test_policy)
        out[method] = avd_rollouts(bundle, episodes, data[scenes].env, tasks.views, tasks.targets, method=method,
                                   config=run.experiment.name, seed=run.seeds[seed_index], test_rule=rule,
                                   optimal=tasks.optimal, paper="history", where=f"split {split}, {scenes} scenes")
    return out


def trained_episodes(s: Settings, run: RunContext, method: str, data: dict, scenes: str):
    """A learned method's test episodes in every split (leaves [R, M, ...]), as runners.run_method tests its
    finished sweep (RunContext.test_episodes): the unknown scenes as the sweep's own evaluation, the known
    ones as its final test on the known scenes' data."""
    if run.checkpoint_dir is None:
        raise NoTrainedState("")
    trainer = history.make_train(history.Config(method=method, **{**s.agent, "eval_len": TABLE1_MOVES}))
    settings = [s.hparams.replace(task_set=i) for i in range(len(s.table.splits))]
    result = run.test_episodes(trainer, data["unknown"], settings, method, f"history {method}",
                               test_sets={"known": data["known"]})
    if scenes == "unknown":
        return jax.tree.map(lambda x: x[:, 0], result.evaluations)
    return result.final_tests["known"]
