"""View scores (Eq. 9-10) and GMES (Algorithm 2) against plain-Python versions written here."""

import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from aodjax.actions import BACKWARD, FORWARD, INVERSE, LEFT, RIGHT, ROTATE_CW
from aodjax.gmes import (CAP, END_NOT_VISIBLE, NOT_LABELLED, OK, REVISIT, START_IS_END, box_gmes,
                         component_bit_index, difficulty5_end_count, exclusion_counts, gmes, graph_gmes,
                         shown_target, task_pairs)
from aodjax.graph import ViewGraph
from aodjax.views import best_moves, graph_best_moves, graph_view_scores, visible_pair_scores
from aodjax.synthetic_graphs import random_graph

IMAGE = (100, 80)


def tiny_graph(next_view, boxes, visible=None, image_size=IMAGE) -> ViewGraph:
    """A one-scan ViewGraph from a move table and pixel boxes [N, K, 4] (everything visible is labelled)."""
    next_view = np.asarray(next_view, np.int32)
    boxes = np.asarray(boxes, np.float32)
    n, k = boxes.shape[:2]
    visible = np.ones((n, k), bool) if visible is None else np.asarray(visible, bool)
    return ViewGraph(next=next_view, boxes=boxes, visible=visible, difficulty=np.where(visible, 1, 0).astype(np.int8),
                     image_size=image_size, scan_of_view=np.zeros(n, np.int32), scan_names=("Tiny_001_1",),
                     image_names=tuple(f"v{i}.jpg" for i in range(n)),
                     instance_names=tuple(f"i{i}" for i in range(k)),
                     position=np.zeros((n, 3), np.float32), direction=np.zeros((n, 3), np.float32),
                     cluster=np.arange(n, dtype=np.int32))


def centred_box(half_width, cx=50.0, cy=40.0):
    return [cx - half_width, cy - half_width / 2, cx + half_width, cy + half_width / 2]


def corridor_graph(length=5) -> ViewGraph:
    """Views 0..length-1 along a corridor: forward i -> i+1, backward i -> i-1; one target whose box grows
    (and stays centred a little off the middle) as the camera moves forward."""
    next_view = np.full((length, 6), -1)
    next_view[:-1, FORWARD] = np.arange(1, length)
    next_view[1:, BACKWARD] = np.arange(length - 1)
    boxes = [[centred_box(4 + 4 * i, cx=60.0)] for i in range(length)]
    return tiny_graph(next_view, boxes)


def shuffled_random_graph(seed, num_positions=12, rewire=0.3) -> ViewGraph:
    """random_graph with a fraction of its moves rewired to random views (arbitrary topology)."""
    graph = random_graph(seed, num_positions=num_positions, headings=6, num_instances=6)
    rng = np.random.default_rng(seed)
    next_view = graph.next.copy()
    rewired = rng.random(next_view.shape) < rewire
    next_view[rewired] = rng.integers(-1, graph.num_views, rewired.sum())
    return tiny_graph(next_view, graph.boxes, graph.visible, graph.image_size)


# ---------------------------------------------------------------- plain-Python references
def python_scores(graph: ViewGraph) -> np.ndarray:
    width, height = graph.image_size
    n, k = graph.visible.shape
    out = np.full((n, k, 6), -math.inf)
    for view in range(n):
        for target in range(k):
            if not graph.visible[view, target]:
                continue
            x0, y0, x1, y1 = (float(c) for c in graph.boxes[view, target])
            area = (x1 - x0) * (y1 - y0)
            dist = math.hypot((x0 + x1) / 2 - width / 2, (y0 + y1) / 2 - height / 2)
            for move in range(6):
                after = int(graph.next[view, move])
                if after < 0 or not graph.visible[after, target]:
                    continue
                a0, b0, a1, b1 = (float(c) for c in graph.boxes[after, target])
                area_after = (a1 - a0) * (b1 - b0)
                dist_after = math.hypot((a0 + a1) / 2 - width / 2, (b0 + b1) / 2 - height / 2)
                out[view, target, move] = (area_after - area) / max(area, 1.0) + (dist - dist_after) / max(dist, 1.0)
    return out


