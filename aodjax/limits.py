"""The limits of a TAM test rule on the view graph: the shortest path to each task's own end state, and the
best fixed policy the rule can run.

A test task is (start view, target, end view). As the env counts it (aodjax.envs.aod, "tam"; TAM paper
Algorithm 1 lines 19-25), every move is a step; a possible move goes to the next view and the task succeeds
when that view is its end view; an impossible move stays, and a deterministic policy that stays once stays
for good. So a task succeeds within a budget B iff the policy's path from its start reaches its end view in
at most B possible moves (the episode ends there: what the policy does at a task's end view is free for the
other tasks that pass it).

Decision graphs (DecisionGraph): the states a test rule's policy decides in, and the moves it may take there.
- "argmax" (memoryless): pi(view, target), a state per view, every possible move (an impossible one only
  fails the tasks that reach it). A network's greedy policy is a function of (view, box), the box of the
  target in the view, so it is one of these.
- "argmax_no_undo" (one move of memory): pi(view, last move, target), a state per (view, last move or
  none at the start), over the moves dqn.test_move allows: possible and not the inverse of the last move,
  unless that is the only possible one (baselines.no_undo_moves). A network's argmax_no_undo policy takes
  the best allowed move of q(view, box), so it is one of these.

Shortest path, end state known (shortest_steps): the fewest moves in the decision graph from a task's
start state to a state of its end view (aodjax.oracle's search). Any policy's path is a path, so it bounds
every policy of the rule.

Best policy (best_policies): the most test tasks one deterministic policy of the decision graph brings to
their own end states within B. A policy is per target and the graph's weakly connected parts (the scans)
share no state, so the problem splits into blocks, one per (part, target), each an integer programme for
scipy.optimize.milp (HiGHS):
- x[u, a] binary, the policy takes move a at state u; sum_a x[u, a] <= 1 (a state on no successful path
  is left free);
- per task i, a flow f_i[u, a] in [0, 1] from its start state to its end view's states, f_i <= x, of value
  y_i in [0, 1] (out - in = y_i at the start, 0 at every other state that is not its end), and
  sum f_i <= B y_i; maximise sum y_i.
It is exact: with x binary every state has at most one move, so a flow leaving the start can only follow the
policy's path; if the path runs into a cycle the flow cannot be conserved unless y_i = 0, and if it reaches
the end view after L moves the flow is y_i on each of them (plus circulations, which only lengthen it), so
y_i > 0 iff L <= B, and then y_i = 1 is best. Only the moves on some path of at most B moves enter task i's
flow: d(start, u) + 1 + d(u', end) <= B for the move u -> u'.

Solving a block: lower bounds are policies found (their tasks brought home, counted by following them),
upper bounds come from relaxations; the steps go from cheap to dear, each only while the best lower bound
falls short of the least upper bound by more than a gap tolerance of it (GAP_TOLERANCE unless asked; where
they meet, the block is exact; a block stopped within the tolerance keeps both bounds):
1. the greedy construction below, against the tasks whose end state is reachable within B;
2. the linear relaxations of the programme with each task's flow restricted to its paths of at most its
   shortest + RESTRICTED_SLACKS moves (restrictions: their policies are policies), rounded;
3. the conflict bound: the programme with each task's flow replaced by the states every path of at most B
   moves of the task passes, with the moves its path may take there (tasks forced through one state that
   need different moves there cannot all succeed), a relaxation;
4. the linear relaxation of the whole programme (its value an upper bound), rounded;
5. the whole programme, HiGHS for at most time_limit seconds or until its incumbent is within the tolerance
   of its dual bound (that bound an upper bound, its incumbent a policy); skipped, with 4, where it has more
   than max_entries nonzeros.
A block left with a gap keeps both bounds and records that it is not exact. Rounding takes at each state
the move of its largest positive x; every policy a programme gives is then refilled (kept on the paths of
the tasks it brings home, the other states filled greedily) and locally searched.

Greedy construction: shortest-path trees per end view under the moves already fixed, the end view whose
tree brings the most new tasks home first, until no tree adds one; local search then routes a failing task
by the path that changes the fewest moves already set, and by its own shortest path, refills, and keeps a
change that brings more tasks home.
"""

from __future__ import annotations

