"""The DQN family and TAM (aodjax/agents/dqn.py) on probe environments with known optimal Q-values,
against hand-computed targets, and against a plain-Python trace of Algorithm 1."""

import dataclasses
import functools

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from aodjax import jax_helpers
from aodjax.actions import BACKWARD, FORWARD, LEFT, NUM_MOVES, RIGHT, ROTATE_CW
from aodjax.agents import baselines, dqn, dqn_data, dqn_network
from aodjax.evaluation import evaluation_metrics
from aodjax.envs import aod
from aodjax.replay import Transition

GAMMA = 0.9
PROBE_VIEWS = 4           # every probe has 4 views and 3 tasks, so one compiled program serves all
VARIANTS = ("DQN", "DDQN", "DQN_dueling", "D3QN", "TAM_literal", "TAM_per_state")
PROBE_CONFIG = dqn.Config(memory_size=500, random_steps=100, learning_starts=100, target_sync=100,
                          chunk_steps=6000, num_chunks=1, num_test_groups=1)


def env_params(next_view, a_max, end_view, starts, max_steps=20) -> aod.EnvParams:
    n = next_view.shape[0]
    return aod.EnvParams(
        next=jnp.asarray(next_view, jnp.int32),
        box=jnp.tile(jnp.asarray([0.5, 0.5, 0.2, 0.2], jnp.float32), (n, 1, 1)),
        visible=jnp.ones((n, 1), bool), score=jnp.zeros((n, 1)), a_max=jnp.asarray(a_max, jnp.int32),
        end_view=jnp.asarray(end_view, jnp.int32), task_view=jnp.asarray(starts, jnp.int32),
        task_target=jnp.zeros(len(starts), jnp.int32), max_steps=jnp.asarray(max_steps, jnp.int32),
        oda=jnp.asarray(1.0), success_score=jnp.asarray(0.8))


def tam_data(env: aod.EnvParams, features) -> dqn_data.TamData:
    m = env.task_view.shape[0]
    return dqn_data.TamData(env=env, features=jnp.asarray(features, jnp.float32), box_shift=jnp.zeros(4),
                       box_scale=jnp.ones(4), test_view=env.task_view,
                       test_target=env.task_target, test_group=jnp.zeros(m, jnp.int32),
                       test_optimal=jnp.ones(m, jnp.int32))


def probe(kind: str):
    """(data, states, Q*[states, 6]) of a probe environment; one-hot view features, one target."""
    next_view = -np.ones((PROBE_VIEWS, NUM_MOVES), np.int32)
    a_max = -np.ones((PROBE_VIEWS, 1), np.int32)
    end_view = -np.ones((PROBE_VIEWS, 1), np.int32)
    if kind == "one view":        # every move impossible: r = -1 forever, episodes only truncated
        starts, states = [0, 0, 0], [0]
        q_star = np.full((1, NUM_MOVES), -1 / (1 - GAMMA))
    elif kind == "two views":     # forward reaches the end state, the rest stay in place
        next_view[0, FORWARD] = end_view[0, 0] = 1
        starts, states = [0, 0, 0], [0]
        q_star = np.full((1, NUM_MOVES), -1 + GAMMA * 1.0)
        q_star[0, FORWARD] = 1.0
    else:                         # a chain 0 - 1 - 2 - 3 (end) by forward / backward, a_max = forward
        for i in range(3):
            next_view[i, FORWARD], next_view[i + 1, BACKWARD] = i + 1, i
        a_max[:, 0], end_view[:3, 0] = FORWARD, 3
        starts = states = [0, 1, 2]
        value = {2: 1.0}
        value[1] = 1 + GAMMA * value[2]
        value[0] = 1 + GAMMA * value[1]
        q_star = np.array([[value[i] if a == FORWARD else
                            -1 + GAMMA * value[i - 1] if a == BACKWARD and i > 0 else
                            -1 + GAMMA * value[i] for a in range(NUM_MOVES)] for i in states])
    data = tam_data(env_params(next_view, a_max, end_view, starts), np.eye(PROBE_VIEWS))
    return data, np.asarray(states), q_star


