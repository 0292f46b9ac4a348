"""The limits of the TAM test rules (aodjax/limits.py) against answers known by hand, a plain-Python search over
every policy, plain-Python BFS and the env itself; the tam_ceilings runner's limit rows and their report lines."""

from collections import deque

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from aodjax import ceilings, limits
from aodjax.actions import BACKWARD, FORWARD, INVERSE, LEFT, NUM_MOVES, RIGHT
from aodjax.agents import dqn, dqn_data
from aodjax.evaluation import steps_to_end, task_target
from aodjax.gmes import graph_gmes, task_pairs
from aodjax.oracle import optimal_steps
from aodjax.results import row
from aodjax.synthetic_graphs import random_graph, scans_graph
from experiments.tam.limits import limit_rows
from experiments.tam.report import _ceiling_lines
from experiments.tam.settings import BEST_POLICY, GMES_WALK, SHORTEST_PATH
from test_views_gmes import corridor_graph

RULES = tuple(limits.DECISION_GRAPHS)


# ------------------------------------------------------------------------------------ plain Python
def allowed_moves(next_view, view, last, rule):
    """The moves a policy of `rule` may take at `view` after move `last` (-1 none), plain Python: argmax any
    possible move; argmax_no_undo the possible ones but the inverse of `last`, unless it is the only one."""
    possible = [a for a in range(NUM_MOVES) if next_view[view][a] >= 0]
    if rule == "argmax" or last < 0:
        return possible
    kept = [a for a in possible if a != INVERSE[last]]
    return kept or possible


def best_by_search(next_view, tasks, budget, rule):
    """The most tasks (start, target, end) one deterministic policy brings home within budget: every policy,
    as a depth-first search that chooses the move of a (view, last move, target) key (last move dropped
    under argmax) the first time a task's walk needs it, staying (an impossible move) included. Each step is
    one move; a task succeeds when a move reaches its end view."""
    def key(view, last, target):
        return (view, target) if rule == "argmax" else (view, last, target)

    def search(i, policy):
        if i == len(tasks):
            return 0
        start, target, end = tasks[i]
        view, last = start, -1
        for _ in range(budget):
            k = key(view, last, target)
            if k not in policy:
                return max(search(i, {**policy, k: move})
                           for move in allowed_moves(next_view, view, last, rule) + [None])
            move = policy[k]
            if move is None:
                break
            view, last = next_view[view][move], move
            if view == end:
                return 1 + search(i + 1, policy)
        return search(i + 1, policy)

    return search(0, {})


def bfs_steps(next_view, start, end, rule):
    """Fewest moves from start to end over (view, last move) under `rule`, plain Python; -1 unreachable."""
    seen, queue = {(start, -1)}, deque([(start, -1, 0)])
    while queue:
        view, last, steps = queue.popleft()
        for move in allowed_moves(next_view, view, last, rule):
            after = next_view[view][move]
            if after == end:
                return steps + 1
            if (after, move) not in seen:
                seen.add((after, move))
                queue.append((after, move, steps + 1))
    return -1


def tiny_random_graph(seed, views=6):
    """`views` views, each move possible with probability 0.4 to a random other view."""
    rng = np.random.default_rng(seed)
    next_view = np.where(rng.random((views, NUM_MOVES)) < 0.4, rng.integers(0, views, (views, NUM_MOVES)), -1)
    next_view[next_view == np.arange(views)[:, None]] = -1
    return next_view.astype(np.int32)


def run(next_view, tasks, budget, rule, **options):
    views, targets, ends = (np.array(c) for c in zip(*tasks))
    graph = limits.DECISION_GRAPHS[rule](next_view)
    (limit,) = limits.best_policies(graph, views, targets, ends, (budget,), int(targets.max()) + 1, gap_tolerance=0.0,
                                    **options)
    return limit


def successes(limit):
    return int((limit.steps <= limit.budget).sum())