import dataclasses
import itertools
from typing import NamedTuple

import numpy as np
import scipy.sparse
from scipy.optimize import Bounds, LinearConstraint, milp
from scipy.sparse.csgraph import connected_components, dijkstra

from aodjax.actions import INVERSE, NUM_MOVES
from aodjax.oracle import UNREACHABLE, distances_from, distances_to_sets

MAX_ENTRIES = 20_000_000     # nonzeros of a block's programme above which the block gets bounds only
TIME_LIMIT_S = 120.0         # HiGHS' time per block and budget
GAP_TOLERANCE = 0.05         # a block's search stops at a policy within this share of its least upper bound
LOCAL_SEARCH_TRIES = 64      # failing tasks the local search routes per pass
LOCAL_SEARCH_PASSES = 3      # passes of the local search over the failing tasks
RESTRICTED_SLACKS = (2, 4)   # the restricted programmes: each task's paths of at most its shortest + 2, then + 4 moves


class DecisionGraph(NamedTuple):
    """The states a test rule's policy decides in (module docstring)."""
    next_state: np.ndarray   # int32 [S, 6]: state after each move, -1 where the rule does not take it
    view: np.ndarray         # int32 [S]: the view of each state
    start: np.ndarray        # int32 [N]: the state a task that starts at view v begins in


def memoryless_graph(next_view: np.ndarray) -> DecisionGraph:
    """"argmax": a state per view, its possible moves."""
    next_view = np.asarray(next_view, np.int32)
    views = np.arange(next_view.shape[0], dtype=np.int32)
    return DecisionGraph(next_view, views, views)


def no_undo_graph(next_view: np.ndarray) -> DecisionGraph:
    """"argmax_no_undo": state (view v, last move l) = v * 7 + l + 1 (l = -1 at a task's start), the moves
    baselines.no_undo_moves allows there."""
    next_view = np.asarray(next_view, np.int32)
    num_views, memory = next_view.shape[0], NUM_MOVES + 1
    last = np.arange(-1, NUM_MOVES)
    undo = (last[:, None] >= 0) & (np.arange(NUM_MOVES) == INVERSE[np.maximum(last, 0)][:, None])   # [7, 6]
    possible = next_view >= 0
    allowed = possible[:, None, :] & ~undo[None]                                                   # [N, 7, 6]
    allowed = np.where(allowed.any(-1, keepdims=True), allowed, possible[:, None, :])
    after = next_view[:, None, :] * memory + np.arange(NUM_MOVES) + 1
    next_state = np.where(allowed, after, -1).reshape(-1, NUM_MOVES).astype(np.int32)
    views = np.arange(num_views, dtype=np.int32)
    return DecisionGraph(next_state, np.repeat(views, memory), views * memory)


DECISION_GRAPHS = {"argmax": memoryless_graph, "argmax_no_undo": no_undo_graph}   # by dqn.TEST_POLICIES


class PolicyLimit(NamedTuple):
    """The best policy of a decision graph at one budget (best_policies)."""
    budget: int
    policy: np.ndarray        # int32 [S, K]: the move of the best policy found at (state, target), -1 free
    steps: np.ndarray         # int32 [M]: its moves to each task's end state, budget + 1 where it fails
    block: np.ndarray         # int32 [M]: the block (part, target) of each task
    block_upper: np.ndarray   # int64 [num blocks]: upper bound of the tasks one policy brings home there
    block_exact: np.ndarray   # bool [num blocks]: the block's lower bound (its tasks with steps <= budget)
                              # is its upper bound


def success_bounds(limit: PolicyLimit, group: np.ndarray, num_groups: int) -> tuple[np.ndarray, np.ndarray]:
    """(lower, upper) SR of each task group [G] (a group holds whole blocks, as a test scan does): lower
    from the best policy found, upper from the blocks' upper bounds."""
    group = np.asarray(group)
    tasks = np.bincount(group, minlength=num_groups)
    lower = np.bincount(group, limit.steps <= limit.budget, minlength=num_groups)
    block_group = np.zeros(limit.block_upper.shape[0], np.int64)
    block_group[limit.block] = group
    if (block_group[limit.block] != group).any():
        raise ValueError("success_bounds: a block's tasks lie in more than one group (a group must be whole "
                         "parts of the graph, as a test scan is)")
    upper = np.bincount(block_group, limit.block_upper, minlength=num_groups)
    return lower / tasks, upper / tasks