@functools.cache
def probe_train():
    return jax.jit(jax.vmap(dqn.make_train(PROBE_CONFIG).train, in_axes=(0, 0, None)))


@pytest.mark.parametrize("kind", ["one view", "two views", "chain"])
def test_every_variant_converges_on_the_probe(kind):
    data, states, q_star = probe(kind)
    hparams = jax.tree.map(lambda *x: jnp.stack(x), *[dqn.hparams_for(m, epsilon=0.5) for m in VARIANTS])
    state, metrics = probe_train()(jax.random.split(jax.random.key(0), len(VARIANTS)), hparams, data)
    q = jax.vmap(lambda params, dueling: dqn_network.q_values(
        params, data.features[states], data.env.box[states, 0], dueling))(state.params, hparams.dueling)
    error = np.abs(np.asarray(q) - q_star[None])
    tolerance = 0.1 + 0.06 * np.abs(q_star)
    for variant, e in zip(VARIANTS, error):
        assert (e <= tolerance).all(), f"{variant} on {kind}: |Q - Q*| = {e.round(3)}"
    assert np.isfinite(np.asarray(metrics["loss"])).all()


def test_double_q_and_plain_targets_by_hand():
    q_next_target = jnp.array([[1.0, 5.0, 2.0], [0.5, -1.0, 3.0]])
    q_next_online = jnp.array([[3.0, 0.0, 1.0], [0.0, 4.0, 1.0]])
    reward = jnp.array([1.0, -1.0])
    terminated = jnp.array([False, True])
    plain = dqn.td_target(reward, terminated, q_next_target, q_next_online, 0.9, False)
    double = dqn.td_target(reward, terminated, q_next_target, q_next_online, 0.9, True)
    np.testing.assert_allclose(plain, [1 + 0.9 * 5.0, -1.0])    # max_a Q_t(s', a); none after the end
    np.testing.assert_allclose(double, [1 + 0.9 * 1.0, -1.0])   # Q_t(s', argmax_a Q_e(s', a)) = Q_t(s', 0)


def test_dueling_head_by_hand():
    params = dqn_network.init_network(jax.random.key(3), 5, 8)
    feature, box = jnp.arange(5.0) / 5, jnp.array([0.5, 0.4, 0.1, 0.2])
    kernel = np.concatenate([params["hidden"]["feature_kernel"].T, params["hidden"]["box_kernel"]])
    hidden = np.maximum(np.concatenate([feature, box]) @ kernel + params["hidden"]["bias"], 0)
    advantage = hidden @ params["advantage"]["kernel"] + params["advantage"]["bias"]
    value = hidden @ params["value"]["kernel"] + params["value"]["bias"]
    np.testing.assert_allclose(dqn_network.q_values(params, feature, box, False), advantage, rtol=1e-5)
    np.testing.assert_allclose(dqn_network.q_values(params, feature, box, True),
                               value + advantage - advantage.mean(), rtol=1e-5, atol=1e-6)


# -------------------------------------------------------------------- Algorithm 1, step by step
TRACE_GRAPH = np.array([   # 5 views; view 4 is the end state of every task; -1 = impossible
    # cw ccw left right fwd back
    [1, -1, -1, 2, -1, -1],
    [-1, 0, -1, -1, 3, -1],
    [-1, -1, 0, -1, 3, 1],
    [-1, 2, -1, -1, 4, 1],
    [-1, -1, -1, -1, -1, 3],
], np.int32)
TRACE_A_MAX = np.array([RIGHT, FORWARD, FORWARD, FORWARD, BACKWARD], np.int32)


