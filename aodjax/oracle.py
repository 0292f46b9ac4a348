"""The shortest-path oracle: BFS move counts over the view graph, optimal steps per task, SPL.

Distances to a set of goal views are one breadth-first search on the reversed graph from a virtual node
joined to every goal of the set (scipy.sparse.csgraph, unweighted); all the sets are searched in one call.
A task's optimal steps search from its goal view alone, a block of goals at a time so that the distance
table stays at most OPTIMAL_STEPS_ENTRIES entries whatever the graph's size, each search cut at the
largest upper bound given for the block's tasks (a GMES walk's length bounds the distance to its end).
Unreachable = -1.
"""

from __future__ import annotations

import numpy as np
from scipy.sparse import csr_matrix
from scipy.sparse.csgraph import dijkstra, shortest_path

from aodjax.metrics import spl  # SPL = success * optimal / max(taken, optimal), with the other metrics

UNREACHABLE = -1
OPTIMAL_STEPS_ENTRIES = 2 ** 24      # float64 distances held at once by optimal_steps (128 MB)


def _reversed_moves(next_view: np.ndarray, extra_nodes: int = 0, extra_edges=((), ())) -> csr_matrix:
    """The move graph with its edges reversed (after -> before), plus `extra_nodes` nodes after the views and
    the edges extra_edges = (sources, targets)."""
    before, move = np.nonzero(next_view >= 0)
    after = next_view[before, move]
    sources = np.concatenate([after, np.asarray(extra_edges[0], np.int64)])
    targets = np.concatenate([before, np.asarray(extra_edges[1], np.int64)])
    size = next_view.shape[0] + extra_nodes
    return csr_matrix((np.ones(sources.size), (sources, targets)), shape=(size, size))


def distances_to_sets(next_view: np.ndarray, goals: np.ndarray) -> np.ndarray:
    """int32 [G, N]: fewest moves from each view to any view of goal set g (goals: bool [G, N])."""
    next_view = np.asarray(next_view)
    goals = np.asarray(goals, bool)
    num_views, num_sets = next_view.shape[0], goals.shape[0]
    goal_set, goal_view = np.nonzero(goals)
    # virtual node N + g -> each goal of set g
    reversed_graph = _reversed_moves(next_view, num_sets, (num_views + goal_set, goal_view))
    hops = shortest_path(reversed_graph, directed=True, unweighted=True, indices=num_views + np.arange(num_sets))
    moves = hops[:, :num_views] - 1                                   # minus the virtual edge
    return np.where(np.isfinite(moves), moves, UNREACHABLE).astype(np.int32)


def optimal_steps(next_view: np.ndarray, start_view: np.ndarray, goal_view: np.ndarray,
                  upper_bound: np.ndarray | None = None) -> np.ndarray:
    """int32 [M]: fewest moves from start_view[m] to goal_view[m] (e.g. a task's GMES end state); -1 if
    unreachable or goal_view[m] = -1. upper_bound [M], if given, is a number of moves known to reach the goal
    (the GMES walk's length): the searches stop there."""
    next_view = np.asarray(next_view)
    start_view, goal_view = np.asarray(start_view), np.asarray(goal_view)
    steps = np.full(start_view.shape, UNREACHABLE, np.int32)
    tasks = np.flatnonzero(goal_view >= 0)
    goals, goal_of_task = np.unique(goal_view[tasks], return_inverse=True)
    bound = np.full(goals.size, np.inf)
    if upper_bound is not None:
        bound[:] = 0
        np.maximum.at(bound, goal_of_task, np.asarray(upper_bound, np.float64)[tasks])
    order = np.argsort(bound, kind="stable")               # blocks of goals with similar bounds
    rank = np.empty_like(order)
    rank[order] = np.arange(order.size)
    task_rank = rank[goal_of_task]
    reversed_graph = _reversed_moves(next_view)
    block = max(1, OPTIMAL_STEPS_ENTRIES // max(1, next_view.shape[0]))
    for first in range(0, goals.size, block):
        searched = order[first:first + block]
        hops = dijkstra(reversed_graph, directed=True, unweighted=True, indices=goals[searched],
                        limit=bound[searched].max())
        mine = (task_rank >= first) & (task_rank < first + block)
        moves = hops[task_rank[mine] - first, start_view[tasks[mine]]]
        steps[tasks[mine]] = np.where(np.isfinite(moves), moves, UNREACHABLE)
    return steps


def distances_to_score(next_view: np.ndarray, score: np.ndarray, threshold: float = 0.8) -> np.ndarray:
    """int32 [N, K]: fewest moves from each view to any view where the detector score of target k
    exceeds threshold (the history paper's success), -1 where no such view is reachable."""
    return distances_to_sets(next_view, (np.asarray(score) > threshold).T).T


__all__ = ["UNREACHABLE", "distances_to_score", "distances_to_sets", "optimal_steps", "spl"]
