"""GMES, the generation method of the end state (TAM paper, Algorithm 2), for every (start view, target)
pair at once.

Algorithm 2 as read in ../shared/docs/papers.md (the printed loop never advances s_t; read s_t <- s_{t+1}):

    s <- s_1; a_last <- None                              # lines 2-4
    loop:
        a <- a_max at s by Eq. 9                          # line 6
        if a is the inverse of a_last: a <- second best   # lines 7-9
        if a is `backward`: s is the end state; stop     # lines 13-14, 17
        a_last <- a; s <- T(s, a)                         # lines 10-12

Decisions: no move with a finite score at s (or no second best under the inverse rule) stops the walk
and s is the end state; a walk may take at most MAX_MOVES moves; a walk that reaches a view it has
already visited, or that would need a move beyond the cap, has no end state; an end state must show the
target ("all the generated end states will be checked"). Starts are the labelled (view, target) pairs
(difficulty <= 4). A start whose end state is itself is excluded from the tasks (nothing to do).

All starts walk in lock-step in one jitted lax.while_loop that stops when every walk has stopped; the
move taken at each (view, target, a_last) is tabulated first, and each walk keeps its visited views as a
bit set (P * N / 8 bytes for P starts over N views: 4.5 MB for 12k starts over 3000 views).
"""

from __future__ import annotations

import functools
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from aodjax.actions import BACKWARD, INVERSE, NUM_MOVES
from aodjax.graph import ViewGraph
from aodjax.views import graph_view_scores

MAX_MOVES = 100

# status codes of each (start view, target) pair
OK = 0               # end state found, different from the start: a task
NOT_LABELLED = 1     # the target has no labelled box (difficulty <= 4) in the start view: not a start
REVISIT = 2          # the walk came back to a view it had visited: no end state
CAP = 3              # the walk would exceed MAX_MOVES moves: no end state
END_NOT_VISIBLE = 4  # the end state does not show the target (the check of the generated end states)
START_IS_END = 5     # the end state is the start view itself: excluded from the tasks
STATUS_NAMES = ("ok", "not_labelled", "revisit", "cap", "end_not_visible", "start_is_end")


class GMESResult(NamedTuple):
    end_view: jax.Array     # int32 [N, K]: end state of the walk from (view, target), -1 where none
    walk_length: jax.Array  # int32 [N, K]: moves taken (up to the end state, or up to the failure)
    status: jax.Array       # int32 [N, K]: OK, NOT_LABELLED, REVISIT, CAP, END_NOT_VISIBLE, START_IS_END


class _Walk(NamedTuple):
    moves: jax.Array       # [] moves taken by every running walk (all running walks move in lock-step)
    view: jax.Array        # [P] current view s
    last_move: jax.Array   # [P] a_last, -1 = None
    running: jax.Array     # [P] bool
    status: jax.Array      # [P]
    length: jax.Array      # [P] moves taken
    visited: jax.Array     # uint32 [P, ceil(N / 32)]: bit v of row p set once walk p has been at view v


def _choices(scores: jax.Array) -> jax.Array:
    """int32 [N, K, 7]: the move GMES takes at (view, target) after a_last = j - 1 (j = 0: None), or -1
    where the walk stops there (the move is `backward`, or no move has a finite score).

    Lines 6-9: the best move other than the inverse of a_last equals "the second best when a_max is the
    inverse" (if a_max is not the inverse, excluding the inverse does not change it)."""
    forbidden = jnp.concatenate([jnp.array([-1]), jnp.asarray(INVERSE)])                 # [7]
    excluded = jnp.arange(NUM_MOVES) == forbidden[:, None]                               # [7, 6]
    score = jnp.where(excluded, -jnp.inf, scores[:, :, None, :])                         # [N, K, 7, 6]
    move = jnp.argmax(score, -1)
    stop = ~jnp.isfinite(score).any(-1) | (move == BACKWARD)
    return jnp.where(stop, -1, move).astype(jnp.int32)


def _mark(visited: jax.Array, view: jax.Array, where: jax.Array) -> jax.Array:
    """Set bit `view` of each row of the visited bit sets where `where` holds."""
    rows = jnp.arange(view.shape[0])
    word = visited[rows, view >> 5] | (jnp.uint32(1) << (view & 31).astype(jnp.uint32))
    return visited.at[rows, jnp.where(where, view >> 5, visited.shape[1])].set(word, mode="drop")