# ------------------------------------------------------------------------------------------- blocks
@dataclasses.dataclass(frozen=True)
class _Block:
    """One (part, target): its tasks, the part's states with local indices, and the search distances."""
    tasks: np.ndarray        # int [T]: indices into the task arrays
    target: int
    states: np.ndarray       # int [S_b]: the decision graph's states of the part
    next: np.ndarray         # int32 [S_b, 6]: local next state, -1 none
    start: np.ndarray        # int [T]: local start state
    goal: np.ndarray         # bool [E, S_b]: the states of each distinct end view of the block
    end: np.ndarray          # int [T]: each task's row of goal
    from_start: np.ndarray   # int32 [T, S_b]: fewest moves from the task's start, -1 unreachable
    to_goal: np.ndarray      # int32 [E, S_b]: fewest moves to the end view's states, -1 unreachable

    def shortest(self) -> np.ndarray:
        return self.to_goal[self.end, self.start]


def _parts(graph: DecisionGraph) -> np.ndarray:
    """int [S]: the weakly connected part of each state."""
    before, move = np.nonzero(graph.next_state >= 0)
    size = graph.next_state.shape[0]
    moves = scipy.sparse.csr_matrix((np.ones(before.size), (before, graph.next_state[before, move])), (size, size))
    return connected_components(moves, directed=True, connection="weak")[1]


def _blocks(graph: DecisionGraph, task_view, task_target, task_end, with_start_distances: bool = True):
    """The blocks of the tasks, one (part, target) at a time."""
    task_view, task_target, task_end = (np.asarray(t, np.int64) for t in (task_view, task_target, task_end))
    part = _parts(graph)
    start_state = graph.start[task_view]
    task_part = part[start_state]
    order = np.argsort(part, kind="stable")
    bounds = np.searchsorted(part[order], np.arange(part.max() + 2))
    for p in np.unique(task_part):
        states = order[bounds[p]:bounds[p + 1]]
        local = np.full(graph.next_state.shape[0], -1, np.int64)
        local[states] = np.arange(states.size)
        rows = graph.next_state[states]
        next_local = np.where(rows >= 0, local[np.maximum(rows, 0)], -1).astype(np.int32)
        views = graph.view[states]
        in_part = np.flatnonzero(task_part == p)
        for target in np.unique(task_target[in_part]):
            tasks = in_part[task_target[in_part] == target]
            ends, end = np.unique(task_end[tasks], return_inverse=True)
            goal = views[None, :] == ends[:, None]
            start = local[start_state[tasks]]
            from_start = (distances_from(next_local, start) if with_start_distances
                          else np.zeros((tasks.size, 0), np.int32))
            yield _Block(tasks, int(target), states, next_local, start, goal, end.ravel(), from_start,
                         distances_to_sets(next_local, goal))


def shortest_steps(graph: DecisionGraph, task_view, task_end) -> np.ndarray:
    """int32 [M]: fewest moves of the decision graph from each task's start to its end view, -1 unreachable
    ("shortest path, end state known")."""
    steps = np.full(np.shape(task_view), UNREACHABLE, np.int32)
    for block in _blocks(graph, task_view, np.zeros_like(task_view), task_end, with_start_distances=False):
        steps[block.tasks] = block.shortest()
    return steps


# ------------------------------------------------------------------------------------ policy paths
def _arrivals(block: _Block, policy: np.ndarray, budget: int) -> tuple[np.ndarray, np.ndarray]:
    """(steps [T]: moves of `policy` (local [S_b], -1 = stay) to each task's end, budget + 1 where it does not
    arrive within budget; on_path [T, S_b]: the states each successful task leaves on its way)."""
    count = block.tasks.size
    state = block.start.copy()
    steps = np.full(count, budget + 1, np.int32)
    visited = np.zeros((count, block.next.shape[0]), bool)
    running = np.ones(count, bool)
    for t in range(1, budget + 1):
        visited[running, state[running]] = True
        move = policy[state]
        after = np.where(move >= 0, block.next[state, np.maximum(move, 0)], -1)
        running &= after >= 0
        state = np.where(running, after, state)
        arrived = running & block.goal[block.end, state]
        steps[arrived] = t
        running &= ~arrived
        if not running.any():
            break
    visited[steps > budget] = False
    return steps, visited


