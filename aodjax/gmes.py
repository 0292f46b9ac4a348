"""GMES, the generation method of the end state (TAM paper, Algorithm 2), for every (start view, target)
pair at once.

Algorithm 2 as read in docs/decisions.md D3.2 (the printed loop never advances s_t; read s_t <- s_{t+1}):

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

Visibility rule (VISIBILITY_RULES, docs/decisions.md D3.3): which views show the target, for the view
scores a walk moves by and for the check of its end state. "any_box" (the default): any box of the target,
difficulty 5 included (Eq. 10 needs only a box); "labelled": boxes of difficulty <= max_difficulty, those
tasks start from. Ties between equal-scoring moves go to the lowest move index (aodjax.actions order).
difficulty5_end_count counts the end states that show the target only at difficulty 5.

The starts are dealt over the local devices, and each device's walks go in lock-step in one jitted
lax.while_loop that stops when every one of them has stopped; the best and second best moves at every
(view, target) are tabulated first (box_gmes, used by graph_gmes, scores only the pairs where the
target is visible, the only ones a walk can be at), and each walk
keeps its visited views as a bit set over the views of its start's connected component of the move
graph (a walk cannot leave it): P * C / 8 bytes for P starts and components of at most C views, where a
set over all N views would take P * N / 8.
"""

from __future__ import annotations

import functools
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
import scipy.sparse
import scipy.sparse.csgraph
from jax.sharding import Mesh, PartitionSpec, SingleDeviceSharding

from aodjax.actions import BACKWARD, INVERSE, NUM_MOVES
from aodjax.graph import ViewGraph
from aodjax.views import visible_pair_scores

MAX_MOVES = 100
VISIBILITY_RULES = ("any_box", "labelled")
STAGE_SHRINK = 8   # each stage of the walk keeps at most 1 / STAGE_SHRINK of the previous stage's walks
MIN_STAGE = 64     # no stage smaller than this: below it an iteration's cost is its fixed overhead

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
    visited: jax.Array     # uint32 [P * ceil(C / 32)]: walk p's set in words p * ceil(C / 32) ...; bit
                           # view_bit[v] set once the walk was at view v


def _best_two_moves(scores: jax.Array) -> tuple[jax.Array, jax.Array]:
    """Eq. 9's a_max and the second best move at every (view, target): int32 [N, K] each, -1 where there
    is no such move with a finite score (ties: the lowest index first, as jnp.argmax).

    Computed as a running pass over the six columns: elementwise and fused, where a (value, index)
    argmax over a minor axis of 6 is a slow variadic reduction on the CPU."""
    best = second = jnp.full(scores.shape[:-1], -jnp.inf)
    best_move = second_move = jnp.full(scores.shape[:-1], -1, jnp.int32)
    for move in range(NUM_MOVES):
        score = scores[..., move]
        new_best = score > best
        new_second = ~new_best & (score > second)
        second = jnp.where(new_best, best, jnp.where(new_second, score, second))
        second_move = jnp.where(new_best, best_move, jnp.where(new_second, move, second_move))
        best, best_move = jnp.where(new_best, score, best), jnp.where(new_best, move, best_move)
    return best_move, second_move


def component_bit_index(next_view: np.ndarray) -> tuple[np.ndarray, int]:
    """The bit of each view in a walk's visited set: its index among the views of its (weakly) connected
    component of the move graph, and the largest component's size. A walk never leaves its start's
    component (one AVD scan), so its bit set needs that many bits, not N."""
    num_views, num_moves = next_view.shape
    # every row full (an impossible move a self loop, which joins nothing): the CSR needs no mask or count
    heads = np.where(next_view >= 0, next_view, np.arange(num_views)[:, None]).ravel()
    graph = scipy.sparse.csr_matrix((np.ones(heads.size), heads, np.arange(0, heads.size + 1, num_moves)),
                                    (num_views, num_views))              # float64: no conversion
    # undirected components are the weak ones, found without the transposed copy connection="weak" makes
    _, component = scipy.sparse.csgraph.connected_components(graph, directed=False)
    sizes = np.bincount(component)
    first = np.cumsum(sizes) - sizes
    order = np.argsort(component, kind="stable")
    bit = np.empty(num_views, np.int32)
    bit[order] = np.arange(num_views) - np.repeat(first, sizes)
    return bit, int(sizes.max())


