"""The TAM experiments' test episodes, for `aodjax episodes` (experiments/episodes.py): the methods tables'
runs (the final state of their one sweep is what their results test) and their floors."""

from __future__ import annotations

import jax
import numpy as np

import aodjax.sweep
from aodjax.agents import dqn, dqn_data
from experiments.context import NoTrainedState, RunContext
from experiments.episode_plots import AvdRollouts, avd_rollouts
from experiments.tam.cache import read_trained_state, trained_state_file
from experiments.tam.common import floor_tests, load_data
from experiments.tam.settings import TamSettings, method_hparams

RUNNERS = ("table3", "readings")     # the runners whose results test the final state of one sweep
HEADLINE = "TAM"


def methods(s: TamSettings) -> tuple[str, ...]:
    return (*s.sweep.methods, *s.sweep.floors)


def rollouts(s: TamSettings, run: RunContext, methods: list[str], seed_index: int) -> dict[str, AvdRollouts]:
    """Every test task's episode of each method (a trained method or a floor of the config) for the run's
    seed_index-th seed: the rollouts its results score, with the same keys."""
    data, agent, varied, shared = s.data, s.agent, s.sweep, s.shared
    bundle, tam_data, _ = load_data(data)
    trained = [m for m in methods if m not in varied.floors]
    every = test_episodes(s, run, tam_data, bundle) if trained else None
    out = {}
    for method in methods:
        if method in varied.floors:
            def test(act, key, env, tam_data):
                return dqn_data.test_episodes(act, key, tam_data, agent.env, agent.budgets, env)

            episodes = jax.tree.map(lambda x: np.asarray(x)[seed_index],
                                    floor_tests(method, test, tam_data, shared, run))
        else:
            index = varied.methods.index(method) * len(run.seeds) + seed_index    # runs: setting-major
            episodes = jax.tree.map(lambda x: x[index, 0], every)
        out[method] = avd_rollouts(bundle, episodes, tam_data.env, tam_data.test_view, tam_data.test_target,
                                   method=method, config=run.experiment.name, seed=run.seeds[seed_index],
                                   test_rule=method if method in varied.floors else agent.test_policy,
                                   optimal=tam_data.test_optimal)
    return out


def test_episodes(s: TamSettings, run: RunContext, tam_data, bundle):
    """The test episodes of the methods sweep's final state (leaves [R, 1, ...]): its finished checkpoint
    tested again (RunContext.test_episodes), else the trained state the cache of trained sweeps keeps for this
    training (experiments.tam.cache; the argmax and variant tables read theirs there)."""
    settings = [method_hparams(m, s.shared) for m in s.sweep.methods]
    trainer = dqn.make_train(s.agent)
    if run.checkpoint_dir is not None:
        return run.test_episodes(trainer, tam_data, settings, "methods", "methods").evaluations
    cached = trained_state_file(run, s.agent, settings, s.data, bundle, s.agent.num_chunks)
    if not cached.is_file():
        raise NoTrainedState(f"nor a trained state in {run.out_dir / 'cache'}")
    return aodjax.sweep.evaluate_sweep(trainer, tam_data, settings, run.seeds, read_trained_state(cached)[0],
                                       function=trainer.episodes)