def _policy_distances(block: _Block, policy: np.ndarray, budget: int, ends: np.ndarray) -> np.ndarray:
    """int [len(ends), S_b]: fewest moves to the states of the end views `ends` (rows of block.goal) when the
    states where `policy` is set take its move and the others any move; budget + 1 for more than budget."""
    taken = (block.next >= 0) & ((policy < 0)[:, None] | (np.arange(NUM_MOVES) == policy[:, None]))
    distance = distances_to_sets(np.where(taken, block.next, -1), block.goal[ends])
    return np.where((distance >= 0) & (distance <= budget), distance, budget + 1)


def _greedy(block: _Block, policy: np.ndarray, budget: int) -> np.ndarray:
    """Fill the free states of `policy` by shortest-path trees to one end view at a time, the one that brings
    the most tasks home first; the tasks `policy` brings home stay home. Fixing moves only lengthens the
    distances, so an end view's count of tasks its tree would bring home only falls: each round recounts the
    end view with the best count so far, and takes it if it still leads (lazy greedy)."""
    policy = policy.copy()
    steps = _arrivals(block, policy, budget)[0]
    distance = _policy_distances(block, policy, budget, np.arange(block.goal.shape[0]))
    reach = (steps > budget) & (distance[block.end, block.start] <= budget)
    gain = np.bincount(block.end[reach], minlength=block.goal.shape[0])
    while gain.max() > 0:
        best = int(np.argmax(gain))
        distance = _policy_distances(block, policy, budget, np.array([best]))[0]
        newly = np.flatnonzero((steps > budget) & (block.end == best) & (distance[block.start] <= budget))
        gain[best] = newly.size
        if newly.size < gain.max():
            continue
        for i in newly:
            _follow(block, policy, distance, block.start[i], best, budget, override=False)
        steps = _arrivals(block, policy, budget)[0]
        gain[best] = 0
    return policy


def _follow(block: _Block, policy: np.ndarray, distance: np.ndarray, state: int, end: int, budget: int,
            override: bool) -> None:
    """Walk from `state` down `distance` (to end view row `end`), setting the policy's move where it is free
    (or everywhere, with override) to the first move that goes one closer."""
    for _ in range(budget):
        if block.goal[end, state]:
            return
        if policy[state] < 0 or override:
            heads = block.next[state]
            closer = (heads >= 0) & (distance[np.maximum(heads, 0)] == distance[state] - 1)
            policy[state] = np.argmax(closer)
        state = block.next[state, policy[state]]


def _refill(block: _Block, policy: np.ndarray, budget: int) -> np.ndarray:
    """`policy` kept on the paths of the tasks it brings home, its other states filled greedily."""
    on_path = _arrivals(block, policy, budget)[1].any(0)
    return _greedy(block, np.where(on_path, policy, -1), budget)


def _home(block: _Block, policy: np.ndarray, budget: int) -> int:
    return int((_arrivals(block, policy, budget)[0] <= budget).sum())


def _least_change_route(block: _Block, policy: np.ndarray, i: int, budget: int) -> np.ndarray | None:
    """`policy` with task i's moves set along the path to its end view that changes the fewest moves
    `policy` has set, the shortest such (Dijkstra, a change weighing more than any budget of moves); None
    where that path is longer than budget."""
    num_states = block.next.shape[0]
    goal = block.goal[block.end[i]]
    state, move = np.nonzero((block.next >= 0) & ~goal[:, None])
    head = block.next[state, move]
    change = (policy[state] >= 0) & (policy[state] != move)
    ends = np.flatnonzero(goal)                                          # each joined to a sink, num_states
    edges = scipy.sparse.csr_matrix(
        (np.concatenate([1.0 + (budget + 1) * change, np.full(ends.size, 1e-9)]),
         (np.concatenate([state, ends]), np.concatenate([head, np.full(ends.size, num_states)]))),
        (num_states + 1, num_states + 1))
    distance, before = dijkstra(edges, indices=block.start[i], return_predecessors=True)
    if not np.isfinite(distance[num_states]):
        return None
    path = [before[num_states]]
    while path[-1] != block.start[i]:
        path.append(before[path[-1]])
    if len(path) - 1 > budget:
        return None
    routed = policy.copy()
    for after, state in itertools.pairwise(path):                        # the path backwards
        moves = np.flatnonzero(block.next[state] == after)
        routed[state] = policy[state] if policy[state] in moves else moves[0]
    return routed


