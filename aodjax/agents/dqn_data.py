"""TAM's data preparation: the per-view part of a state space (frozen view features, normalised with statistics
of the training scans), the training and test tasks of a bundle, as the TamData the agent (dqn.py) reads."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
from flax import struct

from aodjax.envs import aod
from aodjax.evaluation import Episode, budget_episodes, evaluation_metrics, moves_to_end, no_memory
from aodjax.gmes import difficulty5_end_count, exclusion_counts, graph_gmes
from aodjax.graph import ViewGraph
from aodjax.oracle import optimal_steps


# state space -> the bundle's frozen view features it concatenates; "box" has none (a constant column),
# "oracle" none either: its view part is the move mask, and the target's position in the camera frame
# (oracle_box) takes the box's place (the ceilings' oracle state, aodjax/ceilings.py)
STATE_SPACES = {"box": (), "rgb+box": ("rgb",), "depth+box": ("depth",), "rgb+depth+box": ("rgb", "depth"),
                "oracle": ()}
NO_TRUNCATION = np.iinfo(np.int32).max   # train_episode_steps = 0: episodes end only at the end state


@struct.dataclass
class TamData:
    """Everything the Trainer reads, passed explicitly (never closed over)."""
    env: aod.EnvParams         # the whole graph; task_view/task_target = the training tasks
    features: jax.Array        # float32 [N, D]: the state-space feature of every view (already normalised)
    box_shift: jax.Array       # float32 [4]: the network sees (box - box_shift) * box_scale
    box_scale: jax.Array       # float32 [4]
    test_view: jax.Array       # int32 [M]: start views of the test tasks
    test_target: jax.Array     # int32 [M]
    test_group: jax.Array      # int32 [M]: test scan of each task (0..num_test_groups-1)
    test_optimal: jax.Array    # int32 [M]: shortest number of moves to the end state (oracle)


def test_episodes(act, key: jax.Array, data: TamData, config: aod.EnvConfig, budgets: tuple[int, ...],
                  env: aod.EnvParams | None = None, begin=no_memory) -> Episode:
    """`act` from every test task of data (on env, default data.env) for the largest budget: the episodes
    test_metrics scores, leaves [M, ...]."""
    return budget_episodes(act, key, data.env if env is None else env, config, data.test_view, data.test_target,
                           max(budgets), begin)


def episode_metrics(episodes: Episode, data: TamData, budgets: tuple[int, ...], num_groups: int) -> dict:
    """SR, AS, SPL per test group and budget, optimal AS per group, of test_episodes' episodes
    (aodjax.evaluation.moves_to_end, evaluation_metrics)."""
    steps = moves_to_end(episodes, max(budgets))
    return evaluation_metrics(steps, data.test_optimal, data.test_group, num_groups, budgets)


def test_metrics(act, key: jax.Array, data: TamData, config: aod.EnvConfig, budgets: tuple[int, ...],
                 num_groups: int, env: aod.EnvParams | None = None, begin=no_memory) -> dict:
    """`act` from every test task of data, scored (test_episodes, episode_metrics)."""
    return episode_metrics(test_episodes(act, key, data, config, budgets, env, begin), data, budgets, num_groups)


# How the two input groups, the frozen feature [D] and the box [4], are scaled before concat (Fig. 2):
# - "none": as they are (the paper's printed model: concat(CNN feature, box));
# - "per_dimension": each feature dimension standardised, the box as it is (in [0, 1]);
# - "balanced": each feature dimension and each box coordinate standardised, then each group divided by
#   the square root of its size, so both groups carry the same total variance (1), where otherwise the D
#   feature dimensions outweigh the 4 box numbers in the hidden layer's input.
# All statistics come from the training scans' views and tasks only.
NORMALISATIONS = ("none", "per_dimension", "balanced")


def normalise_state(features: np.ndarray, train_views: np.ndarray, train_boxes: np.ndarray, normalisation: str
                    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(features [N, D], box_shift [4], box_scale [4]) for `normalisation` (NORMALISATIONS), statistics
    over features[train_views] and train_boxes [T, 4] (the boxes of the training tasks' start views)."""
    if normalisation not in NORMALISATIONS:
        raise ValueError(f"normalisation {normalisation!r}, expected one of {', '.join(NORMALISATIONS)}")
    box_shift, box_scale = np.zeros(4, np.float32), np.ones(4, np.float32)
    if normalisation == "none":
        return features, box_shift, box_scale
    seen = features[train_views]
    features = (features - seen.mean(0)) / np.maximum(seen.std(0), 1e-6)
    if normalisation == "balanced":
        features = features / np.sqrt(features.shape[1])
        box_shift = train_boxes.mean(0)
        box_scale = 1.0 / (np.maximum(train_boxes.std(0), 1e-6) * np.sqrt(4))
    return features.astype(np.float32), box_shift.astype(np.float32), box_scale.astype(np.float32)


def oracle_box(target_position: np.ndarray) -> np.ndarray:
    """float32 [N, K, 4]: (X, Y, Z) metres of the target in the camera frame and its distance
    sqrt(X^2 + Y^2 + Z^2), all zeros where it has no position (precompute's target_position.npy, mm): the
    oracle state's per-(view, target) part. (Not a has-position flag: it is 1 at every training task's
    start, so "balanced" would standardise it by a zero spread and blow up the 0 of a view without the target.)"""
    position = np.asarray(target_position, np.float32) / 1000.0
    return np.concatenate([position, np.linalg.norm(position, axis=-1, keepdims=True)], -1)


