"""The GERMS experiments' test plays, for `aodjax episodes` (experiments/episodes.py): DQL's, read from the
arm's finished sweep, and the random floors'."""

from __future__ import annotations

import jax
import numpy as np

from aodjax.agents import dql, germs_baselines
from aodjax.envs import germs
from experiments.context import NoTrainedState, RunContext
from experiments.episode_plots import GermsRollouts, germs_rollouts
from experiments.germs.runners import RANDOM_REVISITS, load_data, random_floor
from experiments.germs.settings import GermsSettings

RUNNERS = ("fig7", "table2")
HEADLINE = "DQL"


def methods(s: GermsSettings) -> tuple[str, ...]:
    return ("DQL", *RANDOM_REVISITS, "Sequential")


def rollouts(s: GermsSettings, run: RunContext, methods: list[str], seed_index: int, arm: str | None = None
             ) -> dict[str, GermsRollouts]:
    """Every test frame's play of each method on `arm` (default the first of [data] arms), for the run's
    seed_index-th seed: the plays its results score, with the same keys (Sequential: one play per track,
    from its first frame, the same for every seed)."""
    arm = s.data.arms[0] if arm is None else arm
    if arm not in s.data.arms:
        raise ValueError(f"--arm {arm!r}: the config's arms are {', '.join(s.data.arms)}")
    train_set, test_set, _ = load_data(s.data, arm, f"{run.experiment.path}: [data]")
    data = dql.GermsData(train=germs.make_env_params(train_set), test=germs.make_env_params(test_set))
    out = {}
    for method in methods:
        if method == "DQL":
            if run.checkpoint_dir is None:
                raise NoTrainedState("")
            result = run.test_episodes(dql.make_train(s.dql), data, [s.hparams], arm, f"GERMS DQL {arm} arm")
            episodes = jax.tree.map(lambda x: x[seed_index, 0], result.evaluations)
        elif method == "Sequential":
            episodes = germs_baselines.sequential_plays(data.test, s.dql.eval_steps)
        else:
            every = random_floor(germs_baselines.random_episodes, method, run, data, s.dql)
            episodes = jax.tree.map(lambda x: np.asarray(x)[seed_index], every)
        starts = (np.arange(test_set.num_tracks), np.zeros(test_set.num_tracks, int)) if method == "Sequential" else None
        out[method] = germs_rollouts(test_set, data.test, episodes, config=run.experiment.name, method=method,
                                     seed=run.seeds[seed_index], arm=arm, starts=starts)
    return out
