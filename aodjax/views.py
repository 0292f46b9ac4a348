"""View scores of the TAM paper (Liu et al. 2023, Eq. 9-10) for every (view, target, move) at once.

Eq. 10, the score of moving from view s by move a to s' = T(s, a), for a target with box area Sb and
distance D from the box centre to the image centre (both in pixels of the stored images):

    S(a) = (Sb(s') - Sb(s)) / Sb(s) + (D(s) - D(s')) / D(s)

Eq. 9: a_max = argmax_a S(a) over the six moves (ties: the lowest move index, aodjax.actions order).

Decisions (docs/decisions.md D3.1):
- a move that is impossible (next = -1), or after which the target is not visible, scores -inf and is
  never a_max; a_max = -1 where no move has a finite score (also where the target is not visible in s);
- the denominators are guarded by clamping them below at EPS_PIXELS: Sb(s) >= 1 square pixel and
  D(s) >= 1 pixel (a box centred exactly on the image centre has D(s) = 0; a degenerate box Sb(s) = 0).
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np

from aodjax.graph import ViewGraph

EPS_PIXELS = 1.0  # lower bound of Sb(s) (square pixels) and D(s) (pixels) in the Eq. 10 denominators


def box_area_and_centre_distance(boxes: jax.Array, image_size: tuple[int, int]) -> tuple[jax.Array, jax.Array]:
    """Sb and D of Eq. 10 from pixel boxes [..., 4] (xmin, ymin, xmax, ymax)."""
    width, height = image_size
    x0, y0, x1, y1 = jnp.moveaxis(boxes, -1, 0)
    area = (x1 - x0) * (y1 - y0)
    dx, dy = (x0 + x1) / 2 - width / 2, (y0 + y1) / 2 - height / 2
    distance = jnp.sqrt(dx * dx + dy * dy)       # pixels: no overflow to guard against, as jnp.hypot does
    return area, distance


def _eq10(area: jax.Array, distance: jax.Array, area_after: jax.Array, distance_after: jax.Array,
          finite: jax.Array) -> jax.Array:
    """Eq. 10 from Sb, D of s ([...]) and of s' ([..., 6]); -inf where not `finite`."""
    area_now = jnp.maximum(area, EPS_PIXELS)[..., None]                         # guarded Sb(s)
    distance_now = jnp.maximum(distance, EPS_PIXELS)[..., None]                 # guarded D(s)
    score = ((area_after - area[..., None]) / area_now                          # Eq. 10, first term
             + (distance[..., None] - distance_after) / distance_now)           # Eq. 10, second term
    return jnp.where(finite, score, -jnp.inf)


def view_scores(next_view: jax.Array, boxes: jax.Array, visible: jax.Array,
                image_size: tuple[int, int]) -> jax.Array:
    """Eq. 10 for all views, targets and moves: float32 [N, K, 6], -inf where the move is impossible or
    the target is not visible in s or in s'.

    next_view: int32 [N, 6] (-1 impossible); boxes: [N, K, 4] pixels; visible: bool [N, K]."""
    boxes = jnp.asarray(boxes, jnp.float32)
    area, distance = box_area_and_centre_distance(boxes, image_size)           # [N, K]
    possible = next_view >= 0                                                   # [N, 6]
    after = jnp.where(possible, next_view, 0)                                   # s' = T(s, a), [N, 6]
    # one gather of (Sb, D, visible) of s' straight into the [N, K, 6] layout, by row of the flattened
    # [N * K, 3] table
    num_targets = area.shape[1]
    per_pair = jnp.stack([area, distance, visible.astype(jnp.float32)], -1).reshape(-1, 3)   # [N * K, 3]
    at_after = per_pair[after[:, None, :] * num_targets + jnp.arange(num_targets)[None, :, None]]  # [N, K, 6, 3]
    finite = possible[:, None, :] & visible[..., None] & (at_after[..., 2] > 0)
    return _eq10(area, distance, at_after[..., 0], at_after[..., 1], finite)


def visible_pair_scores(next_view: jax.Array, boxes: jax.Array, image_size: tuple[int, int],
                        pair: jax.Array) -> jax.Array:
    """view_scores at the (view, target) pairs where the target is visible, `pair` = view * K + target
    (all of them, any order): float32 [P, 6], Eq. 10 by the same expression (XLA compiles the two
    programs apart, so a score may differ from view_scores' in the last bit). A move to a view where the
    target is not visible scores -inf, so these pairs are all that GMES walks reach; the table of
    (Sb, D) is kept to them (P, a small share of N K) and a move's s' is found in it."""
    num_views, num_targets = boxes.shape[:2]
    view, target = jnp.divmod(pair, num_targets)
    area, distance = box_area_and_centre_distance(jnp.asarray(boxes, jnp.float32).reshape(-1, 4)[pair],
                                                  image_size)                  # [P]
    # position of each visible pair in `pair`, -1 for the others
    position = jnp.full(num_views * num_targets, -1, jnp.int32).at[pair].set(jnp.arange(pair.shape[0]))
    possible = next_view[view] >= 0                                             # [P, 6]
    after = position[jnp.where(possible, next_view[view], 0) * num_targets + target[:, None]]   # [P, 6]
    finite = possible & (after >= 0)
    return _eq10(area, distance, area[after], distance[after], finite)


def best_moves(scores: jax.Array) -> jax.Array:
    """Eq. 9: a_max [N, K] int32, -1 where no move has a finite score."""
    return jnp.where(jnp.isfinite(scores).any(-1), jnp.argmax(scores, -1), -1).astype(jnp.int32)


def graph_best_moves(graph: ViewGraph, shown: np.ndarray | None = None) -> jax.Array:
    """a_max [N, K] (Eq. 9) of a ViewGraph from visible_pair_scores, the scores GMES walks by
    (aodjax.gmes.box_gmes), so that the env's a_max and GMES agree to the last bit; -1 where the target
    is not shown or no move scores. shown: bool [N, K], the pairs where the view shows the target
    (aodjax.gmes.shown_target; default graph.visible, any box)."""
    shown = graph.visible if shown is None else shown
    pair = np.flatnonzero(np.asarray(shown, bool)).astype(np.int32)
    scores = jax.jit(visible_pair_scores, static_argnums=2)(
        jnp.asarray(graph.next), jnp.asarray(graph.boxes), tuple(graph.image_size), jnp.asarray(pair))
    return jnp.full(graph.visible.size, -1, jnp.int32).at[pair].set(best_moves(scores)).reshape(graph.visible.shape)


def graph_view_scores(graph: ViewGraph) -> jax.Array:
    """view_scores of a ViewGraph (all its boxes, visible or not, with its visibility mask)."""
    return jax.jit(view_scores, static_argnums=3)(
        jnp.asarray(graph.next), jnp.asarray(graph.boxes), jnp.asarray(graph.visible), tuple(graph.image_size))