def python_gmes(next_view, scores, visible, view, target, max_moves=100):
    """Returns (end view or None, moves, reason)."""
    visited, last, moves = {view}, None, 0
    while True:
        score = list(scores[view, target])
        best = max(range(6), key=lambda a: (score[a], -a))
        if last is not None and best == INVERSE[last]:
            score[best] = -math.inf                              # second best
            best = max(range(6), key=lambda a: (score[a], -a))
        if score[best] == -math.inf or best == BACKWARD:
            if not visible[view, target]:
                return None, moves, "end_not_visible"
            return view, moves, "ok"
        if moves == max_moves:
            return None, moves, "cap"
        view = int(next_view[view, best])
        moves += 1
        if view in visited:
            return None, moves, "revisit"
        visited.add(view)
        last = best


# ---------------------------------------------------------------- view scores
def test_scores_on_the_corridor_prefer_forward():
    graph = corridor_graph()
    scores = np.asarray(graph_view_scores(graph))
    a_max = np.asarray(best_moves(jnp.asarray(scores)))
    assert (a_max[:-1, 0] == FORWARD).all()
    assert a_max[-1, 0] == BACKWARD                                   # the only move left
    impossible = graph.next < 0
    assert np.isneginf(scores[:, 0][impossible]).all() and np.isfinite(scores[:, 0][~impossible]).all()
    # view 0 -> 1: the box doubles in width and height (area x 4 -> +3), distance to centre is 10 both
    assert scores[0, 0, FORWARD] == pytest.approx(3.0)


def test_scores_guard_zero_distance_and_invisible_targets():
    next_view = [[1, -1, -1, -1, -1, -1], [-1, 0, 2, -1, -1, -1], [-1, -1, -1, 1, -1, -1]]
    boxes = [[centred_box(10)], [centred_box(10, cx=60.0)], [centred_box(10)]]
    visible = [[True], [True], [False]]
    scores = np.asarray(graph_view_scores(tiny_graph(next_view, boxes, visible)))
    # D(s) = 0 at view 0 is clamped to 1 pixel: S = 0 + (0 - 10) / 1
    assert scores[0, 0, ROTATE_CW] == pytest.approx(-10.0)
    assert np.isneginf(scores[1, 0, LEFT])                            # target not visible after the move
    assert np.isneginf(scores[2, 0]).all()                            # target not visible in s
    assert np.asarray(best_moves(jnp.asarray(scores)))[2, 0] == -1


@pytest.mark.parametrize("seed", [0, 1])
def test_scores_match_python_on_random_graphs(seed):
    graph = shuffled_random_graph(seed)
    ours = np.asarray(graph_view_scores(graph))
    ref = python_scores(graph)
    np.testing.assert_array_equal(np.isfinite(ours), np.isfinite(ref))
    finite = np.isfinite(ref)
    np.testing.assert_allclose(ours[finite], ref[finite], rtol=1e-4, atol=1e-4)
    ref_best = np.where(finite.any(-1), np.argmax(ref, -1), -1)
    top2 = np.sort(np.where(finite, ref, -1e9), -1)[..., -2:]
    clear = (top2[..., 1] - top2[..., 0]) > 1e-3                      # no near-tie between float32 and float64
    np.testing.assert_array_equal(np.asarray(best_moves(jnp.asarray(ours)))[clear], ref_best[clear])
    np.testing.assert_array_equal(np.asarray(graph_best_moves(graph))[clear], ref_best[clear])
    assert (np.asarray(graph_best_moves(graph))[~graph.visible] == -1).all()


@pytest.mark.parametrize("seed", [0, 1])
def test_visible_pair_scores_match_python_at_the_visible_pairs(seed):
    graph = shuffled_random_graph(seed)
    pair = np.flatnonzero(graph.visible).astype(np.int32)
    ours = np.asarray(visible_pair_scores(jnp.asarray(graph.next), jnp.asarray(graph.boxes), graph.image_size,
                                          jnp.asarray(pair)))
    ref = python_scores(graph).reshape(-1, 6)[pair]
    np.testing.assert_array_equal(np.isfinite(ours), np.isfinite(ref))
    finite = np.isfinite(ref)
    assert finite.any(-1).mean() > 0.5                                # most visible pairs have a move
    np.testing.assert_allclose(ours[finite], ref[finite], rtol=1e-4, atol=1e-4)