@functools.partial(jax.jit, static_argnames="max_moves")
def walk(next_view: jax.Array, scores: jax.Array, visible: jax.Array, start_view: jax.Array,
         target: jax.Array, max_moves: int = MAX_MOVES) -> tuple[jax.Array, jax.Array, jax.Array]:
    """Algorithm 2 from the P starts (start_view[p], target[p]) in lock-step.

    next_view: int32 [N, 6]; scores: float32 [N, K, 6] (aodjax.views.view_scores); visible: bool [N, K].
    Returns end view [P] (-1 none), moves taken [P] (up to the end state or the failure), status [P]."""
    num_pairs, num_views = start_view.shape[0], next_view.shape[0]
    walk = _Walk(moves=jnp.zeros((), jnp.int32), view=start_view, last_move=jnp.full_like(start_view, -1),
                 running=jnp.ones(num_pairs, bool), status=jnp.full_like(start_view, OK),
                 length=jnp.zeros_like(start_view),
                 visited=_mark(jnp.zeros((num_pairs, -(-num_views // 32)), jnp.uint32), start_view,
                               jnp.ones(num_pairs, bool)))
    choice = _choices(scores)

    def decide(walk: _Walk) -> _Walk:
        move = choice[walk.view, target, walk.last_move + 1]                # lines 6-9
        stop_here = move < 0                                                # lines 13-14, or no move
        capped = walk.running & ~stop_here & (walk.moves >= max_moves)
        moving = walk.running & ~stop_here & ~capped
        after = next_view[walk.view, move]                                  # line 12, s' = T(s, a)
        word = walk.visited[jnp.arange(num_pairs), after >> 5]
        revisit = moving & ((word >> (after & 31).astype(jnp.uint32)) & 1).astype(bool)
        status = jnp.where(capped, CAP, jnp.where(revisit, REVISIT, walk.status))
        return _Walk(moves=walk.moves + 1, view=jnp.where(moving, after, walk.view),
                     last_move=jnp.where(moving, move, walk.last_move), running=moving & ~revisit,
                     status=status, length=walk.length + moving, visited=_mark(walk.visited, after, moving))

    walk = jax.lax.while_loop(lambda w: w.running.any(), decide, walk)
    end = walk.view
    status = jnp.where((walk.status == OK) & ~visible[end, target], END_NOT_VISIBLE, walk.status)
    status = jnp.where((status == OK) & (end == start_view), START_IS_END, status)
    has_end = (status == OK) | (status == START_IS_END)
    return jnp.where(has_end, end, -1), walk.length, status


@functools.partial(jax.jit, static_argnames="max_moves")
def _gmes_of_starts(next_view, scores, visible, start_view, target, max_moves):
    end, length, status = walk(next_view, scores, visible, start_view, target, max_moves=max_moves)
    full = lambda fill, values: jnp.full(visible.shape, fill, jnp.int32).at[start_view, target].set(values)  # noqa: E731
    return GMESResult(end_view=full(-1, end), walk_length=full(0, length), status=full(NOT_LABELLED, status))


def gmes(next_view: jax.Array, scores: jax.Array, visible: jax.Array, start: np.ndarray,
         max_moves: int = MAX_MOVES) -> GMESResult:
    """Algorithm 2 from every (view, target) pair where start[view, target] holds (a concrete bool
    [N, K], e.g. the labelled boxes); all those walks run at once in the jitted `walk`."""
    start_view, target = (np.asarray(i, np.int32) for i in np.nonzero(np.asarray(start, bool)))
    return _gmes_of_starts(next_view, scores, visible, start_view, target, max_moves=max_moves)


def graph_gmes(graph: ViewGraph, max_difficulty: int = 4, max_moves: int = MAX_MOVES) -> GMESResult:
    """GMES over a ViewGraph: starts are its labelled boxes (difficulty <= max_difficulty)."""
    return gmes(jnp.asarray(graph.next), graph_view_scores(graph), jnp.asarray(graph.visible),
                graph.labelled(max_difficulty), max_moves)


def exclusion_counts(result: GMESResult) -> dict[str, int]:
    """Number of (view, target) pairs per status, e.g. {"ok": 812, "revisit": 40, ...}."""
    counts = np.bincount(np.asarray(result.status).ravel(), minlength=len(STATUS_NAMES))
    return {name: int(c) for name, c in zip(STATUS_NAMES, counts)}


def task_pairs(result: GMESResult) -> tuple[np.ndarray, np.ndarray]:
    """The TAM tasks: (start views [M], targets [M]) int32 of the pairs with status OK, row-major order."""
    views, targets = np.nonzero(np.asarray(result.status) == OK)
    return views.astype(np.int32), targets.astype(np.int32)