# ------------------------------------------------------------------------------------ known answers
def test_a_conflict_at_one_view_lets_one_of_two_tasks_home_and_a_move_of_memory_resolves_it():
    """On a corridor 0-1-2, task 0 -> 2 needs forward at view 1 and task 2 -> 0 backward there: one fixed
    move per (view, target) brings home one of them; with the last move known (forward into 1, or backward)
    both. End states are free: task 0 -> 1 and task 2 -> 1 both end at 1, and both succeed."""
    next_view = corridor_graph(3).next
    conflict = [(0, 0, 2), (2, 0, 0)]
    for options in ({}, {"max_entries": 0}):                       # exact, and the bounds alone
        limit = run(next_view, conflict, 5, "argmax", **options)
        assert successes(limit) == 1 and limit.block_upper.tolist() == [1] and limit.block_exact.all()
    limit = run(next_view, conflict, 5, "argmax_no_undo")
    assert successes(limit) == 2 and limit.block_exact.all()
    assert successes(run(next_view, [(0, 0, 1), (2, 0, 1)], 5, "argmax")) == 2
    # another target is another policy: no conflict
    assert successes(run(next_view, [(0, 0, 2), (2, 1, 0)], 5, "argmax")) == 2


def test_memory_does_not_help_tasks_that_arrive_by_the_same_move():
    """Views 0 and 3 both go forward into view 1, from which task 0 -> 2 needs left and task 3 -> 4 right."""
    next_view = np.full((5, NUM_MOVES), -1, np.int32)
    next_view[0, FORWARD] = next_view[3, FORWARD] = 1
    next_view[1, LEFT], next_view[1, RIGHT] = 2, 4
    for rule in RULES:
        limit = run(next_view, [(0, 0, 2), (3, 0, 4)], 4, rule, max_entries=0)
        assert successes(limit) == 1 and limit.block_upper.tolist() == [1] and limit.block_exact.all()


def test_the_budget_counts_moves_and_a_policy_that_stays_never_arrives():
    """Corridor 0..4: 0 -> 4 takes 4 moves. A view without a possible move strands the tasks that reach it."""
    next_view = corridor_graph(5).next
    assert successes(run(next_view, [(0, 0, 4)], 3, "argmax")) == 0
    assert successes(run(next_view, [(0, 0, 4)], 4, "argmax")) == 1
    dead_end = next_view.copy()
    dead_end[2] = -1
    for rule in RULES:
        limit = run(dead_end, [(0, 0, 4), (0, 1, 2)], 10, rule)
        assert limit.steps.tolist() == [11, 2] and limit.block_exact.all()


# ------------------------------------------------------------------------------ against the search
@pytest.mark.parametrize("rule", RULES)
@pytest.mark.parametrize("seed", range(6))
def test_the_programme_equals_a_search_over_every_policy(rule, seed):
    next_view = tiny_random_graph(seed)
    rng = np.random.default_rng(100 + seed)
    pairs = [(v, k) for v in range(next_view.shape[0]) for k in range(2)]
    chosen = rng.choice(len(pairs), 6, replace=False)
    tasks = [(pairs[c][0], pairs[c][1], int(rng.choice([e for e in range(next_view.shape[0]) if e != pairs[c][0]])))
             for c in chosen]
    for budget in (2, 4):
        expected = best_by_search(next_view.tolist(), tasks, budget, rule)
        # the exact programme on its own, then the whole procedure (with its shortcuts)
        views, targets, ends = (np.array(c) for c in zip(*tasks))
        graph = limits.DECISION_GRAPHS[rule](next_view)
        programme = 0
        for block in limits._blocks(graph, views, targets, ends):
            policy, upper = limits._task_programme(block, budget, None, False, 10 ** 9, 60.0, 0.0)
            found = int((limits._arrivals(block, policy, budget)[0] <= budget).sum())
            assert found == upper
            programme += found
        assert programme == expected
        limit = run(next_view, tasks, budget, rule)
        assert successes(limit) == expected and limit.block_exact.all()