# ---------------------------------------------------------------- GMES
def test_gmes_corridor_ends_at_the_last_view():
    result = graph_gmes(corridor_graph())
    end, length, status = (np.asarray(x)[:, 0] for x in result)
    # from view 3 forward reaches 4; at 4 a_max = backward is the inverse of forward and no second best: stop
    np.testing.assert_array_equal(end, [4, 4, 4, 4, 4])
    np.testing.assert_array_equal(length, [4, 3, 2, 1, 0])
    np.testing.assert_array_equal(status, [OK, OK, OK, OK, START_IS_END])
    views, targets = task_pairs(result)
    np.testing.assert_array_equal(views, [0, 1, 2, 3])
    assert exclusion_counts(result)["start_is_end"] == 1


def test_gmes_visibility_rule_decides_whether_a_difficulty5_view_can_be_the_end_state():
    # the corridor's last view shows the target only by a difficulty-5 box: "any_box" (the default) walks
    # there and ends at it, "labelled" does not see the target there, so the walk stops one view earlier
    graph = corridor_graph()
    graph.difficulty[4, 0] = 5
    default = graph_gmes(graph)
    np.testing.assert_array_equal(np.asarray(default.end_view)[:4, 0], [4, 4, 4, 4])
    assert difficulty5_end_count(graph, default) == 4
    labelled = graph_gmes(graph, visibility="labelled")
    np.testing.assert_array_equal(np.asarray(labelled.end_view)[:4, 0], [3, 3, 3, 3])
    np.testing.assert_array_equal(np.asarray(labelled.status)[:4, 0], [OK, OK, OK, START_IS_END])
    assert difficulty5_end_count(graph, labelled) == 0
    np.testing.assert_array_equal(shown_target(graph, "labelled"), graph.labelled())
    # the env's a_max follows the same rule: from view 3 forward scores only where view 4 shows the target
    assert int(graph_best_moves(graph)[3, 0]) == FORWARD
    assert int(graph_best_moves(graph, shown_target(graph, "labelled"))[3, 0]) == BACKWARD
    with pytest.raises(ValueError, match="visibility 'box'"):
        graph_gmes(graph, visibility="box")


def test_gmes_ties_go_to_the_lowest_move_index():
    # from view 0, rotate_cw (index 0) and left (index 2) reach views with identical boxes: a_max = rotate_cw
    next_view = np.full((3, 6), -1)
    next_view[0, ROTATE_CW], next_view[0, LEFT] = 1, 2
    boxes = [[centred_box(5, cx=70.0)], [centred_box(8)], [centred_box(8)]]
    graph = tiny_graph(next_view, boxes)
    assert int(graph_best_moves(graph)[0, 0]) == ROTATE_CW
    assert int(graph_gmes(graph).end_view[0, 0]) == 1


def test_gmes_cap_counts_moves():
    graph = corridor_graph()
    result = gmes(jnp.asarray(graph.next), graph_view_scores(graph), jnp.asarray(graph.visible),
                  graph.labelled(), max_moves=2)
    np.testing.assert_array_equal(np.asarray(result.status)[:, 0], [CAP, CAP, OK, OK, START_IS_END])
    np.testing.assert_array_equal(np.asarray(result.end_view)[:, 0], [-1, -1, 4, 4, 4])


def test_gmes_takes_the_second_best_instead_of_the_inverse():
    # 0 -forward-> 1; at 1 backward (to 0) would be best but is the inverse of forward, so right (to 2) is
    # taken; at 2 backward is best and not an inverse (last = right): 2 is the end state
    next_view = np.full((4, 6), -1)
    next_view[0, FORWARD] = 1
    next_view[1, BACKWARD], next_view[1, RIGHT] = 0, 2
    next_view[2, BACKWARD], next_view[2, LEFT] = 3, 1
    boxes = [[centred_box(5)], [centred_box(6, cx=60.0)], [centred_box(6, cx=55.0)], [centred_box(30)]]
    graph = tiny_graph(next_view, boxes)
    scores = np.asarray(graph_view_scores(graph))
    assert np.argmax(scores[1, 0]) == BACKWARD and np.argmax(scores[2, 0]) == BACKWARD
    result = graph_gmes(graph)
    assert int(result.end_view[0, 0]) == 2 and int(result.walk_length[0, 0]) == 2