def state_features(graph: ViewGraph, features: dict[str, np.ndarray], state_space: str) -> np.ndarray:
    """float32 [N, D]: the per-view part of a state space (STATE_SPACES)."""
    if state_space == "oracle":
        return (np.asarray(graph.next) >= 0).astype(np.float32)                     # the move mask
    if not STATE_SPACES[state_space]:
        return np.zeros((graph.num_views, 1), np.float32)
    return np.concatenate([np.asarray(features[name], np.float32) for name in STATE_SPACES[state_space]], -1)


def make_data(graph: ViewGraph, features: dict[str, np.ndarray], state_space: str, train_scans, test_scans,
              scores: np.ndarray | None = None, train_episode_steps: int = 100,
              normalisation: str = "balanced", target_position: np.ndarray | None = None,
              visibility: str = "any_box") -> tuple[TamData, dict]:
    """TamData for the TAM split: training tasks = every (start view, target) of train_scans with a GMES end
    state, test tasks the same on test_scans (test_group = index in test_scans), optimal moves by BFS.

    features: {"rgb": [N, D], "depth": [N, D]} (the bundle's frozen features); state_space one of
    STATE_SPACES ("oracle" needs target_position [N, K, 3], the bundle's); normalisation one of NORMALISATIONS
    (statistics from the training scans only). The oracle state is exact: use it with ODA 1 only (the ODA
    noise draws a wrong box, not a wrong position). train_episode_steps: truncation of a training episode,
    0 = none (Algorithm 1 runs to the end state); visibility: the GMES visibility rule
    (aodjax.gmes.VISIBILITY_RULES).
    Returns the data and a summary (task counts, GMES exclusions, end states seen only at difficulty 5)."""
    if state_space not in STATE_SPACES:
        raise ValueError(f"state_space {state_space!r}, expected one of {', '.join(STATE_SPACES)}")
    unknown = sorted((set(train_scans) | set(test_scans)) - set(graph.scan_names))
    if unknown:
        raise ValueError(f"scan {unknown[0]!r} is not in the bundle (it has {', '.join(graph.scan_names)})")
    if state_space == "oracle" and target_position is None:
        raise ValueError("state_space 'oracle' needs the bundle's target positions (target_position)")
    if train_episode_steps < 0:
        raise ValueError(f"train_episode_steps = {train_episode_steps}: 0 (no truncation) or more")
    state = state_features(graph, features, state_space)
    gmes_result = graph_gmes(graph, visibility=visibility)
    env = aod.make_env_params(graph, scores, tasks="gmes", max_steps=train_episode_steps or NO_TRUNCATION,
                              visibility=visibility, gmes=gmes_result)
    if state_space == "oracle":
        env = env.replace(box=jnp.asarray(oracle_box(target_position)))
    views, targets = np.asarray(env.task_view), np.asarray(env.task_target)
    scan_of_task = np.asarray(graph.scan_of_view)[views]
    scan_index = {name: i for i, name in enumerate(graph.scan_names)}
    train = np.isin(scan_of_task, [scan_index[s] for s in train_scans])
    test_group = np.full(views.shape, -1)
    for g, scan in enumerate(test_scans):
        test_group[scan_of_task == scan_index[scan]] = g
    test = test_group >= 0
    if not train.any() or not test.any():
        raise ValueError(f"no {'training' if not train.any() else 'test'} task with a GMES end state")
    train_views = np.nonzero(np.isin(np.asarray(graph.scan_of_view), [scan_index[s] for s in train_scans]))[0]
    train_boxes = np.asarray(env.box)[views[train], targets[train]]
    state, box_shift, box_scale = normalise_state(state, train_views, train_boxes, normalisation)
    end = np.asarray(env.end_view)[views[test], targets[test]]
    walk_length = np.asarray(gmes_result.walk_length)[views[test], targets[test]]
    data = TamData(env=env.replace(task_view=jnp.asarray(views[train]), task_target=jnp.asarray(targets[train])),
                   features=jnp.asarray(state), box_shift=jnp.asarray(box_shift), box_scale=jnp.asarray(box_scale),
                   test_view=jnp.asarray(views[test]),
                   test_target=jnp.asarray(targets[test]), test_group=jnp.asarray(test_group[test], jnp.int32),
                   test_optimal=jnp.asarray(optimal_steps(graph.next, views[test], end, walk_length)))
    summary = {"train_tasks": int(train.sum()), "feature_dim": int(state.shape[1]),
               "test_tasks": {scan: int((test_group == g).sum()) for g, scan in enumerate(test_scans)},
               "gmes_visibility": visibility, "gmes_pairs": exclusion_counts(gmes_result),
               "gmes_end_states_only_at_difficulty_5": difficulty5_end_count(graph, gmes_result)}
    return data, summary


def network_box(data: TamData, box: jax.Array) -> jax.Array:
    """The observed box [..., 4] as the network sees it (NORMALISATIONS)."""
    return (box - data.box_shift) * data.box_scale