def algorithm1_step(view, action_list, continue_search, action, greedy, reading, end, truncated):
    """Plain Python, Algorithm 1 lines 16-38 for one step; `action` is what the agent took, checked
    against what the algorithm allows; `truncated`: the step cap ends the episode. Returns the next
    view, reward, done and the memory."""
    if reading != "none" and continue_search and action_list:                  # lines 16-18
        assert action in action_list, (action, action_list)
    else:
        assert action == greedy[view], (action, greedy[view])                  # line 12, epsilon = 0
    after = TRACE_GRAPH[view, action]                                           # line 19
    done = False
    if after == -1:                                                             # lines 20-22
        continue_search, after, reward = True, view, -1.0
    elif after == end:                                                          # lines 24-25
        done, reward = True, 1.0
    else:                                                                       # line 27
        continue_search, reward = True, (1.0 if action == TRACE_A_MAX[view] else -1.0)
    if continue_search and action in action_list:                               # lines 36-38
        action_list = [a for a in action_list if a != action]
    if done or truncated or (reading == "per_state" and after != view):        # lines 7-9 / per_state
        action_list, continue_search = list(range(NUM_MOVES)), False
    return after, reward, done, action_list, continue_search


TRACE_CONFIG = dqn.Config(random_steps=0, learning_starts=1, memory_size=64, num_test_groups=1)
TRACE_MAX_STEPS = 12


@functools.cache
def trace_functions():
    trainer = dqn.make_train(TRACE_CONFIG)
    step = jax.jit(lambda s, h, d: dqn.interact(s, h, d, TRACE_CONFIG))
    return jax.jit(trainer.init), step, jax.jit(trainer.evaluate)


def trace_data() -> dqn_data.TamData:
    env = env_params(TRACE_GRAPH, TRACE_A_MAX[:, None], np.full((5, 1), 4), [0, 1, 2, 3], TRACE_MAX_STEPS)
    return tam_data(env, jax.random.normal(jax.random.key(7), (5, 6)))


@pytest.mark.parametrize("reading", ["literal", "per_state", "none"])
def test_action_memory_follows_algorithm_1(reading):
    data = trace_data()
    env = data.env
    memory = {"none": dqn.MEMORY_NONE, **dqn.READINGS}[reading]
    hparams = dqn.hparams_for("DQN", epsilon=0.0, action_memory=memory)
    init, step, _ = trace_functions()
    state = init(jax.random.key(1), hparams, data)
    greedy = np.asarray(jnp.argmax(dqn_network.q_values(state.params, data.features, env.box[:, 0], False), -1))
    view = int(state.obs.view)
    action_list = np.flatnonzero(np.asarray(state.action_list)).tolist()
    continue_search = bool(state.continue_search)
    from_list_steps = episodes = 0
    for _ in range(150):
        before = state
        state = step(state, hparams, data)
        slot = (int(state.replay.writes) - 1) % TRACE_CONFIG.memory_size
        action = int(state.replay.data.action[slot])
        from_list_steps += reading != "none" and continue_search and bool(action_list)
        truncated = int(before.env_state.steps) + 1 >= TRACE_MAX_STEPS
        after, reward, done, action_list, continue_search = algorithm1_step(
            view, action_list, continue_search, action, greedy, reading, 4, truncated)
        assert int(before.obs.view) == view
        assert int(state.replay.data.next_view[slot]) == after
        assert float(state.replay.data.reward[slot]) == reward
        assert bool(state.replay.data.terminated[slot]) == done
        assert np.flatnonzero(np.asarray(state.action_list)).tolist() == action_list
        assert bool(state.continue_search) == continue_search
        episodes += done or truncated
        view = int(state.obs.view) if done or truncated else after   # a new episode: a task drawn by reset
    assert episodes >= 5
    assert from_list_steps > 20 if reading != "none" else from_list_steps == 0


# ----------------------------------------------------------------------------- seeds and vmap
def test_vmap_over_two_seeds_equals_two_single_runs():
    env = env_params(TRACE_GRAPH, TRACE_A_MAX[:, None], np.full((5, 1), 4), [0, 1, 2, 3], max_steps=30)
    data = tam_data(env, np.random.default_rng(0).normal(size=(5, 6)))
    trainer = dqn.make_train(dqn.Config(memory_size=200, random_steps=20, learning_starts=100, target_sync=50,
                                        chunk_steps=50, num_chunks=2, num_test_groups=1))
    hparams = dqn.hparams_for("TAM")
    keys = jax.random.split(jax.random.key(42), 2)
    batched = jax.jit(jax.vmap(trainer.train, in_axes=(0, None, None)))(keys, hparams, data)
    single = jax.jit(trainer.train)
    for i in range(2):
        state, metrics = single(keys[i], hparams, data)
        jax.tree.map(lambda b, s: np.testing.assert_allclose(b[i], s, rtol=2e-5, atol=1e-6),
                     (batched[0].params, batched[1]), (state.params, metrics))
        np.testing.assert_array_equal(batched[0].replay.data.action[i], state.replay.data.action)


