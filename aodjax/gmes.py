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

All starts walk in lock-step in one jitted lax.while_loop that stops when every walk has stopped.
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
    view: jax.Array        # [P] current view s
    last_move: jax.Array   # [P] a_last, -1 = None
    moves: jax.Array       # [P] moves taken
    running: jax.Array     # [P] bool
    status: jax.Array      # [P]
    path: jax.Array        # [P, max_moves + 1] views visited, -1 = unused


@functools.partial(jax.jit, static_argnames="max_moves")
def walk(next_view: jax.Array, scores: jax.Array, visible: jax.Array, start_view: jax.Array,
         target: jax.Array, max_moves: int = MAX_MOVES) -> tuple[jax.Array, jax.Array, jax.Array]:
    """Algorithm 2 from the P starts (start_view[p], target[p]) in lock-step.

    next_view: int32 [N, 6]; scores: float32 [N, K, 6] (aodjax.views.view_scores); visible: bool [N, K].
    Returns end view [P] (-1 none), moves taken [P] (up to the end state or the failure), status [P]."""
    num_pairs = start_view.shape[0]
    walk = _Walk(view=start_view, last_move=jnp.full_like(start_view, -1), moves=jnp.zeros_like(start_view),
                 running=jnp.ones(num_pairs, bool), status=jnp.full_like(start_view, OK),
                 path=jnp.full((num_pairs, max_moves + 1), -1).at[:, 0].set(start_view))
    inverse = jnp.asarray(INVERSE)

    def decide(walk: _Walk) -> _Walk:
        score = scores[walk.view, target]                                   # Eq. 9 list L at s, [P, 6]
        forbidden = jnp.where(walk.last_move >= 0, inverse[walk.last_move], -1)
        # lines 7-9: taking the best move other than the inverse of a_last equals "the second best when
        # a_max is the inverse" (if a_max is not the inverse, masking the inverse does not change it)
        score = jnp.where(jnp.arange(NUM_MOVES) == forbidden[:, None], -jnp.inf, score)
        move = jnp.argmax(score, -1)
        stop_here = ~jnp.isfinite(score).any(-1) | (move == BACKWARD)       # lines 13-14, or no move
        capped = ~stop_here & (walk.moves >= max_moves)
        moving = walk.running & ~stop_here & ~capped
        after = next_view[walk.view, move]                                  # line 12, s' = T(s, a)
        revisit = moving & (walk.path == after[:, None]).any(-1)
        moves = walk.moves + moving
        status = jnp.where(walk.running & capped, CAP, jnp.where(revisit, REVISIT, walk.status))
        path = walk.path.at[jnp.arange(num_pairs), jnp.where(moving, moves, max_moves + 1)].set(
            after, mode="drop")
        return _Walk(view=jnp.where(moving, after, walk.view), last_move=jnp.where(moving, move, walk.last_move),
                     moves=moves, running=moving & ~revisit, status=status, path=path)

    walk = jax.lax.while_loop(lambda w: w.running.any(), decide, walk)
    end = walk.view
    status = jnp.where((walk.status == OK) & ~visible[end, target], END_NOT_VISIBLE, walk.status)
    status = jnp.where((status == OK) & (end == start_view), START_IS_END, status)
    has_end = (status == OK) | (status == START_IS_END)
    return jnp.where(has_end, end, -1), walk.moves, status


def gmes(next_view: jax.Array, scores: jax.Array, visible: jax.Array, start: np.ndarray,
         max_moves: int = MAX_MOVES) -> GMESResult:
    """Algorithm 2 from every (view, target) pair where start[view, target] holds (a concrete bool
    [N, K], e.g. the labelled boxes); all those walks run at once in the jitted `walk`."""
    start = np.asarray(start, bool)
    start_view, target = (jnp.asarray(i, jnp.int32) for i in np.nonzero(start))
    end, length, status = walk(next_view, scores, visible, start_view, target, max_moves=max_moves)
    full = lambda fill, values: jnp.full(start.shape, fill, jnp.int32).at[start_view, target].set(values)  # noqa: E731
    return GMESResult(end_view=full(-1, end), walk_length=full(0, length), status=full(NOT_LABELLED, status))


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
