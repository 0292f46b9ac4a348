"""Environments by name: `env, params = aodjax.make("AVD-TAM-v0", split="train")`, `aodjax.registered()`.

    AVD-TAM-v0      TAM's active object detection (Liu et al. 2023): Eq. 8-10 reward, GMES end states, tasks =
                    the labelled (view, target) pairs with an end state in the split's scans
    AVD-History-v0  the history-based AOD network's task (Ye et al.): reward = the detector score of the
                    view reached, success above success_score, impossible moves replaced, a revisit ends
                    the episode; tasks = labelled targets at or below success_score in a view, in a scan
                    where some view scores above it
    GERMS-v0        active recognition on GERMS (Malmir et al. 2015): one arm's tracks, 10 wrist rotations

make returns a gymnax Environment (aodjax/envs/gymnax_envs.py) and its params (array leaves, for jit and
vmap). The data default to the synthetic data `make precompute` builds (aodjax.defaults: the working
folder's data/bundles/synthetic-avd, data/germs-beliefs/synthetic-germs); `bundle=` / `beliefs=` name others,
and `bundle=` also takes a loaded aodjax.bundle.AVDBundle. split "train" draws the tasks of the training
scans (AVD) or the train split's frames (GERMS), "test" those of the test scans / test split. The
feature normalisation's statistics come from the training scans in both, as the agents' do.
"""

from __future__ import annotations

import inspect
from pathlib import Path
from typing import Callable

import jax.numpy as jnp
import numpy as np

from aodjax.agents.dqn_data import STATE_SPACES, normalise_state
from aodjax.agents.history_data import aod_tasks
from aodjax.bundle import AVDBundle, load_avd_bundle
from aodjax.envs import aod, germs
from aodjax.envs.gymnax_envs import AODEnv, AODParams, GermsEnv
from aodjax.germs_io import read_germs
from aodjax.defaults import AVD_BUNDLE, GERMS_BELIEFS, HISTORY_SPLITS, TAM_TEST_SCANS, TAM_TRAIN_SCANS
from aodjax.graph import BundleError

HISTORY_TEST_SCANS = HISTORY_SPLITS[1]     # the history env's default test scans: the official split 1
SPLITS = ("train", "test")


def _bundle(bundle: str | Path | AVDBundle) -> AVDBundle:
    return bundle if isinstance(bundle, AVDBundle) else load_avd_bundle(bundle)


def _scan_views(bundle: AVDBundle, scans) -> np.ndarray:
    graph = bundle.graph
    unknown = [s for s in scans if s not in graph.scan_names]
    if unknown:
        raise ValueError(f"{bundle.path}: scan {unknown[0]!r} is not in the bundle (it has {', '.join(graph.scan_names)})")
    return np.isin(graph.scan_of_view, [graph.scan_names.index(s) for s in scans])


def _avd_env(bundle: AVDBundle, config: aod.EnvConfig, name: str, split: str, train_scans, train_tasks,
             test_tasks, state_space: str, normalisation: str, observation: str, **env_values
             ) -> tuple[AODEnv, AODParams]:
    """AODEnv and AODParams over the tasks of `split`; features of `state_space` normalised with the
    statistics of the training scans' views and training tasks' boxes (aodjax.agents.dqn_data.normalise_state)."""
    if split not in SPLITS:
        raise ValueError(f"split must be one of {', '.join(SPLITS)}, not {split!r}")
    if state_space not in STATE_SPACES:
        raise ValueError(f"state_space must be one of {', '.join(STATE_SPACES)}, not {state_space!r}")
    tasks = train_tasks if split == "train" else test_tasks
    if tasks[0].size == 0:
        raise ValueError(f"{bundle.path}: no {split} task in the {name} split of this bundle")
    env_params = aod.make_env_params(bundle.graph, bundle.scores, tasks=tasks, **env_values)
    features = np.concatenate([np.asarray(bundle.features[m], np.float32) for m in STATE_SPACES[state_space]], -1)
    train_views = np.flatnonzero(_scan_views(bundle, train_scans))
    train_boxes = np.asarray(env_params.box)[train_tasks[0], train_tasks[1]]
    features, box_shift, box_scale = normalise_state(features, train_views, train_boxes, normalisation)
    params = AODParams(env=env_params, features=jnp.asarray(features, jnp.float32),
                       box_shift=jnp.asarray(box_shift), box_scale=jnp.asarray(box_scale))
    return AODEnv(config, params, observation, name), params