@functools.partial(jax.jit, static_argnames=("max_moves", "bits"))
def walk(next_view: jax.Array, best_two: jax.Array, visible: jax.Array, start_view: jax.Array,
         target: jax.Array, view_bit: jax.Array, bits: int, max_moves: int = MAX_MOVES
         ) -> tuple[jax.Array, jax.Array, jax.Array]:
    """Algorithm 2 from the P starts (start_view[p], target[p]) in lock-step.

    next_view: int32 [N, 6]; best_two: uint8 [N * K], a_max and the second best move of each (view,
    target) pair view * K + target in one byte (_best_two_table); visible: bool [N, K];
    view_bit: int32 [N] and bits, each view's bit in a walk's visited set and the set's size
    (component_bit_index). Returns end view [P] (-1 none), moves taken [P] (up to the end state or the
    failure), status [P]."""
    num_pairs, num_targets = start_view.shape[0], visible.shape[1]
    words = -(-bits // 32)
    # gathers by flat index into flattened tables: a 2-D index costs a concatenation and clamps per lookup
    next_flat = next_view.reshape(-1)                                           # [N * 6]

    def mark(visited: jax.Array, bit: jax.Array, where: jax.Array) -> jax.Array:
        """Set bit `bit`, still clear, of each walk's visited set where `where` holds: adding the bit is
        setting it, and a scatter-add needs no read of the old words (with the read-modify-write scatter
        XLA copied the whole bit set twice per iteration)."""
        word = jnp.arange(bit.shape[0]) * words + (bit >> 5)
        one_bit = jnp.uint32(1) << (bit & 31).astype(jnp.uint32)
        return visited.at[jnp.where(where, word, visited.shape[0])].add(one_bit, mode="drop")

    def decide(walk: _Walk, target: jax.Array) -> _Walk:
        best, second = _unpack_best_two(best_two[walk.view * num_targets + target])
        inverse_of_last = jnp.where(walk.last_move >= 0, jnp.asarray(INVERSE)[walk.last_move], -1)
        move = jnp.where(best == inverse_of_last, second, best)             # line 6 (Eq. 9), lines 7-9
        stop_here = (move < 0) | (move == BACKWARD)                         # lines 13-14, or no move
        capped = walk.running & ~stop_here & (walk.moves >= max_moves)
        moving = walk.running & ~stop_here & ~capped
        after = next_flat[walk.view * NUM_MOVES + jnp.maximum(move, 0)]     # line 12, s' = T(s, a)
        bit = view_bit[after]
        word = walk.visited[jnp.arange(bit.shape[0]) * words + (bit >> 5)]
        revisit = moving & ((word >> (bit & 31).astype(jnp.uint32)) & 1).astype(bool)
        status = jnp.where(capped, CAP, jnp.where(revisit, REVISIT, walk.status))
        return _Walk(moves=walk.moves + 1, view=jnp.where(moving, after, walk.view),
                     last_move=jnp.where(moving, move, walk.last_move), running=moving & ~revisit,
                     status=status, length=walk.length + moving,
                     visited=mark(walk.visited, bit, moving & ~revisit))

    walk = _Walk(moves=jnp.zeros((), jnp.int32), view=start_view, last_move=jnp.full_like(start_view, -1),
                 running=jnp.ones(num_pairs, bool), status=jnp.full_like(start_view, OK),
                 length=jnp.zeros_like(start_view),
                 visited=mark(jnp.zeros(num_pairs * words, jnp.uint32), view_bit[start_view],
                              jnp.ones(num_pairs, bool)))
    # Most walks end long before the longest, and lock-step runs every walk until the longest stops, so
    # the walks still running are compacted into smaller sets in stages: each stage
    # iterates until at most the next stage's size are running, then keeps only those.
    stage_sizes = [num_pairs // STAGE_SHRINK ** i for i in range(1, 8) if num_pairs // STAGE_SHRINK ** i >= MIN_STAGE]
    end, status, length = walk.view, walk.status, walk.length
    index, stage_target = jnp.arange(num_pairs), target                   # of the walks in the current set
    for next_size in stage_sizes + [0]:
        walk = jax.lax.while_loop(lambda w, at_most=next_size: w.running.sum() > at_most,
                                  functools.partial(decide, target=stage_target), walk)
        end, status, length = (full.at[index].set(part, mode="drop") for full, part in
                               ((end, walk.view), (status, walk.status), (length, walk.length)))
        if next_size:
            keep = jnp.nonzero(walk.running, size=next_size, fill_value=walk.running.shape[0])[0]

            def take(x, padding=0):   # the kept walks; padding (past the running ones): stopped walks
                return x.at[keep].get(mode="fill", fill_value=padding)
            index, stage_target = take(index, padding=num_pairs), take(stage_target)
            walk = _Walk(moves=walk.moves, view=take(walk.view), last_move=take(walk.last_move),
                         running=take(walk.running, padding=False), status=take(walk.status),
                         length=take(walk.length), visited=take(walk.visited.reshape(-1, words)).reshape(-1))
    status = jnp.where((status == OK) & ~visible[end, target], END_NOT_VISIBLE, status)
    status = jnp.where((status == OK) & (end == start_view), START_IS_END, status)
    has_end = (status == OK) | (status == START_IS_END)
    return jnp.where(has_end, end, -1), length, status


def _best_two_table(scores: jax.Array) -> jax.Array:
    """Both moves of each (view, target) packed in one byte, (a_max + 1) * 8 + (second + 1): the walk's
    one gather per iteration is of one element from a table of N K bytes, small enough to stay in cache,
    rather than of a row (XLA's CPU gather of a row costs several single-element ones)."""
    best, second = _best_two_moves(scores)
    return ((best + 1) * 8 + second + 1).astype(jnp.uint8).reshape(-1)


def _unpack_best_two(code: jax.Array) -> tuple[jax.Array, jax.Array]:
    code = code.astype(jnp.int32)
    return (code >> 3) - 1, (code & 7) - 1


@functools.partial(jax.jit, static_argnames=("image_size",))
def _visible_best_two(next_view, boxes, image_size, pair):
    """_best_two_table of the view scores, computed at the pairs `pair` only (aodjax.views.
    visible_pair_scores); the other pairs 0 (neither move), as their scores are all -inf."""
    best_two = _best_two_table(visible_pair_scores(next_view, boxes, image_size, pair))
    return jnp.zeros(boxes.shape[0] * boxes.shape[1], jnp.uint8).at[pair].set(best_two)


@functools.partial(jax.jit, static_argnames=("bits", "max_moves", "mesh"))
def _gmes_of_starts(next_view, best_two, visible, start_pair, view_bit, bits, max_moves, mesh):
    """The walks from the starts start_pair (view * K + target), split over the devices of `mesh`: each
    device walks its share in its own loop (shard_map), device d the starts d, d + n, d + 2n, ... so that
    each gets starts from every scan. The starts are padded to a multiple of n with copies of the last one,
    which write the same values again."""
    num_devices = mesh.devices.size
    per_device = -(-start_pair.shape[0] // num_devices)
    padded = jnp.concatenate([start_pair, jnp.broadcast_to(start_pair[-1:], (per_device * num_devices
                                                                                 - start_pair.shape[0],))])
    dealt = padded.reshape(per_device, num_devices).T.reshape(-1)    # device d's share: block d
    start_view, target = jnp.divmod(dealt, visible.shape[1])
    split, whole = PartitionSpec(mesh.axis_names[0]), PartitionSpec()
    walks = jax.shard_map(functools.partial(walk, bits=bits, max_moves=max_moves), mesh=mesh,
                          in_specs=(whole, whole, whole, split, split, whole), out_specs=split,
                          check_vma=False)   # the loop's replicated move counter becomes per-device
    end, length, status = walks(next_view, best_two, visible, start_view, target, view_bit)

    def full(fill, values):   # [N, K], `values` at the starts
        return jnp.full(visible.size, fill, jnp.int32).at[dealt].set(values).reshape(visible.shape)
    return GMESResult(end_view=full(-1, end), walk_length=full(0, length), status=full(NOT_LABELLED, status))


def gmes(next_view: jax.Array, scores: jax.Array, visible: jax.Array, start: np.ndarray,
         max_moves: int = MAX_MOVES, devices=None) -> GMESResult:
    """Algorithm 2 from every (view, target) pair where start[view, target] holds (a concrete bool
    [N, K], e.g. the labelled boxes), with the scores [N, K, 6] of any source; all those walks run at
    once in the jitted `walk`, split over `devices` (default: this process's local devices)."""
    return _gmes_from_table(next_view, jax.jit(_best_two_table)(scores), visible, start, max_moves, devices)


def box_gmes(next_view: jax.Array, boxes: jax.Array, visible: jax.Array, image_size: tuple[int, int],
             start: np.ndarray, max_moves: int = MAX_MOVES, devices=None) -> GMESResult:
    """gmes with the view scores (Eq. 10) of the pixel boxes [N, K, 4], computed only where the target
    is visible: a move to a view where it is not scores -inf, so no walk reaches another pair."""
    pair = np.flatnonzero(np.asarray(visible, bool)).astype(np.int32)          # view * K + target
    return _gmes_from_table(next_view, _visible_best_two(next_view, boxes, tuple(image_size), pair),
                            visible, start, max_moves, devices)


def _gmes_from_table(next_view, best_two, visible, start, max_moves, devices):
    start_pair = np.flatnonzero(np.asarray(start, bool)).astype(np.int32)     # view * K + target
    view_bit, bits = component_bit_index(np.asarray(next_view))
    mesh = Mesh(np.asarray(jax.local_devices() if devices is None else devices), ("starts",))
    result = _gmes_of_starts(next_view, best_two, visible, start_pair, view_bit, bits=bits, max_moves=max_moves,
                             mesh=mesh)
    # on the first device alone, as the graph's other tables: an array on every device of the mesh would
    # spread every program it enters (an env step) over them all
    return jax.device_put(result, SingleDeviceSharding(mesh.devices.flat[0]))


def shown_target(graph: ViewGraph, visibility: str = "any_box", max_difficulty: int = 4) -> np.ndarray:
    """bool [N, K]: the (view, target) pairs where the view shows the target under `visibility`
    (VISIBILITY_RULES): any box ("any_box"), or a box of difficulty <= max_difficulty ("labelled")."""
    if visibility not in VISIBILITY_RULES:
        raise ValueError(f"visibility {visibility!r}, expected one of {', '.join(VISIBILITY_RULES)}")
    return np.asarray(graph.visible if visibility == "any_box" else graph.labelled(max_difficulty))


def graph_gmes(graph: ViewGraph, max_difficulty: int = 4, max_moves: int = MAX_MOVES,
               visibility: str = "any_box", devices=None) -> GMESResult:
    """GMES over a ViewGraph: starts are its labelled boxes (difficulty <= max_difficulty); the walks
    see the target where `visibility` says (VISIBILITY_RULES), split over `devices` (gmes)."""
    shown = shown_target(graph, visibility, max_difficulty)
    return box_gmes(jnp.asarray(graph.next), jnp.asarray(graph.boxes), jnp.asarray(shown),
                    tuple(graph.image_size), graph.labelled(max_difficulty), max_moves, devices)


def difficulty5_end_count(graph: ViewGraph, result: GMESResult, max_difficulty: int = 4) -> int:
    """Tasks (status OK) whose end state shows the target only by a box of difficulty > max_difficulty
    (in AVD: difficulty 5, smaller than 50x30 at 1920x1080); 0 under the "labelled" rule by construction."""
    views, targets = task_pairs(result)
    end = np.asarray(result.end_view)[views, targets]
    return int((~graph.labelled(max_difficulty)[end, targets]).sum())


def exclusion_counts(result: GMESResult) -> dict[str, int]:
    """Number of (view, target) pairs per status, e.g. {"ok": 812, "revisit": 40, ...}."""
    counts = np.bincount(np.asarray(result.status).ravel(), minlength=len(STATUS_NAMES))
    return {name: int(c) for name, c in zip(STATUS_NAMES, counts)}


def task_pairs(result: GMESResult) -> tuple[np.ndarray, np.ndarray]:
    """The TAM tasks: (start views [M], targets [M]) int32 of the pairs with status OK, row-major order."""
    views, targets = np.nonzero(np.asarray(result.status) == OK)
    return views.astype(np.int32), targets.astype(np.int32)
