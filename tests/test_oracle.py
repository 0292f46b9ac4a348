"""BFS oracle and episode metrics against plain-Python versions written here."""

from collections import deque

import numpy as np
import pytest

from aodjax.actions import BACKWARD, FORWARD
from aodjax.metrics import average_path_length, average_steps, episode_metrics, spl, success_rate
from aodjax.oracle import distances_to_score, distances_to_sets, optimal_steps
from test_views_gmes import corridor_graph, shuffled_random_graph


def python_bfs(next_view, goals):
    """Fewest moves from every view to any goal view: BFS backwards from the goals over the edge list."""
    predecessors = {v: [] for v in range(len(next_view))}
    for v, row in enumerate(next_view):
        for after in row:
            if after >= 0:
                predecessors[int(after)].append(v)
    distance = {g: 0 for g in goals}
    queue = deque(goals)
    while queue:
        view = queue.popleft()
        for before in predecessors[view]:
            if before not in distance:
                distance[before] = distance[view] + 1
                queue.append(before)
    return [distance.get(v, -1) for v in range(len(next_view))]


def test_corridor_distances_are_known():
    graph = corridor_graph(6)
    goals = np.zeros((2, 6), bool)
    goals[0, 5] = True                    # the far end
    goals[1, [0, 3]] = True               # either of two views
    np.testing.assert_array_equal(distances_to_sets(graph.next, goals), [[5, 4, 3, 2, 1, 0], [0, 1, 1, 0, 1, 2]])
    one_way = graph.next.copy()
    one_way[:, BACKWARD] = -1             # without backward the start of the corridor is unreachable
    np.testing.assert_array_equal(distances_to_sets(one_way, goals[:1])[0], [5, 4, 3, 2, 1, 0])
    np.testing.assert_array_equal(distances_to_sets(one_way, goals[1:])[0], [0, 2, 1, 0, -1, -1])
    np.testing.assert_array_equal(optimal_steps(one_way, [0, 5, 4, 2], [5, 0, 4, -1]), [5, -1, 0, -1])
    assert graph.next[0, FORWARD] == 1


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_bfs_matches_python_on_random_graphs(seed):
    graph = shuffled_random_graph(seed, num_positions=25, rewire=0.4)
    rng = np.random.default_rng(seed)
    n = graph.num_views
    goals = rng.random((5, n)) < np.array([[0.0], [0.002], [0.01], [0.05], [0.3]])
    ours = distances_to_sets(graph.next, goals)
    for g in range(5):
        assert ours[g].tolist() == python_bfs(graph.next, np.flatnonzero(goals[g]).tolist())
    starts, ends = rng.integers(0, n, 40), rng.integers(-1, n, 40)
    expected = [python_bfs(graph.next, [e])[s] if e >= 0 else -1 for s, e in zip(starts, ends)]
    assert optimal_steps(graph.next, starts, ends).tolist() == expected
    score = rng.random((n, 4)) * graph.visible[:, :4]
    by_target = distances_to_score(graph.next, score, 0.8)
    for k in range(4):
        assert by_target[:, k].tolist() == python_bfs(graph.next, np.flatnonzero(score[:, k] > 0.8).tolist())


def test_metrics_on_hand_computed_episodes():
    success = np.array([True, False, True, True])
    steps = np.array([4, 10, 2, 0])
    optimal = np.array([2, 3, 4, 0])
    assert float(success_rate(success)) == pytest.approx(0.75)
    assert float(average_steps(success, steps)) == pytest.approx(2.0)
    assert float(average_path_length(success, steps, 16)) == pytest.approx((4 + 16 + 2 + 0) / 4)
    # SPL: 2/4, 0, 4/max(2,4)=1 (a success shorter than the optimum is capped at 1), 0 steps at the goal = 1
    assert float(spl(success, optimal, steps)) == pytest.approx((0.5 + 0 + 1 + 1) / 4)
    assert float(spl([True], [-1], [3])) == 0.0                     # unreachable goal
    assert np.isnan(average_steps([False, False], [3, 4]))
    metrics = episode_metrics(success, steps, 16, optimal)
    assert set(metrics) == {"SR", "AS", "APL", "SPL"}


def test_optimal_steps_in_blocks_with_upper_bounds(monkeypatch):
    """Blocks of one goal and searches cut at each task's bound give the exact distances; a bound below the
    distance reports the goal as not reached."""
    import aodjax.oracle
    graph = shuffled_random_graph(3, num_positions=25, rewire=0.4)
    rng = np.random.default_rng(3)
    starts, ends = rng.integers(0, graph.num_views, 60), rng.integers(-1, graph.num_views, 60)
    exact = optimal_steps(graph.next, starts, ends)
    assert exact.tolist() == [python_bfs(graph.next, [e])[s] if e >= 0 else -1 for s, e in zip(starts, ends)]
    monkeypatch.setattr(aodjax.oracle, "OPTIMAL_STEPS_ENTRIES", graph.num_views)   # one goal per block
    bound = np.where(exact >= 0, exact + rng.integers(0, 3, exact.size), 5)
    np.testing.assert_array_equal(optimal_steps(graph.next, starts, ends, bound), exact)
    reachable = np.flatnonzero(exact > 0)
    short = exact.copy()
    short[reachable[0]] -= 1
    cut = optimal_steps(graph.next, starts[reachable[:1]], ends[reachable[:1]], short[reachable[:1]])
    assert cut.tolist() == [-1]


def test_optimal_steps_searches_each_connected_part_alone():
    """Two graphs side by side (disconnected): tasks inside either part match the plain BFS over the whole
    graph, and a task whose start lies in the other part is unreachable."""
    a, b = shuffled_random_graph(4, num_positions=12, rewire=0.3), shuffled_random_graph(5, num_positions=9)
    offset = a.num_views
    next_view = np.concatenate([a.next, np.where(b.next >= 0, b.next + offset, -1)])
    rng = np.random.default_rng(4)
    n = next_view.shape[0]
    starts, ends = rng.integers(0, n, 80), rng.integers(-1, n, 80)
    expected = [python_bfs(next_view, [e])[s] if e >= 0 else -1 for s, e in zip(starts, ends)]
    crossing = (starts < offset) != (ends < offset)
    assert any(crossing & (ends >= 0)) and all(np.asarray(expected)[crossing & (ends >= 0)] == -1)
    assert optimal_steps(next_view, starts, ends).tolist() == expected