def test_gmes_revisit_has_no_end_state():
    # a rotation cycle 0 -> 1 -> 2 -> 0 where rotate_cw is the only move
    next_view = np.full((3, 6), -1)
    next_view[:, ROTATE_CW] = [1, 2, 0]
    boxes = [[centred_box(5 + i)] for i in range(3)]
    result = graph_gmes(tiny_graph(next_view, boxes))
    np.testing.assert_array_equal(np.asarray(result.status)[:, 0], [REVISIT] * 3)
    np.testing.assert_array_equal(np.asarray(result.end_view)[:, 0], [-1] * 3)
    np.testing.assert_array_equal(np.asarray(result.walk_length)[:, 0], [3] * 3)


@pytest.mark.parametrize("seed, rewire, max_moves", [(0, 0.0, 3), (1, 0.3, 12), (2, 0.6, 12)])
def test_gmes_matches_python_on_random_graphs(seed, rewire, max_moves):
    graph = shuffled_random_graph(seed, num_positions=30, rewire=rewire)
    scores = graph_view_scores(graph)
    start = graph.labelled() & (np.random.default_rng(seed).random(graph.visible.shape) < 0.8)
    result = gmes(jnp.asarray(graph.next), scores, jnp.asarray(graph.visible), start, max_moves=max_moves)
    scores = np.asarray(scores)   # the walk is checked on the same float32 scores
    reasons = {"ok": OK, "cap": CAP, "revisit": REVISIT, "end_not_visible": END_NOT_VISIBLE}
    for view, target in zip(*np.nonzero(graph.visible)):
        end, moves, reason = python_gmes(graph.next, scores, graph.visible, view, target, max_moves)
        if not start[view, target]:
            assert int(result.status[view, target]) == NOT_LABELLED and int(result.end_view[view, target]) == -1
            continue
        code = START_IS_END if reason == "ok" and end == view else reasons[reason]
        assert int(result.status[view, target]) == code, (view, target)
        assert int(result.end_view[view, target]) == (-1 if end is None else end)
        assert int(result.walk_length[view, target]) == moves
    counts = exclusion_counts(result)
    assert sum(counts.values()) == graph.visible.size and counts["not_labelled"] == (~start).sum()


@pytest.mark.parametrize("seed, rewire", [(0, 0.0), (1, 0.3), (2, 0.6), (3, 0.3)])
def test_box_gmes_equals_gmes_of_the_dense_view_scores(seed, rewire):
    """box_gmes scores only the visible pairs; the walks, end states and statuses are those of gmes on
    view_scores of every pair (float32 scores can differ in the last bit between the two programs: a
    walk could only change at a near-tie of two moves)."""
    graph = shuffled_random_graph(seed, num_positions=60, rewire=rewire)
    start = graph.labelled()
    arrays = [jnp.asarray(x) for x in (graph.next, graph.boxes, graph.visible)]
    dense = gmes(arrays[0], graph_view_scores(graph), arrays[2], start)
    sparse = box_gmes(*arrays, graph.image_size, start)
    for ours, expected in zip(sparse, dense):
        np.testing.assert_array_equal(np.asarray(ours), np.asarray(expected))
    assert exclusion_counts(sparse)["ok"] > 0 and exclusion_counts(sparse)["not_labelled"] > 0