def _local_search(block: _Block, policy: np.ndarray, budget: int) -> np.ndarray:
    """Route failing tasks (shortest first), each by the path that changes the fewest set moves and by its own
    shortest path, refill, keep what brings more tasks home; up to LOCAL_SEARCH_PASSES passes."""
    best = _home(block, policy, budget)
    shortest = block.shortest()
    for _ in range(LOCAL_SEARCH_PASSES):
        steps = _arrivals(block, policy, budget)[0]
        failing = np.flatnonzero((steps > budget) & (shortest >= 0) & (shortest <= budget))
        improved = False
        for i in failing[np.argsort(shortest[failing], kind="stable")][:LOCAL_SEARCH_TRIES]:
            direct = policy.copy()
            _follow(block, direct, block.to_goal[block.end[i]], block.start[i], block.end[i], budget, override=True)
            for trial in (_least_change_route(block, policy, i, budget), direct):
                if trial is None:
                    continue
                trial = _refill(block, trial, budget)
                count = _home(block, trial, budget)
                if count > best:
                    policy, best, improved = trial, count, True
        if not improved:
            break
    return policy


# -------------------------------------------------------------------------------------- programmes
def _edges(block: _Block, budget: int, within: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(task, state, move) of every move on some path of at most within[task] moves from a task's start to its
    end view, the task's end states excluded (its episode ends there)."""
    heads = block.next
    to_end = block.to_goal[block.end]                                               # [T, S_b]
    after = np.where(heads >= 0, to_end[:, np.maximum(heads, 0)], -1)              # [T, S_b, 6]
    inside = ((heads >= 0)[None] & (after >= 0) & (block.from_start >= 0)[..., None]
              & ~block.goal[block.end][..., None]
              & (block.from_start[..., None] + 1 + after <= within[:, None, None]))
    return np.nonzero(inside)


def _task_programme(block: _Block, budget: int, slack: int | None, relaxed: bool, max_entries: int,
                    time_limit: float, gap: float):
    """The block's integer programme (module docstring): (policy [S_b] or None, upper bound). slack: each
    task's flow only on the moves of its paths of at most (its shortest + slack) moves, a restriction
    whose policies are policies (a lower bound; its upper bound is then no bound: inf); None: all its paths
    of at most budget moves, the exact programme. relaxed: its linear relaxation (x in [0, 1]), whose value
    bounds the exact programme's, and whose policy takes the move of the largest x at each state where
    one is positive. (None, inf) where it has more than max_entries nonzeros."""
    shortest = block.shortest()
    within = np.full(shortest.shape, budget) if slack is None else np.minimum(budget, shortest + slack)
    task, state, move = _edges(block, budget, within)
    flows = task.size
    if 5 * flows > max_entries:
        return None, np.inf
    num_states = block.next.shape[0]
    edge, x_of_flow = np.unique(state * NUM_MOVES + move, return_inverse=True)
    num_x, count = edge.size, block.tasks.size
    f = num_x + np.arange(flows)                                          # column of each flow
    y = num_x + flows + np.arange(count)                                  # column of each task's y
    one_state, x_row = np.unique(edge // NUM_MOVES, return_inverse=True)
    head = block.next[state, move]
    head_open = ~block.goal[block.end[task], head]
    keys = np.concatenate([task * num_states + state, (task * num_states + head)[head_open],
                           np.arange(count) * num_states + block.start])
    node, node_row = np.unique(keys, return_inverse=True)
    first_b, first_c = one_state.size, one_state.size + flows
    first_d = first_c + node.size
    # rows: one move per state | f <= x | conservation at (task, state) | sum f <= budget * y
    rows = np.concatenate([x_row, first_b + np.arange(flows), first_b + np.arange(flows),
                           first_c + node_row, first_d + task, first_d + np.arange(count)])
    cols = np.concatenate([np.arange(num_x), f, x_of_flow, f, f[head_open], y, f, y])
    values = np.concatenate([np.ones(num_x), np.ones(flows), -np.ones(flows), np.ones(flows),
                             -np.ones(int(head_open.sum())), -np.ones(count), np.ones(flows),
                             np.full(count, -float(budget))])
    lower = np.concatenate([np.full(first_b + flows, -np.inf), np.zeros(node.size), np.full(count, -np.inf)])
    upper = np.concatenate([np.ones(first_b), np.zeros(flows + node.size + count)])
    cost = np.concatenate([np.zeros(num_x + flows), -np.ones(count)])
    integrality = np.concatenate([np.full(num_x, 0 if relaxed else 1), np.zeros(flows + count)])
    result = _solve(cost, integrality, rows, cols, values, lower, upper, time_limit, gap)
    policy = None
    if result.x is not None:
        # per state, the move of its largest x (ties: the first move), where that x is positive
        x = np.zeros((num_states, NUM_MOVES))
        x[edge // NUM_MOVES, edge % NUM_MOVES] = result.x[:num_x]
        policy = np.where(x.max(1) > 1e-6, np.argmax(x, 1), -1).astype(np.int32)
    return policy, (_upper_from(result) if slack is None else np.inf)


def _solve(cost, integrality, rows, cols, values, lower, upper, time_limit, gap):
    """HiGHS on min cost @ v, lower <= A v <= upper (A from its entries), 0 <= v <= 1, stopped after time_limit
    seconds or at an incumbent within the relative gap of its dual bound."""
    matrix = scipy.sparse.csr_matrix((values, (rows, cols)), (lower.size, cost.size))
    return milp(cost, integrality=integrality, bounds=Bounds(0, 1),
                constraints=LinearConstraint(matrix, lower, upper),
                options={"time_limit": time_limit, "mip_rel_gap": gap})


def _upper_from(result) -> float:
    """The most tasks a programme that minimises minus its tasks can bring home, by HiGHS' dual bound."""
    bound = result.mip_dual_bound if result.mip_dual_bound is not None else result.fun
    return np.inf if bound is None or not np.isfinite(bound) else np.floor(-bound + 1e-6)


def _forced(block: _Block, i: int, budget: int) -> list[tuple[int, np.ndarray]]:
    """The states every path of at most budget moves of task i passes (its start, and the states of one
    shortest path that no other such path avoids), each with the moves the policy's path may take there:
    those that leave at most the budget to the end, the start's own moves included, and none back to the
    start (a deterministic path that returns to its start loops)."""
    end, start = block.end[i], block.start[i]
    to_end = block.to_goal[end]
    path, state = [], start
    while not block.goal[end, state]:
        path.append(state)
        heads = block.next[state]
        state = heads[np.argmax((heads >= 0) & (to_end[np.maximum(heads, 0)] == to_end[state] - 1))]
    forced = [start]
    for state in path[1:]:
        cut = block.next.copy()
        cut[state] = -1                                     # a path through `state` stops there
        around = distances_to_sets(cut, block.goal[end:end + 1])[0, start]
        if around < 0 or around > budget:
            forced.append(state)
    out = []
    for state in forced:
        heads = block.next[state]
        after = np.where(heads >= 0, to_end[np.maximum(heads, 0)], -1)
        # a move back to the start would make the policy's path a cycle
        out.append((state, np.flatnonzero((after >= 0) & (block.from_start[i, state] + 1 + after <= budget)
                                          & (heads != start))))
    return out


def _conflict_bound(block: _Block, budget: int, time_limit: float, gap: float) -> float:
    """The most tasks a policy can bring home if only its moves at the tasks' forced states mattered (a
    relaxation of the block's programme, so an upper bound)."""
    shortest = block.shortest()
    feasible = np.flatnonzero((shortest >= 0) & (shortest <= budget))
    forced = [(k, state, moves) for k, i in enumerate(feasible) for state, moves in _forced(block, i, budget)]
    need = np.array([(k, state, move) for k, state, moves in forced for move in moves], np.int64).reshape(-1, 3)
    edge, x_of_need = np.unique(need[:, 1] * NUM_MOVES + need[:, 2], return_inverse=True)
    x_row = np.unique(edge // NUM_MOVES, return_inverse=True)[1]
    pair_of_need = np.repeat(np.arange(len(forced)), [moves.size for _, _, moves in forced])
    pair_task = np.array([k for k, _, _ in forced], np.int64)
    num_x, first = edge.size, int(x_row.max(initial=-1)) + 1
    # rows: one move per state | y_k <= the moves allowed to task k at each of its forced states
    rows = np.concatenate([x_row, first + np.arange(len(forced)), first + pair_of_need])
    cols = np.concatenate([np.arange(num_x), num_x + pair_task, x_of_need])
    values = np.concatenate([np.ones(num_x), np.ones(len(forced)), -np.ones(need.shape[0])])
    lower = np.full(first + len(forced), -np.inf)
    upper = np.concatenate([np.ones(first), np.zeros(len(forced))])
    cost = np.concatenate([np.zeros(num_x), -np.ones(feasible.size)])
    integrality = np.concatenate([np.ones(num_x), np.zeros(feasible.size)])
    return _upper_from(_solve(cost, integrality, rows, cols, values, lower, upper, time_limit, gap))


def _block_limit(block: _Block, budget: int, start: np.ndarray, max_entries: int, time_limit: float,
                 gap: float) -> tuple[np.ndarray, np.ndarray, int]:
    """(policy [S_b], steps [T], upper bound) of one block at one budget (the module docstring's steps),
    from the policy `start` (the block's at a smaller budget: its tasks stay home)."""
    shortest = block.shortest()
    upper = int(((shortest >= 0) & (shortest <= budget)).sum())
    policy = _local_search(block, _greedy(block, start, budget), budget)
    found = _home(block, policy, budget)
    steps = (*(lambda slack=slack: _task_programme(block, budget, slack, True, max_entries, time_limit, gap)
               for slack in RESTRICTED_SLACKS),
             lambda: (None, _conflict_bound(block, budget, time_limit, gap)),
             lambda: _task_programme(block, budget, None, True, max_entries, time_limit, gap),
             lambda: _task_programme(block, budget, None, False, max_entries, time_limit, gap))
    for step in steps:
        if found >= upper - gap * upper:
            break
        candidate, candidate_upper = step()
        upper = min(upper, candidate_upper)
        if candidate is not None:
            candidate = _local_search(block, _refill(block, candidate, budget), budget)
            count = _home(block, candidate, budget)
            if count > found:
                policy, found = candidate, count
    return policy, _arrivals(block, policy, budget)[0], int(max(upper, found))


def best_policies(graph: DecisionGraph, task_view, task_target, task_end, budgets, num_targets: int,
                  max_entries: int = MAX_ENTRIES, time_limit: float = TIME_LIMIT_S,
                  gap_tolerance: float = GAP_TOLERANCE) -> tuple[PolicyLimit, ...]:
    """The best policy of `graph` for the tasks (start view, target, end view) at each budget (module
    docstring): per block, exact where the programme is small enough and HiGHS finishes within time_limit
    seconds, else a policy within gap_tolerance of the least upper bound found, or bounds (0: search until
    exact or out of steps)."""
    budgets = tuple(int(b) for b in budgets)
    count = np.shape(task_view)[0]
    policies = {b: np.full((graph.next_state.shape[0], num_targets), -1, np.int32) for b in budgets}
    steps = {b: np.zeros(count, np.int32) for b in budgets}
    block_of_task = np.zeros(count, np.int32)
    uppers = {b: [] for b in budgets}
    for number, block in enumerate(_blocks(graph, task_view, task_target, task_end)):
        block_of_task[block.tasks] = number
        policy = np.full(block.next.shape[0], -1, np.int32)
        for budget in sorted(budgets):
            policy, block_steps, upper = _block_limit(block, budget, policy, max_entries, time_limit, gap_tolerance)
            policies[budget][block.states, block.target] = policy
            steps[budget][block.tasks] = block_steps
            uppers[budget].append(upper)
    out = []
    for budget in budgets:
        upper = np.asarray(uppers[budget], np.int64)
        lower = np.bincount(block_of_task, steps[budget] <= budget, minlength=upper.size).astype(np.int64)
        out.append(PolicyLimit(budget, policies[budget], steps[budget], block_of_task, upper, lower == upper))
    return tuple(out)