def avd_tam(*, bundle: str | Path | AVDBundle = AVD_BUNDLE, split: str = "train",
            train_scans=TAM_TRAIN_SCANS, test_scans=TAM_TEST_SCANS, state_space: str = "rgb+box",
            normalisation: str = "balanced", oda: float = 1.0, history_len: int = 0, max_steps: int = 100,
            observation: str = "vector") -> tuple[AODEnv, AODParams]:
    bundle = _bundle(bundle)
    all_tasks = aod.make_env_params(bundle.graph, bundle.scores, tasks="gmes")
    views, targets = np.asarray(all_tasks.task_view), np.asarray(all_tasks.task_target)

    def pick(scans):
        keep = _scan_views(bundle, scans)[views]
        return views[keep], targets[keep]

    config = aod.EnvConfig(reward="tam", history_len=history_len, max_visited=1)
    return _avd_env(bundle, config, "AVD-TAM-v0", split, train_scans, pick(train_scans), pick(test_scans), state_space,
                    normalisation, observation, max_steps=max_steps, oda=oda)


def avd_history(*, bundle: str | Path | AVDBundle = AVD_BUNDLE, split: str = "train", train_scans=None,
                test_scans=HISTORY_TEST_SCANS, state_space: str = "rgb+box", normalisation: str = "balanced",
                oda: float = 1.0, history_len: int = 3, max_steps: int = 5, success_score: float = 0.8,
                replace_impossible: bool = True, end_on_revisit: bool = True,
                observation: str = "vector") -> tuple[AODEnv, AODParams]:
    """train_scans None: every scan of the bundle that is not a test scan."""
    bundle = _bundle(bundle)
    _scan_views(bundle, test_scans)
    if train_scans is None:
        train_scans = [s for s in bundle.graph.scan_names if s not in test_scans]
    _scan_views(bundle, train_scans)
    tasks = {s: aod_tasks(bundle.graph, bundle.scores, scans, success_score)
             for s, scans in (("train", train_scans), ("test", test_scans))}
    config = aod.EnvConfig(reward="history", history_len=history_len, max_visited=max_steps + 1,
                           replace_impossible=replace_impossible, end_on_revisit=end_on_revisit)
    return _avd_env(bundle, config, "AVD-History-v0", split, train_scans, tasks["train"], tasks["test"], state_space,
                    normalisation, observation, max_steps=max_steps, oda=oda, success_score=success_score)


def germs_env(*, beliefs: str | Path = GERMS_BELIEFS, arm: str = "right", split: str = "train",
              max_steps: int = 30, reward: str = "paper", range_rule: str = "clamp", fusion: str = "every_move",
              observation: str = "belief") -> tuple[GermsEnv, germs.EnvParams]:
    if not Path(beliefs).is_dir():
        raise BundleError(f"{beliefs}: no GERMS belief files here (run `make precompute`)")
    if arm not in germs.ARMS:
        raise ValueError(f"arm must be one of {', '.join(germs.ARMS)}, not {arm!r}")
    if split not in SPLITS:
        raise ValueError(f"split must be one of {', '.join(SPLITS)}, not {split!r}")
    tracks = read_germs(beliefs, arm, splits=(split,))[split]
    params = germs.make_env_params(tracks, max_steps=max_steps)
    config = germs.EnvConfig(range_rule=range_rule, reward=reward, fusion=fusion, observation=observation)
    return GermsEnv(config, params, "GERMS-v0"), params


REGISTRY: dict[str, Callable] = {"AVD-TAM-v0": avd_tam, "AVD-History-v0": avd_history, "GERMS-v0": germs_env}


def registered() -> tuple[str, ...]:
    return tuple(REGISTRY)


def make(name: str, **options):
    """(env, params) of a registered environment; options are the keyword arguments of its builder."""
    if name not in REGISTRY:
        raise ValueError(f"unknown environment {name!r}; registered: {', '.join(REGISTRY)}")
    builder = REGISTRY[name]
    known = inspect.signature(builder).parameters
    unknown = sorted(set(options) - set(known))
    if unknown:
        raise ValueError(f"{name}: unknown option {unknown[0]!r}; options: {', '.join(known)}")
    return builder(**options)
