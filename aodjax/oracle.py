"""The shortest-path oracle: BFS move counts over the view graph, optimal steps per task, SPL.

Distances to a set of goal views are one breadth-first search on the reversed graph from a virtual node
joined to every goal of the set (scipy.sparse.csgraph, unweighted); all the sets are searched in one call.
Distances from views (distances_from) are the same search on the graph as it is.
A task's optimal steps search from its goal view alone, within the goal's connected part of the graph (its
scan), a block of goals at a time so that the distance table stays at most OPTIMAL_STEPS_ENTRIES entries
whatever the graph's size, each search cut at the largest upper bound given for the block's tasks (a GMES
walk's length bounds the distance to its end).
Unreachable = -1.
"""

from __future__ import annotations

import numpy as np
from scipy.sparse import csr_matrix
from scipy.sparse.csgraph import connected_components, dijkstra, shortest_path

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


def distances_from(next_view: np.ndarray, sources: np.ndarray) -> np.ndarray:
    """int32 [M, N]: fewest moves from view sources[m] to each view (the forward search of distances_to_sets)."""
    forward = _reversed_moves(np.asarray(next_view)).T.tocsr()
    hops = shortest_path(forward, directed=True, unweighted=True, indices=np.asarray(sources))
    return np.where(np.isfinite(hops), hops, UNREACHABLE).astype(np.int32).reshape(-1, forward.shape[0])


def optimal_steps(next_view: np.ndarray, start_view: np.ndarray, goal_view: np.ndarray,
                  upper_bound: np.ndarray | None = None) -> np.ndarray:
    """int32 [M]: fewest moves from start_view[m] to goal_view[m] (e.g. a task's GMES end state); -1 if
    unreachable or goal_view[m] = -1. upper_bound [M], if given, is a number of moves known to reach the goal
    (the GMES walk's length): the searches stop there. Each connected part of the graph (a scan) is searched
    on its own, so the cost grows with the views of a scan, not of the whole graph."""
    next_view = np.asarray(next_view)
    start_view, goal_view = np.asarray(start_view), np.asarray(goal_view)
    steps = np.full(start_view.shape, UNREACHABLE, np.int32)
    tasks = np.flatnonzero(goal_view >= 0)
    bound = np.full(start_view.shape, np.inf) if upper_bound is None else np.asarray(upper_bound, np.float64)
    reversed_graph = _reversed_moves(next_view)
    _, part = connected_components(reversed_graph, directed=True, connection="weak")
    by_part = np.argsort(part, kind="stable")                    # the views of each part, in order
    first_view = np.searchsorted(part[by_part], np.arange(part.max() + 2))
    local = np.empty_like(by_part)
    local[by_part] = np.arange(by_part.size) - first_view[part[by_part]]
    task_part = part[goal_view[tasks]]
    for p in np.unique(task_part):
        views = by_part[first_view[p]:first_view[p + 1]]
        mine = tasks[task_part == p]
        reached = part[start_view[mine]] == p                    # a start in another part cannot reach its goal
        mine = mine[reached]
        steps[mine] = _steps_within(reversed_graph[views][:, views], local[start_view[mine]],
                                    local[goal_view[mine]], bound[mine])
    return steps


def _steps_within(reversed_graph: csr_matrix, start: np.ndarray, goal: np.ndarray, bound: np.ndarray) -> np.ndarray:
    """optimal_steps on one part: a search from each distinct goal, a block of goals at a time (at most
    OPTIMAL_STEPS_ENTRIES distances held), cut at the block's largest bound."""
    steps = np.full(start.shape, UNREACHABLE, np.int32)
    goals, goal_of_task = np.unique(goal, return_inverse=True)
    goal_bound = np.zeros(goals.size)
    np.maximum.at(goal_bound, goal_of_task, bound)
    order = np.argsort(goal_bound, kind="stable")               # blocks of goals with similar bounds
    rank = np.empty_like(order)
    rank[order] = np.arange(order.size)
    task_rank = rank[goal_of_task]
    block = max(1, OPTIMAL_STEPS_ENTRIES // reversed_graph.shape[0])
    for first in range(0, goals.size, block):
        searched = order[first:first + block]
        hops = dijkstra(reversed_graph, directed=True, unweighted=True, indices=goals[searched],
                        limit=goal_bound[searched].max())
        mine = (task_rank >= first) & (task_rank < first + block)
        moves = hops[task_rank[mine] - first, start[mine]]
        steps[mine] = np.where(np.isfinite(moves), moves, UNREACHABLE)
    return steps


def distances_to_score(next_view: np.ndarray, score: np.ndarray, threshold: float = 0.8) -> np.ndarray:
    """int32 [N, K]: fewest moves from each view to any view where the detector score of target k
    exceeds threshold (the history paper's success), -1 where no such view is reachable."""
    return distances_to_sets(next_view, (np.asarray(score) > threshold).T).T


__all__ = ["UNREACHABLE", "distances_from", "distances_to_score", "distances_to_sets", "optimal_steps", "spl"]