# ------------------------------------------------------------------------------------ random scans
def scan_tasks(seed, num_positions=20):
    graph = random_graph(seed, num_positions=num_positions, headings=12, num_instances=4)
    gmes = graph_gmes(graph)
    views, targets = task_pairs(gmes)
    return graph, views, targets, np.asarray(gmes.end_view)[views, targets]


@pytest.mark.parametrize("rule", RULES)
@pytest.mark.parametrize("seed", [1, 2])
def test_bounds_bracket_the_exact_value_on_small_scans(rule, seed):
    """max_entries=0: no programme, only the greedy policy, reachability and the conflict bound (under
    argmax they leave gaps on these scans at budget 5: the test is not vacuous)."""
    graph, views, targets, ends = scan_tasks(seed)
    decisions = limits.DECISION_GRAPHS[rule](graph.next)
    bracketed = 0
    for budget in (3, 5):
        (exact,) = limits.best_policies(decisions, views, targets, ends, (budget,), graph.num_instances,
                                        gap_tolerance=0.0)
        (bounds,) = limits.best_policies(decisions, views, targets, ends, (budget,), graph.num_instances, max_entries=0,
                                         gap_tolerance=0.0)
        assert exact.block_exact.all()
        np.testing.assert_array_equal(exact.block, bounds.block)
        home_exact, home_bounds = (np.bincount(lim.block, lim.steps <= budget) for lim in (exact, bounds))
        assert (home_bounds <= home_exact).all() and (home_exact <= bounds.block_upper).all()
        assert (bounds.block_exact == (home_bounds == bounds.block_upper)).all()
        shortest = limits.shortest_steps(decisions, views, ends)
        assert (home_exact <= np.bincount(exact.block, (shortest >= 0) & (shortest <= budget))).all()
        bracketed += int((~bounds.block_exact).sum())
    assert bracketed > 0 or rule == "argmax_no_undo"


@pytest.mark.parametrize("rule", RULES)
def test_a_search_stopped_within_the_gap_tolerance_keeps_bounds_that_bracket_the_exact_value(rule):
    graph, views, targets, ends = scan_tasks(1)
    decisions = limits.DECISION_GRAPHS[rule](graph.next)
    (exact,) = limits.best_policies(decisions, views, targets, ends, (5,), graph.num_instances, gap_tolerance=0.0)
    (tolerant,) = limits.best_policies(decisions, views, targets, ends, (5,), graph.num_instances, gap_tolerance=0.5)
    home_exact, home_tolerant = (np.bincount(lim.block, lim.steps <= 5) for lim in (exact, tolerant))
    assert (home_tolerant <= home_exact).all() and (home_exact <= tolerant.block_upper).all()
    assert (home_tolerant >= 0.5 * tolerant.block_upper - 1e-9).all()   # stopped within half the upper bound
    assert (tolerant.block_exact == (home_tolerant == tolerant.block_upper)).all()


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_policy_distances_equal_a_plain_relaxation_over_the_moves_a_policy_leaves(seed):
    """_policy_distances (a BFS of the moves a partial policy leaves) against Bellman-Ford in plain Python:
    a state where the policy is set takes its move, the others any possible one; goal states are 0, more than
    the budget is budget + 1."""
    rng = np.random.default_rng(seed)
    num_states, budget = 40, 6
    heads = rng.integers(0, num_states, (num_states, NUM_MOVES))
    next_state = np.where(rng.random((num_states, NUM_MOVES)) < 0.4, heads, -1)
    policy = np.where(rng.random(num_states) < 0.5, rng.integers(0, NUM_MOVES, num_states), -1)
    goal = rng.random((3, num_states)) < 0.08
    block = limits._Block(tasks=np.zeros(0, int), target=0, states=np.arange(num_states), next=next_state,
                          start=np.zeros(0, int), goal=goal, end=np.zeros(0, int), from_start=None, to_goal=None)
    expected = np.full((3, num_states), budget + 1)
    for e in range(3):
        distance = [0 if goal[e, s] else budget + 1 for s in range(num_states)]
        for _ in range(budget):
            distance = [0 if goal[e, s] else min([budget + 1] + [distance[h] + 1 for a, h in enumerate(next_state[s])
                                                                if h >= 0 and (policy[s] < 0 or policy[s] == a)])
                        for s in range(num_states)]
        expected[e] = np.minimum(distance, budget + 1)
    np.testing.assert_array_equal(limits._policy_distances(block, policy, budget, np.arange(3)), expected)
    np.testing.assert_array_equal(limits._policy_distances(block, policy, budget, np.array([1]))[0], expected[1])