def ring_scans(seed, num_scans=3, views_per_scan=150, num_targets=2):
    """Scans of views on a ring (forward = the next view) with random other moves inside the scan, view
    indices shuffled over all scans, and random scores that favour forward (backward at a few views):
    long walks, with revisits when a walk leaves the ring and comes back, caps where it follows the ring
    for more than max_moves, end states where backward is best."""
    rng = np.random.default_rng(seed)
    num_views = num_scans * views_per_scan
    scan, position = np.divmod(np.arange(num_views), views_per_scan)
    next_view = scan[:, None] * views_per_scan + rng.integers(0, views_per_scan, (num_views, 6))
    next_view[rng.random((num_views, 6)) < 0.3] = -1
    next_view[:, FORWARD] = scan * views_per_scan + (position + 1) % views_per_scan
    index = rng.permutation(num_views)                                  # new index of each view
    next_view = np.where(next_view >= 0, index[np.maximum(next_view, 0)], -1)[np.argsort(index)]
    favoured = np.where(rng.random((num_views, num_targets, 1)) < 0.97, np.eye(6)[FORWARD], 0)
    favoured[rng.random(num_views) < 0.1] = 2 * np.eye(6)[BACKWARD]     # a few views where walks stop
    scores = rng.random((num_views, num_targets, 6)) + favoured
    scores = np.where(next_view[:, None, :] >= 0, scores, -np.inf).astype(np.float32)
    visible = rng.random((num_views, num_targets)) < 0.9
    return next_view.astype(np.int32), scores, visible


def test_component_bit_index_numbers_the_views_of_each_scan():
    next_view, _, _ = ring_scans(0)
    bit, bits = component_bit_index(next_view)
    assert bits == 150
    seen = {}
    for view in range(len(next_view)):                              # the scan of a view: its ring, walked
        ring, v = set(), view
        while v not in ring:
            ring.add(v)
            v = int(next_view[v, FORWARD])
        seen.setdefault(frozenset(ring), []).append(int(bit[view]))
    assert len(seen) == 3 and all(sorted(b) == list(range(150)) for b in seen.values())


def test_gmes_split_over_devices_equals_one_device():
    """The walks dealt over two devices (an odd number of starts: one padded copy) give what one device
    gives, walk for walk, on one device (an array on both would spread every env step over both)."""
    assert len(jax.local_devices()) >= 2                           # conftest: two CPU devices
    next_view, scores, visible = ring_scans(1, num_targets=3)
    start = np.random.default_rng(0).random(visible.shape) < 0.5
    start[0, 0] ^= start.sum() % 2 == 0                            # an odd number of starts
    tables = (jnp.asarray(next_view), jnp.asarray(scores), jnp.asarray(visible))
    split = gmes(*tables, start, max_moves=30)
    alone = gmes(*tables, start, max_moves=30, devices=jax.local_devices()[:1])
    for ours, expected in zip(split, alone):
        np.testing.assert_array_equal(np.asarray(ours), np.asarray(expected))
        assert ours.devices() == {jax.local_devices()[0]}
    assert {"ok", "cap", "revisit"} <= {k for k, v in exclusion_counts(split).items() if v}


def test_gmes_matches_python_on_long_walks_over_shuffled_scans():
    # 4500 starts: the lock-step walk compacts the running walks twice (gmes.STAGE_SHRINK, MIN_STAGE)
    counts, longest = {}, 0
    for seed in (0, 1):
        next_view, scores, visible = ring_scans(seed, num_targets=10)
        start = np.ones(visible.shape, bool)
        result = gmes(jnp.asarray(next_view), jnp.asarray(scores), jnp.asarray(visible), start, max_moves=100)
        reasons = {"ok": OK, "cap": CAP, "revisit": REVISIT, "end_not_visible": END_NOT_VISIBLE}
        for view, target in zip(*np.nonzero(start)):
            end, moves, reason = python_gmes(next_view, scores, visible, view, target, 100)
            code = START_IS_END if reason == "ok" and end == view else reasons[reason]
            assert int(result.status[view, target]) == code, (seed, view, target)
            assert int(result.end_view[view, target]) == (-1 if end is None else end)
            assert int(result.walk_length[view, target]) == moves
        for name, count in exclusion_counts(result).items():
            counts[name] = counts.get(name, 0) + count
        longest = max(longest, int(np.asarray(result.walk_length).max()))
    assert all(counts[name] for name in ("ok", "revisit", "cap", "end_not_visible", "start_is_end")), counts
    assert longest == 100                                                # walks up to the cap
