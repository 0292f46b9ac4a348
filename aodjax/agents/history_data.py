"""The history network's data preparation: the bundle's spatial maps pooled, the AOD start tasks of some scans,
and HistoryData, the task sets and input statistics every function of the Trainer (history.py) takes."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
from flax import struct

from aodjax.envs import aod
from aodjax.graph import ViewGraph


def pool_feature_maps(maps: np.ndarray, size: tuple[int, int]) -> np.ndarray:
    """Average-pool spatial maps [N, h, w, C] to float32 [N, size[0], size[1], C] over near-equal bins
    (make_data adds the per-channel statistics that standardise them)."""
    maps = np.asarray(maps)
    rows = np.array_split(np.arange(maps.shape[1]), size[0])
    cols = np.array_split(np.arange(maps.shape[2]), size[1])
    out = np.empty((maps.shape[0], size[0], size[1], maps.shape[3]), np.float32)
    for i, r in enumerate(rows):
        for j, c in enumerate(cols):
            out[:, i, j] = maps[:, r[0]:r[-1] + 1, c[0]:c[-1] + 1].astype(np.float32).mean((1, 2))
    return out


def aod_tasks(graph: ViewGraph, scores: np.ndarray, scans, success_score: float = 0.8,
              max_difficulty: int = 4) -> tuple[np.ndarray, np.ndarray]:
    """Start tasks (view, target) in `scans`: the target is labelled in the view with a score at or below
    the threshold, and some view of the same scan scores above it (a good view exists)."""
    labelled = graph.labelled(max_difficulty)
    good = labelled & (scores > success_score)
    in_scans = np.isin(graph.scan_of_view, [graph.scan_names.index(s) for s in scans])
    scan_has_good = np.zeros((len(graph.scan_names), graph.num_instances), bool)
    np.logical_or.at(scan_has_good, graph.scan_of_view, good)
    start = labelled & ~good & in_scans[:, None] & scan_has_good[graph.scan_of_view]
    views, targets = np.nonzero(start)
    return views.astype(np.int32), targets.astype(np.int32)


@struct.dataclass
class HistoryData:
    """Everything the history Trainer reads (make_data); the per-set arrays have a leading task-set axis
    until task_set picks one."""
    env: aod.EnvParams          # the graph's tables and the training tasks
    predecessor: jax.Array      # int32 [N, 6]: predecessor_table (Ours2's fictional history)
    features: jax.Array         # float32 [N, h, w, C]: the pooled feature map of every view
    train_view: jax.Array       # int32 [S, M]: training tasks of each set, padded with (0, 0)
    train_target: jax.Array
    num_train: jax.Array        # int32 [S]: real tasks per set
    eval_view: jax.Array        # int32 [S, E]: evaluation tasks, padded likewise
    eval_target: jax.Array
    num_eval: jax.Array
    box_mean: jax.Array         # float32 [S, 4]: the input statistics of each set (training data only)
    box_std: jax.Array
    feature_mean: jax.Array     # float32 [S, C]
    feature_std: jax.Array


def make_data(env_params: aod.EnvParams, feature_maps, eval_tasks, train_tasks=None, train_views=None,
              eval_size: int = 0) -> HistoryData:
    """The HistoryData every Trainer function takes: env params (the graph's tables) with Ours2's
    predecessor_table, per-view feature maps [N, h, w, C], and task sets (one per split, so that one
    compiled program trains every split; HParams.task_set picks one). eval_tasks and train_tasks are
    (views, targets) or lists of them, one per set; train_tasks defaults to the env's tasks. Each set is
    padded to the longest with task (0, 0) (the evaluation sets to eval_size at least); num_train / num_eval
    count its real tasks. Per set also the statistics the network standardises its inputs with: the mean
    and deviation of each box coordinate over its training tasks' start views, and of each feature channel
    over the views train_views (one array of view indices per set: the split's training scans; default
    every view)."""
    eval_sets = eval_tasks if isinstance(eval_tasks, list) else [eval_tasks]
    if train_tasks is None:
        train_tasks = [(np.asarray(env_params.task_view), np.asarray(env_params.task_target))] * len(eval_sets)
    train_sets = train_tasks if isinstance(train_tasks, list) else [train_tasks]
    feature_maps = np.asarray(feature_maps)
    if train_views is None:
        train_views = [np.arange(feature_maps.shape[0])] * len(eval_sets)
    if not len(train_sets) == len(train_views) == len(eval_sets):
        raise ValueError(f"make_data: {len(train_sets)} training task sets, {len(train_views)} training view "
                         f"sets and {len(eval_sets)} evaluation sets")

    def stack(sets, at_least=0):
        size = max(at_least, *(len(views) for views, _ in sets))
        pad = lambda a: np.pad(np.asarray(a, np.int32), (0, size - len(a)))  # noqa: E731
        return (jnp.asarray(np.stack([pad(v) for v, _ in sets])), jnp.asarray(np.stack([pad(t) for _, t in sets])),
                jnp.asarray([len(v) for v, _ in sets], jnp.int32))

    boxes = [np.asarray(env_params.box)[np.asarray(v), np.asarray(t)] for v, t in train_sets]
    channels = [feature_maps[np.asarray(views)].astype(np.float64).reshape(-1, feature_maps.shape[-1])
                for views in train_views]
    train_view, train_target, num_train = stack(train_sets)
    eval_view, eval_target, num_eval = stack(eval_sets, eval_size)
    return HistoryData(
        env=env_params, predecessor=jnp.asarray(predecessor_table(env_params.next)), features=jnp.asarray(feature_maps),
        train_view=train_view, train_target=train_target, num_train=num_train,
        eval_view=eval_view, eval_target=eval_target, num_eval=num_eval,
        box_mean=jnp.asarray(np.stack([b.mean(0) for b in boxes]), jnp.float32),
        box_std=jnp.asarray(np.stack([np.maximum(b.std(0), 1e-3) for b in boxes]), jnp.float32),
        feature_mean=jnp.asarray(np.stack([c.mean(0) for c in channels]), jnp.float32),
        feature_std=jnp.asarray(np.stack([np.maximum(c.std(0), 1e-6) for c in channels]), jnp.float32))


PER_SET = ("train_view", "train_target", "num_train", "eval_view", "eval_target", "num_eval",
           "box_mean", "box_std", "feature_mean", "feature_std")


def task_set(data: HistoryData, index: jax.Array) -> HistoryData:
    """`data` with the arrays of task set `index` in place of the stacked sets."""
    return data.replace(**{name: getattr(data, name)[index] for name in PER_SET})


def predecessor_table(next_view: np.ndarray) -> np.ndarray:
    """int32 [N, 6]: predecessor[v, a] = the lowest-numbered view u with next[u, a] = v, -1 where no view
    reaches v by move a. A search over all views, not the inverse move from v: real AVD has one-way
    edges (u -a-> v without v -inverse(a)-> u)."""
    next_view = np.asarray(next_view)
    views, moves = next_view.shape
    none = np.iinfo(np.int32).max
    predecessor = np.full((views, moves), none, np.int64)
    for move in range(moves):
        leads = next_view[:, move] >= 0
        # minimum.at, not fancy assignment: several u may lead to the same v, and the lowest must win.
        np.minimum.at(predecessor[:, move], next_view[leads, move], np.flatnonzero(leads))
    return np.where(predecessor == none, -1, predecessor).astype(np.int32)
