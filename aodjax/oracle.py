"""The shortest-path oracle: BFS move counts over the view graph, optimal steps per task, SPL.

Distances to a set of goal views are one breadth-first search on the reversed graph from a virtual node
joined to every goal of the set (scipy.sparse.csgraph, unweighted); all the sets are searched in one call.
Unreachable = -1.
"""

from __future__ import annotations

import numpy as np
from scipy.sparse import csr_matrix
from scipy.sparse.csgraph import shortest_path

from aodjax.metrics import spl  # SPL = success * optimal / max(taken, optimal), with the other metrics

UNREACHABLE = -1


def distances_to_sets(next_view: np.ndarray, goals: np.ndarray) -> np.ndarray:
    """int32 [G, N]: fewest moves from each view to any view of goal set g (goals: bool [G, N])."""
    next_view = np.asarray(next_view)
    goals = np.asarray(goals, bool)
    num_views, num_sets = next_view.shape[0], goals.shape[0]
    before, move = np.nonzero(next_view >= 0)
    after = next_view[before, move]
    goal_set, goal_view = np.nonzero(goals)
    # reversed edges after -> before (a move before -> after), and virtual node N + g -> each goal of set g
    sources = np.concatenate([after, num_views + goal_set])
    targets = np.concatenate([before, goal_view])
    size = num_views + num_sets
    reversed_graph = csr_matrix((np.ones(sources.size), (sources, targets)), shape=(size, size))
    hops = shortest_path(reversed_graph, directed=True, unweighted=True, indices=num_views + np.arange(num_sets))
    moves = hops[:, :num_views] - 1                                   # minus the virtual edge
    return np.where(np.isfinite(moves), moves, UNREACHABLE).astype(np.int32)


def optimal_steps(next_view: np.ndarray, start_view: np.ndarray, goal_view: np.ndarray) -> np.ndarray:
    """int32 [M]: fewest moves from start_view[m] to goal_view[m] (e.g. a task's GMES end state); -1 if
    unreachable or goal_view[m] = -1."""
    start_view, goal_view = np.asarray(start_view), np.asarray(goal_view)
    distinct, which = np.unique(np.where(goal_view >= 0, goal_view, 0), return_inverse=True)
    goals = np.zeros((distinct.size, np.asarray(next_view).shape[0]), bool)
    goals[np.arange(distinct.size), distinct] = True
    steps = distances_to_sets(next_view, goals)[which.ravel(), start_view]
    return np.where(goal_view >= 0, steps, UNREACHABLE).astype(np.int32)


def distances_to_score(next_view: np.ndarray, score: np.ndarray, threshold: float = 0.8) -> np.ndarray:
    """int32 [N, K]: fewest moves from each view to any view where the detector score of target k
    exceeds threshold (the history paper's success), -1 where no such view is reachable."""
    return distances_to_sets(next_view, (np.asarray(score) > threshold).T).T


__all__ = ["UNREACHABLE", "distances_to_score", "distances_to_sets", "optimal_steps", "spl"]