@pytest.mark.parametrize("seed", [0, 1])
def test_shortest_paths_match_plain_bfs_and_group_bounds_add_up(seed):
    graph, views, targets, ends = scan_tasks(seed)
    memoryless = limits.shortest_steps(limits.memoryless_graph(graph.next), views, ends)
    np.testing.assert_array_equal(memoryless, optimal_steps(graph.next, views, ends))
    no_undo = limits.shortest_steps(limits.no_undo_graph(graph.next), views, ends)
    expected = [bfs_steps(graph.next.tolist(), v, e, "argmax_no_undo") for v, e in zip(views, ends)]
    assert no_undo.tolist() == expected and (no_undo >= memoryless).all()
    group = targets % 2                       # two groups of whole blocks (a block is a (scan, target))
    for rule, shortest in (("argmax", memoryless), ("argmax_no_undo", no_undo)):
        assert (shortest >= 0).all()
        (limit,) = limits.best_policies(limits.DECISION_GRAPHS[rule](graph.next), views, targets, ends,
                                        (int(shortest.max()),), graph.num_instances)
        lower, upper = limits.success_bounds(limit, group, 2)
        for g in range(2):
            mine = group == g
            assert lower[g] == (limit.steps[mine] <= limit.budget).mean() <= upper[g] <= 1.0


@pytest.mark.parametrize("rule", RULES)
def test_the_best_policy_runs_in_the_env_as_counted_and_beats_the_gmes_walk(rule):
    """The best policy found, run by the env (aodjax.evaluation) from every task, arrives where and when
    best_policies says (its free states take a move: a task it strands may still arrive there); the GMES walk
    under the same rule is one policy of the rule, so it reaches no more tasks."""
    graph, views, targets, ends = scan_tasks(0)
    decisions = limits.DECISION_GRAPHS[rule](graph.next)
    budget = 4
    (limit,) = limits.best_policies(decisions, views, targets, ends, (budget,), graph.num_instances)
    data, _ = dqn_data.make_data(graph, {}, "box", graph.scan_names, graph.scan_names, normalisation="none")
    assert np.array_equal(np.asarray(data.test_view), views) and np.array_equal(np.asarray(data.test_target), targets)
    table = jnp.asarray(np.maximum(limit.policy, 0))
    memory = NUM_MOVES + 1

    def act(target, key, obs, t):
        state = obs.view if rule == "argmax" else obs.view * memory + obs.past_moves[-1] + 1
        return target, table[state, target], ()

    env_steps = np.asarray(steps_to_end(act, jax.random.key(0), data.env, dqn.Config().env, data.test_view,
                                        data.test_target, budget, task_target))
    home = limit.steps <= budget
    np.testing.assert_array_equal(env_steps[home], limit.steps[home])
    scores = ceilings.gmes_scores(data.env, graph.image_size, graph.boxes)
    walk = ceilings.test_metrics(ceilings.gmes_policy(scores, rule), jax.random.key(0), data, (budget,), 1)
    assert float(walk["SR"][0, 0]) <= home.mean() + 1e-6