def test_two_seeds_start_from_different_parameters():
    init, _, _ = trace_functions()
    hparams = dqn.hparams_for("TAM")
    first, second = (init(jax.random.key(seed), hparams, trace_data()).params for seed in (0, 1))
    for a, b in zip(jax.tree.leaves(first), jax.tree.leaves(second)):
        assert a.shape == b.shape and (not np.allclose(a, b) or not np.any(a))   # biases start at zero


def test_evaluate_reports_per_group_and_budget():
    init, _, evaluate = trace_functions()
    data, hparams = trace_data(), dqn.hparams_for("DQN")
    result = evaluate(init(jax.random.key(0), hparams, data), hparams, data)
    assert result["SR"].shape == (1, 3) and result["AS"].shape == (1, 3) and result["SPL"].shape == (1, 3)
    sr = np.asarray(result["SR"])[0]
    assert ((0 <= sr) & (sr <= 1)).all() and (np.diff(sr) >= 0).all()   # larger budgets never lose


def test_evaluation_metrics_by_hand():
    steps = jnp.array([3, 101, 30, 10])       # 101 = not within the budget of 100
    optimal = jnp.array([2, 4, 10, 10])
    group = jnp.array([0, 0, 1, 1])
    result = evaluation_metrics(steps, optimal, group, 2, (25, 100))
    np.testing.assert_allclose(result["SR"], [[0.5, 0.5], [0.5, 1.0]])
    np.testing.assert_allclose(result["AS"], [[3, 3], [10, 20]])
    np.testing.assert_allclose(result["SPL"], [[2 / 3 / 2, 2 / 3 / 2], [0.5, (10 / 30 + 1) / 2]], rtol=1e-6)
    np.testing.assert_allclose(result["optimal_AS"], [3, 10])
    assert ROTATE_CW == 0 and LEFT == 2   # the move order the trace graph is written in


def test_balanced_normalisation_gives_box_and_feature_equal_variance_from_training_views():
    rng = np.random.default_rng(0)
    features = rng.normal(3.0, 5.0, (40, 512)).astype(np.float32)
    features[30:] += 100.0                                 # held-out views: must not move the statistics
    boxes = rng.uniform(0.0, 0.3, (25, 4)).astype(np.float32)
    train_views = np.arange(30)
    scaled, shift, scale = dqn_data.normalise_state(features, train_views, boxes, "balanced")
    np.testing.assert_allclose(scaled[train_views].var(0).sum(), 1.0, rtol=1e-3)
    np.testing.assert_allclose((((boxes - shift) * scale) ** 2).mean(0).sum(), 1.0, rtol=1e-3)
    assert scaled[30:].mean() > 0.5     # (100 / 5) / sqrt(512) = 0.88 with training statistics, 0.07 with all
    plain, shift, scale = dqn_data.normalise_state(features, train_views, boxes, "none")
    np.testing.assert_array_equal(plain, features)
    np.testing.assert_array_equal(scale, np.ones(4))
    per_dimension, _, scale = dqn_data.normalise_state(features, train_views, boxes, "per_dimension")
    np.testing.assert_allclose(per_dimension[train_views].std(0), 1.0, rtol=1e-3)
    np.testing.assert_array_equal(scale, np.ones(4))


def q_table_network(table: np.ndarray) -> dict:
    """Network parameters whose Q-values on one-hot view features are table[view] (hidden = the one-hot)."""
    views = table.shape[0]
    return {"hidden": {"feature_kernel": jnp.eye(views), "box_kernel": jnp.zeros((4, views)), "bias": jnp.zeros(views)},
            "advantage": {"kernel": jnp.asarray(table, jnp.float32), "bias": jnp.zeros(NUM_MOVES)},
            "value": {"kernel": jnp.zeros((views, 1)), "bias": jnp.zeros(1)}}


@pytest.mark.parametrize("test_policy, expected_sr", [("argmax", 0.0), ("argmax_no_undo", 1.0)])
def test_no_undo_test_policy_breaks_the_reciprocating_loop(test_policy, expected_sr):
    # 0 -forward-> 1, 1 -backward-> 0, 1 -right-> 2 (the end state); Q prefers the impossible rotate_cw,
    # then forward at 0, backward then right at 1: plain argmax stays at 0 for ever, no_undo goes 0, 1, 2.
    next_view = -np.ones((3, NUM_MOVES), np.int32)
    next_view[0, FORWARD], next_view[1, BACKWARD], next_view[1, RIGHT] = 1, 0, 2
    table = np.zeros((3, NUM_MOVES), np.float32)
    table[0, FORWARD], table[1, BACKWARD], table[1, RIGHT] = 2.0, 2.0, 1.0
    table[0, ROTATE_CW] = 5.0
    env = env_params(next_view, np.full((3, 1), FORWARD), np.full((3, 1), 2), [0])
    data = tam_data(env, np.eye(3))
    trainer = dqn.make_train(dqn.Config(num_test_groups=1, budgets=(10,), test_policy=test_policy))
    state = trainer.init(jax.random.key(0), dqn.hparams_for("DQN"), data).replace(params=q_table_network(table))
    result = trainer.evaluate(state, dqn.hparams_for("DQN"), data)
    np.testing.assert_allclose(result["SR"], [[expected_sr]])
    if expected_sr:
        np.testing.assert_allclose(result["AS"], [[2.0]])


def test_test_policy_is_checked():
    with pytest.raises(ValueError, match="test_policy"):
        dqn.Config(test_policy="greedy")


def no_undo_reference(mask, last):
    """Plain Python: possible moves except INVERSE[last], all possible moves if that leaves none."""
    inverse = {0: 1, 1: 0, 2: 3, 3: 2, 4: 5, 5: 4}
    allowed = [bool(m) and not (last >= 0 and a == inverse[last]) for a, m in enumerate(mask)]
    return allowed if any(allowed) else [bool(m) for m in mask]


def test_no_undo_moves_and_its_random_floor_against_plain_python():
    rng = np.random.default_rng(0)
    cases = [(rng.random(NUM_MOVES) < 0.5, int(rng.integers(-1, NUM_MOVES))) for _ in range(40)]
    cases += [(np.eye(NUM_MOVES, dtype=bool)[BACKWARD], FORWARD), (np.zeros(NUM_MOVES, bool), LEFT)]
    for mask, last in cases:
        obs = aod.Obs(view=jnp.int32(0), box=jnp.zeros(4), mask=jnp.asarray(mask),
                      past_views=jnp.array([-1, -1, 0]), past_moves=jnp.array([-1, -1, last], jnp.int32))
        allowed = no_undo_reference(mask, last)
        np.testing.assert_array_equal(baselines.no_undo_moves(obs), allowed)
        draws = jax.vmap(lambda k: baselines.random_no_undo_policy(None, k, obs, 0)[1])(
            jax.random.split(jax.random.key(1), 600))
        counts = np.bincount(np.asarray(draws), minlength=NUM_MOVES)
        expected = np.asarray(allowed if any(allowed) else [True] * NUM_MOVES, float)
        expected = 600 * expected / expected.sum()
        assert (counts[expected == 0] == 0).all(), (mask, last, counts)
        assert (np.abs(counts - expected)[expected > 0] < 5 * np.sqrt(expected[expected > 0])).all(), counts