def test_decision_graphs_cover_the_test_rules():
    assert RULES == dqn.TEST_POLICIES
    next_view = corridor_graph(3).next
    graph = limits.no_undo_graph(next_view)
    # after forward into view 1, backward (its inverse) is not allowed; at the corridor's end it is the only move
    assert graph.next_state[1 * 7 + FORWARD + 1, BACKWARD] == -1
    assert graph.next_state[2 * 7 + FORWARD + 1, BACKWARD] == 1 * 7 + BACKWARD + 1
    assert graph.start.tolist() == [0, 7, 14]


# ------------------------------------------------------------------------------ runner and report
def test_the_runner_writes_limit_rows_that_bound_each_other_and_the_report_divides_by_the_best_policy():
    graph = scans_graph(720, positions_per_scan=20)                # three disconnected scans
    train, test = list(graph.scan_names[:1]), list(graph.scan_names[1:])
    data, _ = dqn_data.make_data(graph, {}, "box", train, test, normalisation="none")
    assert int(np.asarray(data.test_optimal).max()) <= 100
    agent = dqn.Config(budgets=(3, 100), num_test_groups=len(test))
    rows, info = limit_rows(graph, data, agent, test)

    def sr(method, budget, metric="SR", scan="average", **where):
        (match,) = [r["mean"] for r in rows if r["method"] == method and r["metric"] == metric
                    and r["scan"] == scan and r.get("budget") == budget and all(r[k] == v for k, v in where.items())]
        return match

    for rule in dqn.TEST_POLICIES:
        best = BEST_POLICY[rule]
        assert sr(SHORTEST_PATH, 100, test_policy=rule) == 1.0       # every end state reachable within 100
        for budget in agent.budgets:
            for scan in test + ["average"]:
                assert sr(best, budget, scan=scan, test_policy=rule) <= sr(best, budget, "SR_upper", scan=scan,
                                                                             test_policy=rule)
                assert sr(best, budget, "SR_upper", scan=scan, test_policy=rule) <= sr(
                    SHORTEST_PATH, budget, scan=scan, test_policy=rule) + 1e-6   # (the path's rows: float32)
            assert info[rule][str(budget)]["blocks"] >= info[rule][str(budget)]["exact_blocks"] > 0
    assert sr(SHORTEST_PATH, 3, test_policy="argmax") < 1.0

    doc = {"rows": rows + [row(GMES_WALK, "SR", [0.5], scan="average", budget=b, test_policy=rule)
                           for b in agent.budgets for rule in dqn.TEST_POLICIES],
           "budget": 100, "ceilings": {"rl_state_space": "oracle"}}
    for rule in dqn.TEST_POLICIES:
        header, _, *lines = _ceiling_lines(doc, {}, rule)
        assert header.endswith(f"| SR@100 / {BEST_POLICY[rule]}'s |")
        walk = next(line for line in lines if line.startswith(f"| {GMES_WALK} |"))
        assert walk.endswith(f"| {0.5 / sr(BEST_POLICY[rule], 100, test_policy=rule):.2f} |")
        assert any(line.startswith(f"| {SHORTEST_PATH} |") for line in lines)


def test_a_bracketed_limit_reads_lower_upper_and_bounds_the_ratio_both_ways():
    rows = [row(BEST_POLICY["argmax"], "SR", [0.5], scan="average", budget=100, test_policy="argmax"),
            row(BEST_POLICY["argmax"], "SR_upper", [0.8], scan="average", budget=100, test_policy="argmax"),
            row(SHORTEST_PATH, "SR", [1.0], scan="average", budget=100, test_policy="argmax"),
            row(GMES_WALK, "SR", [0.4], scan="average", budget=100, test_policy="argmax")]
    _, _, *lines = _ceiling_lines({"rows": rows, "budget": 100, "ceilings": {"rl_state_space": "oracle"}}, {},
                                  "argmax")
    best = next(line for line in lines if line.startswith(f"| {BEST_POLICY['argmax']} |"))
    assert "| 0.50-0.80 |" in best
    walk = next(line for line in lines if line.startswith(f"| {GMES_WALK} |"))
    assert walk.endswith("| 0.50-0.80 |")                          # 0.4 / 0.8 .. 0.4 / 0.5