# ------------------------------------------------------------------ the update's shortcuts (where_any)
def test_where_any_matches_where_and_skips_fn_when_no_run_needs_it():
    calls = []

    def doubled(x):
        jax.debug.callback(lambda: calls.append(1))
        return 2 * x

    x, otherwise = jnp.arange(6.0).reshape(3, 2), -jnp.ones((3, 2))
    pick = jax.jit(jax.vmap(lambda p, x, o: jax_helpers.where_any(p, doubled, (x,), o)))
    for pred in ([True, False, True], [False, False, False]):
        calls.clear()
        got = jax.block_until_ready(pick(jnp.asarray(pred), x, otherwise))
        np.testing.assert_array_equal(got, np.where(np.asarray(pred)[:, None], 2 * np.asarray(x), -1.0))
        assert bool(calls) == any(pred)
    single = jax.jit(lambda p: jax_helpers.where_any(p, doubled, (x[0],), otherwise[0]))
    np.testing.assert_array_equal(single(True), 2 * np.asarray(x[0]))
    np.testing.assert_array_equal(single(False), [-1.0, -1.0])
    shared = jax.jit(jax.vmap(lambda o: jax_helpers.where_any(True, doubled, (x[1],), o)))   # only `otherwise` batched
    np.testing.assert_array_equal(shared(otherwise), np.tile(2 * np.asarray(x[1]), (3, 1)))


def test_batch_min_is_the_value_alone_and_the_smallest_under_vmap_unbatched():
    assert int(jax.jit(jax_helpers.batch_min)(jnp.int32(7))) == 7
    x = jnp.asarray([[5, 2], [3, 9], [4, 4]], jnp.int32)
    np.testing.assert_array_equal(jax.jit(jax.vmap(jax_helpers.batch_min))(x), [[3, 2]] * 3)
    # unbatched: a loop whose trip count it sets has one scalar condition for every run of the batch
    trips = jax.vmap(lambda n, c: jax.lax.fori_loop(0, jax_helpers.batch_min(n), lambda i, c: c + 1, c))
    loop, = [eqn for eqn in jax.make_jaxpr(trips)(x[:, 0], x[:, 1]).eqns if eqn.primitive.name == "while"]
    assert loop.params["cond_jaxpr"].jaxpr.outvars[0].aval.shape == ()
    np.testing.assert_array_equal(jax.jit(trips)(x[:, 0], x[:, 1]), [5, 12, 7])


def minibatch_and_networks(key):
    k_batch, k_online, k_target = jax.random.split(key, 3)
    features = jax.random.normal(k_batch, (7, 5))
    keys = jax.random.split(k_batch, 4)
    batch = Transition(view=jax.random.randint(keys[0], (8,), 0, 7), box=jax.random.uniform(keys[1], (8, 4)),
                       action=jax.random.randint(keys[2], (8,), 0, NUM_MOVES), reward=jnp.linspace(-1, 1, 8),
                       next_view=jax.random.randint(keys[3], (8,), 0, 7), next_box=jax.random.uniform(keys[1], (8, 4)),
                       terminated=jnp.arange(8) % 3 == 0)
    env = env_params(-np.ones((7, NUM_MOVES)), np.zeros((7, 1)), -np.ones((7, 1)), [0])
    return tam_data(env, features), batch, dqn_network.init_network(k_online, 5, 16), dqn_network.init_network(k_target, 5, 16)


def test_minibatch_targets_skip_the_online_forward_only_where_it_is_not_used():
    data, batch, online, target = minibatch_and_networks(jax.random.key(5))
    q_next = {name: np.asarray(dqn_network.q_values(p, data.features[batch.next_view], batch.next_box, False))
              for name, p in (("online", online), ("target", target))}
    reward, alive = np.asarray(batch.reward), 1.0 - np.asarray(batch.terminated)
    rows = np.arange(8)
    expected = {False: reward + GAMMA * alive * q_next["target"].max(-1),                          # DQN
                True: reward + GAMMA * alive * q_next["target"][rows, q_next["online"].argmax(-1)]}  # DDQN
    target_embedded = dqn_network.embed_views(target, data.features)
    targets = jax.jit(jax.vmap(dqn.minibatch_targets, in_axes=(None, None, None, None, None, 0)))
    for methods in (("DQN", "DQN"), ("DQN", "DDQN"), ("DDQN", "DDQN")):
        hparams = jax.tree.map(lambda *x: jnp.stack(x), *[dqn.hparams_for(m, gamma=GAMMA) for m in methods])
        got = targets(online, target, target_embedded, batch, data, hparams)
        for row, method in enumerate(methods):
            np.testing.assert_allclose(got[row], expected[method == "DDQN"], rtol=1e-5, atol=1e-6)
    single = jax.jit(dqn.minibatch_targets)(online, target, target_embedded, batch, data,
                                            dqn.hparams_for("DQN", gamma=GAMMA))
    np.testing.assert_allclose(single, expected[False], rtol=1e-5, atol=1e-6)


def test_td_loss_gradient_by_hand():
    # the chain rule through Q = relu(f K^T + box B + b) A + a (no dueling) in NumPy, every parameter
    data, batch, online, _ = minibatch_and_networks(jax.random.key(6))
    target = jnp.linspace(-0.5, 0.5, 8)
    ours = jax.grad(dqn.td_loss)(online, batch, target, data, dqn.hparams_for("DQN"))
    f, box = np.asarray(data.features)[np.asarray(batch.view)], np.asarray(batch.box)
    hidden_params = {k: np.asarray(v) for k, v in online["hidden"].items()}
    head, head_bias = np.asarray(online["advantage"]["kernel"]), np.asarray(online["advantage"]["bias"])
    pre = f @ hidden_params["feature_kernel"].T + box @ hidden_params["box_kernel"] + hidden_params["bias"]
    hidden = np.maximum(pre, 0)
    rows, action = np.arange(8), np.asarray(batch.action)
    d_q = np.zeros((8, NUM_MOVES))
    d_q[rows, action] = 2 * ((hidden @ head + head_bias)[rows, action] - np.asarray(target)) / 8
    d_pre = (d_q @ head.T) * (pre > 0)
    expected = {"hidden": {"feature_kernel": d_pre.T @ f, "box_kernel": box.T @ d_pre, "bias": d_pre.sum(0)},
                "advantage": {"kernel": hidden.T @ d_q, "bias": d_q.sum(0)}}
    for layer, grads in expected.items():
        for name, value in grads.items():
            np.testing.assert_allclose(ours[layer][name], value, rtol=1e-4, atol=1e-6, err_msg=f"{layer}/{name}")
    np.testing.assert_array_equal(ours["value"]["kernel"], 0.0)        # no dueling: the value head is unused


def test_target_network_synced_per_run_at_its_own_step_count():
    # two runs stepping from N_s = 3 and 4 with target_sync 2: after one agent step (N_s 4 and 5) only the
    # first copies theta_e (lines 39-40); five steps under vmap equal each run's own five steps
    config = dqn.Config(memory_size=16, batch_size=4, random_steps=0, learning_starts=4, target_sync=2,
                        num_test_groups=1)
    data = trace_data()
    hparams = dqn.hparams_for("TAM")
    init = jax.vmap(dqn.make_train(config).init, in_axes=(0, None, None))
    state = init(jax.random.split(jax.random.key(0), 2), hparams, data)
    state = state.replace(env_steps=jnp.asarray([3, 4], jnp.int32))
    steps = lambda num_steps: jax.jit(lambda s: dqn.train_steps(s, hparams, data, config, num_steps))  # noqa: E731
    after, _ = jax.vmap(steps(1))(state)
    for leaf_after, leaf_target_before, leaf_target_after in zip(
            jax.tree.leaves(after.params), jax.tree.leaves(state.target_params), jax.tree.leaves(after.target_params)):
        np.testing.assert_array_equal(leaf_target_after[0], leaf_after[0])           # N_s = 4: theta_t <- theta_e
        np.testing.assert_array_equal(leaf_target_after[1], leaf_target_before[1])   # N_s = 5: kept
    np.testing.assert_array_equal(after.target_embedded[1], state.target_embedded[1])
    np.testing.assert_allclose(after.target_embedded[0], np.asarray(data.features) @ np.asarray(
        after.params["hidden"]["feature_kernel"][0]).T, rtol=1e-5, atol=1e-6)    # every view, the new theta_t
    together, log = jax.vmap(steps(5))(state)
    for run in range(2):
        alone, alone_log = steps(5)(jax.tree.map(lambda leaf: leaf[run], state))
        for a, b in zip(jax.tree.leaves((alone, alone_log)), jax.tree.leaves((together, log))):
            if jnp.issubdtype(a.dtype, jax.dtypes.prng_key):
                a, b = jax.random.key_data(a), jax.random.key_data(b)
            np.testing.assert_allclose(a, b[run], rtol=1e-6, atol=1e-7)
    assert log["loss"].shape == (2, 5)


# ------------------------------------------------------------------ schedule and test settings
def test_random_actions_while_n_s_at_most_random_steps_then_greedy():
    config = dqn.Config(random_steps=50, learning_starts=1, memory_size=64, num_test_groups=1)
    data, hparams = trace_data(), dqn.hparams_for("DQN", epsilon=0.0)
    state = jax.jit(dqn.make_train(config).init)(jax.random.key(0), hparams, data)
    greedy = int(jnp.argmax(dqn_network.q_values(state.params, data.features[state.obs.view], state.obs.box, False)))
    select = jax.jit(jax.vmap(lambda key, n_s: dqn.select_action(key, state.replace(env_steps=n_s), hparams,
                                                                  data, config), in_axes=(0, None)))
    keys = jax.random.split(jax.random.key(1), 300)
    at_50, at_51 = np.asarray(select(keys, 50)), np.asarray(select(keys, 51))
    assert set(at_50.tolist()) == set(range(NUM_MOVES))          # line 11: random while N_s <= 200 (here 50)
    assert (at_51 == greedy).all()                                # then greedy (epsilon 0)


def test_nothing_is_learnt_until_n_s_exceeds_learning_starts():
    config = dqn.Config(random_steps=10, learning_starts=40, memory_size=64, chunk_steps=1, num_test_groups=1)
    data, hparams = trace_data(), dqn.hparams_for("TAM")
    trainer = dqn.make_train(config)
    key = jax.random.key(3)
    state = jax.jit(trainer.init)(key, hparams, data)
    initial = dqn_network.init_network(jax.random.split(key, 3)[0], data.features.shape[1], config.hidden)
    assert int(state.env_steps) == 40 and int(state.replay.writes) == 40      # N_s = 1..40 only fill S
    jax.tree.map(np.testing.assert_array_equal, state.params, initial)
    after, _ = jax.jit(trainer.chunk)(state, hparams, data)                   # N_s = 41: one update
    assert not np.array_equal(after.params["hidden"]["feature_kernel"], initial["hidden"]["feature_kernel"])


def test_evaluation_tests_the_configured_network_at_the_test_oda():
    data = trace_data()
    hparams = dqn.hparams_for("DQN")
    assert float(hparams.test_oda) == 1.0 and float(dqn.hparams_for("DQN", oda=0.7).test_oda) == np.float32(0.7)
    init, _, evaluate = trace_functions()
    state = init(jax.random.key(0), hparams, data)
    other = dqn_network.init_network(jax.random.key(9), data.features.shape[1], TRACE_CONFIG.hidden)
    target_config = dataclasses.replace(TRACE_CONFIG, test_network="target")
    by_target = jax.jit(dqn.make_train(target_config).evaluate)(state.replace(target_params=other), hparams, data)
    by_online = evaluate(state.replace(params=other), hparams, data)
    jax.tree.map(np.testing.assert_array_equal, by_target, by_online)
    # the training ODA does not reach the test, test_oda does: with ODA 0 the observed box is never the true one
    trained_noisy = evaluate(state, dqn.hparams_for("DQN", oda=0.0, test_oda=1.0), data)
    jax.tree.map(np.testing.assert_array_equal, trained_noisy, evaluate(state, hparams, data))
    with pytest.raises(ValueError, match="test_network"):
        dqn.Config(test_network="both")
