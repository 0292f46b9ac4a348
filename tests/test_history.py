"""The history AOD agent (aodjax/agents/history.py) and the baselines it is compared with."""

from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from jax.flatten_util import ravel_pytree

from aodjax.actions import BACKWARD, FORWARD, LEFT, RIGHT, ROTATE_CCW, ROTATE_CW
from aodjax import jax_helpers
from aodjax.agents import history as hist
from aodjax.agents import history_data
from aodjax.agents import baselines
from aodjax.agents.baselines import forward_policy, random_policy
from aodjax.config import ConfigError, load_config
from aodjax.envs import aod
from aodjax.graph import ViewGraph
from aodjax.results import row, write_experiment
from experiments.context import RunContext
from experiments.history import report as history_report
from experiments.history import runners as history_runners
from experiments.history.settings import read_settings


def make_graph(next_view: np.ndarray, visible: np.ndarray) -> ViewGraph:
    n, k = visible.shape
    boxes = np.zeros((n, k, 4), np.float32)
    boxes[..., :2], boxes[..., 2:] = 100.0, 200.0
    return ViewGraph(next=np.asarray(next_view, np.int32), boxes=boxes, visible=visible,
                     difficulty=np.where(visible, 2, 0).astype(np.int8), image_size=(384, 216),
                     scan_of_view=np.zeros(n, np.int32), scan_names=("Home_001_1",),
                     image_names=tuple(f"{i:015d}.jpg" for i in range(n)),
                     instance_names=tuple(f"i{j}" for j in range(k)),
                     position=np.zeros((n, 3), np.float32), direction=np.zeros((n, 3), np.float32),
                     cluster=np.arange(n, dtype=np.int32))


def random_graph(seed: int, n: int = 40, k: int = 3):
    rng = np.random.default_rng(seed)
    next_view = rng.integers(0, n, (n, 6))
    next_view[rng.random((n, 6)) < 0.4] = -1
    visible = rng.random((n, k)) < 0.7
    visible[:, 0] = False
    scores = np.where(visible, rng.random((n, k)), 0).astype(np.float32)
    return make_graph(next_view, visible), scores


SMALL = dict(conv_channels=(4, 4), lstm_size=8, embed_size=4, hidden_size=8, batch_episodes=6,
             updates_per_chunk=2, num_chunks=2, eval_len=4)


def small_data(seed=0, map_size=(4, 8)):
    graph, scores = random_graph(seed)
    tasks = history_data.aod_tasks(graph, scores, ["Home_001_1"])
    env = aod.make_env_params(graph, scores, tasks=tasks)
    maps = np.random.default_rng(seed).standard_normal((graph.num_views, *map_size, 16)).astype(np.float16)
    return history_data.make_data(env, maps, tasks)


# ----------------------------------------------------------------------------------- the fillings
def hand_memory(h=3, steps=4):
    """Slots 0..2 = the filling's prefix (embedding 100 + slot), slot 3 + k = time k (embedding k)."""
    embeddings = jnp.asarray([[100.0 + s] for s in range(h)] + [[float(k)] for k in range(steps)])
    moves = jnp.asarray([7, 8, 9] + [k + 1 for k in range(steps)], jnp.int32)  # labels, not real moves
    return hist.Memory(embeddings, moves)


@pytest.mark.parametrize("t, zeros_or_forward, closest", [
    (0, [0, 1, 2], [3, 3, 3]),     # no past at all: the prefix / three copies of the current step
    (1, [1, 2, 3], [3, 3, 3]),     # one real pair (time 0)
    (2, [2, 3, 4], [3, 3, 4]),
    (3, [3, 4, 5], [3, 4, 5]),     # the full window: every filling reads the real history
])
def test_history_window_fillings(t, zeros_or_forward, closest):
    memory = hand_memory()
    for filling, slots in [("zeros", zeros_or_forward), ("forward", zeros_or_forward), ("closest", closest)]:
        embeddings, moves = hist.history_window(memory, jnp.asarray(t), 3, filling)
        np.testing.assert_array_equal(np.asarray(embeddings), np.asarray(memory.embeddings)[slots])
        known = np.asarray(slots) < 3 + t                     # time t's own move is not taken yet
        np.testing.assert_array_equal(np.asarray(moves), np.where(known, np.asarray(memory.moves)[slots], -1))


def test_fictional_history_prefers_forward_and_walks_back():
    # 0 -forward-> 1 -forward-> 2; 3 -rotate_cw-> 0 (0 has no view behind it); 4 isolated.
    next_view = np.full((5, 6), -1, np.int32)
    next_view[0, FORWARD], next_view[1, BACKWARD] = 1, 0
    next_view[1, FORWARD], next_view[2, BACKWARD] = 2, 1
    next_view[1, LEFT], next_view[2, RIGHT] = 2, 1          # forward must win over left
    next_view[3, ROTATE_CW], next_view[0, ROTATE_CCW] = 0, 3
    predecessor = jnp.asarray(history_data.predecessor_table(next_view))
    views, moves = hist.fictional_history(predecessor, 2, 3)
    # oldest first: 1 -backward-> 0 -forward-> 1 -forward-> 2 (backward comes before rotate_cw in the order)
    np.testing.assert_array_equal(views, [1, 0, 1])
    np.testing.assert_array_equal(moves, [BACKWARD, FORWARD, FORWARD])
    views, moves = hist.fictional_history(predecessor, 0, 2)
    np.testing.assert_array_equal(views, [0, 1])             # 0 -forward-> 1 -backward-> 0
    np.testing.assert_array_equal(moves, [FORWARD, BACKWARD])
    views, moves = hist.fictional_history(predecessor, 4, 3)
    np.testing.assert_array_equal(views, [4, 4, 4])          # nothing leads to 4: it stood still
    np.testing.assert_array_equal(moves, [-1, -1, -1])


def plain_python_fictional_history(next_view, view, history_len):
    """Ours2's rule written out: step back over the first move of the paper's order that some view (the
    lowest-numbered) turns into the current one."""
    order = [FORWARD, LEFT, RIGHT, BACKWARD, ROTATE_CW, ROTATE_CCW]
    pairs = []
    for _ in range(history_len):
        found = next(((u, a) for a in order for u in range(len(next_view)) if next_view[u][a] == view), None)
        view, move = found if found is not None else (view, -1)
        pairs.append((view, move))
    return [v for v, _ in reversed(pairs)], [m for _, m in reversed(pairs)]


def test_fictional_history_follows_one_way_edges():
    # 3 -forward-> 0 is one way (0 has no backward move to 3), as real AVD has; 1 -left-> 0 has its inverse
    # 0 -right-> 1. Forward comes first in the order, so the one-way edge wins. 2 and 4 both go right into 5:
    # the lower view, 2, is the predecessor.
    next_view = np.full((6, 6), -1, np.int32)
    next_view[3, FORWARD] = 0
    next_view[1, LEFT], next_view[0, RIGHT] = 0, 1
    next_view[2, ROTATE_CW], next_view[1, ROTATE_CCW] = 1, 2
    next_view[2, RIGHT] = next_view[4, RIGHT] = 5
    predecessor = history_data.predecessor_table(next_view)
    expected = np.full((6, 6), -1)
    for u in range(6):
        for a in range(6):
            v = next_view[u, a]
            if v >= 0 and expected[v, a] < 0:
                expected[v, a] = u
    np.testing.assert_array_equal(predecessor, expected)
    assert predecessor[0, FORWARD] == 3 and predecessor[5, RIGHT] == 2
    for view in range(6):
        views, moves = hist.fictional_history(jnp.asarray(predecessor), view, 4)
        want_views, want_moves = plain_python_fictional_history(next_view, view, 4)
        np.testing.assert_array_equal(views, want_views)
        np.testing.assert_array_equal(moves, want_moves)
    views, moves = hist.fictional_history(jnp.asarray(predecessor), 0, 1)
    assert (int(views[0]), int(moves[0])) == (3, FORWARD)


def test_greedy_evaluation_follows_the_env():
    """Test episodes: views along the graph's moves, the target's score read at each, frozen on success."""
    data = small_data()
    config = hist.Config(method="Ours1", **SMALL)
    trainer = hist.make_train(config)
    state = trainer.init(jax.random.key(0), hist.HParams(), data)
    out = jax.jit(trainer.evaluate)(state, hist.HParams(), data)
    views, scores = np.asarray(out["views"]), np.asarray(out["scores"])
    next_view = np.asarray(data.env.next)
    score_table = np.asarray(data.env.score)
    target = np.asarray(data.eval_target[0])                             # task set 0
    assert views.shape == (target.size, config.eval_len + 1)
    np.testing.assert_array_equal(views[:, 0], data.eval_view[0])
    for m in range(target.size):
        for t in range(config.eval_len):
            if scores[m, t] > 0.8:
                assert views[m, t + 1] == views[m, t]                       # ended: frozen
            else:
                assert views[m, t + 1] in next_view[views[m, t]]            # one possible move
        np.testing.assert_allclose(scores[m], score_table[views[m], target[m]])


@pytest.mark.parametrize("shape", [(2, 4, 6, 3), (2, 4, 4, 3), (3, 2, 2, 4), (1, 1, 3, 2)],
                         ids=["taps 4x6", "one matrix 4x4", "one matrix 2x2", "one matrix 1x3"])
def test_conv5x5_is_a_same_convolution(shape):
    x = jax.random.normal(jax.random.key(1), shape)
    conv = hist.Conv5x5(5)
    params = conv.init(jax.random.key(2), x)
    kernel, bias = params["params"]["kernel"], params["params"]["bias"] + 0.5
    expected = jax.lax.conv_general_dilated(x, kernel, (1, 1), "SAME",
                                            dimension_numbers=("NHWC", "HWIO", "NHWC")) + bias
    got = conv.apply({"params": {"kernel": kernel, "bias": bias}}, x)
    np.testing.assert_allclose(got, expected, rtol=1e-5, atol=1e-5)

    def loss(kernel, apply):
        return jnp.sum(jnp.sin(apply(kernel)))
    grad = jax.grad(loss)(kernel, lambda k: conv.apply({"params": {"kernel": k, "bias": bias}}, x))
    expected_grad = jax.grad(loss)(kernel, lambda k: jax.lax.conv_general_dilated(
        x, k, (1, 1), "SAME", dimension_numbers=("NHWC", "HWIO", "NHWC")) + bias)
    np.testing.assert_allclose(grad, expected_grad, rtol=1e-4, atol=1e-4)


@pytest.mark.parametrize("map_size", [(4, 4), (8, 8)], ids=["both blocks one matrix", "first block taps"])
def test_encoder_matrices_made_once_encode_as_the_kernels_do(map_size):
    """The rollout encodes with encoder_matrices made once per update: the same embeddings as the
    encoder building its matrices itself (None for a block whose map is too large for one)."""
    net = hist.AODNetwork(hist.Config(conv_channels=(4, 6)))
    maps = jax.random.normal(jax.random.key(0), (3,) + map_size + (5,))
    params = net.init(jax.random.key(1), maps[0], jnp.zeros(4), jnp.ones(6, bool), method=hist.AODNetwork.initialize)
    matrices = hist.encoder_matrices(params, map_size)
    assert [m is None for m in matrices] == [map_size[0] * map_size[1] > 25, False]
    np.testing.assert_allclose(net.apply(params, maps, matrices, method=hist.AODNetwork.encode),
                               net.apply(params, maps, method=hist.AODNetwork.encode), rtol=1e-6, atol=1e-6)


@pytest.mark.parametrize("map_size", [(4, 4), (4, 8)], ids=["both blocks one matrix", "first block taps"])
def test_gradient_through_the_shared_matrices_is_the_kernels_gradient(map_size):
    """update makes the convolutions' matrices once, for the rollout and the gradient pass, and takes the
    loss's gradient with respect to them back to the kernels through their VJP: the gradient of the
    encoder that builds its matrices from the kernels itself (Ours2: its fictional views too)."""
    data = history_data.task_set(small_data(1, map_size), 0)
    net = hist.AODNetwork(hist.Config(method="Ours2", **SMALL))
    params = net.init(jax.random.key(0), data.features[0], data.env.box[0, 0], data.env.next[0] >= 0,
                      method=hist.AODNetwork.initialize)
    rng, steps = np.random.default_rng(2), 4
    views = jnp.asarray(rng.integers(0, data.features.shape[0], steps + 1), jnp.int32)
    actions = jnp.asarray(rng.integers(0, 6, steps), jnp.int32)
    boxes = jnp.asarray(rng.random((steps, 4)), jnp.float32)

    def loss(params, matrices):
        memory = hist.begin(net, params, data, steps, views[0], matrices)
        log_probs, entropy = hist.episode_log_probs(net, params, matrices, data, memory, views, actions, boxes)
        return jnp.sum(jnp.sin(3 * log_probs)) + jnp.sum(entropy)

    matrices, matrices_vjp = jax.vjp(lambda p: hist.encoder_matrices(p, map_size), params)
    params_grad, matrix_grads = jax.grad(loss, (0, 1))(params, matrices)
    shared = jax.tree.map(jnp.add, params_grad, matrices_vjp(matrix_grads)[0])
    own = jax.grad(loss)(params, None)
    assert float(jnp.abs(ravel_pytree(own)[0]).max()) > 1e-3
    np.testing.assert_allclose(ravel_pytree(shared)[0], ravel_pytree(own)[0], rtol=1e-4, atol=1e-5)


def test_tap_indicator_against_a_plain_loop():
    height, width = 3, 4
    expected = np.zeros((12, 12, 25))
    for oi in range(height):
        for oj in range(width):
            for i in range(5):
                for j in range(5):
                    pi, pj = oi + i - 2, oj + j - 2
                    if 0 <= pi < height and 0 <= pj < width:
                        expected[pi * width + pj, oi * width + oj, i * 5 + j] = 1
    np.testing.assert_array_equal(jax_helpers.tap_indicator(height, width), expected)


# ----------------------------------------------------------------------------------- the env rules
def plain_python_episode(next_view, scores, target, start, actions, threshold=0.8, max_steps=5):
    """The training strategy of Sec. IV-B written out: replacement forward first, stop on revisit."""
    order = [FORWARD, LEFT, RIGHT, BACKWARD, ROTATE_CW, ROTATE_CCW]
    view, visited, reward, trace = start, {start}, 0.0, [start]
    for t, action in enumerate(actions[:max_steps]):
        if next_view[view][action] < 0:
            action = next(a for a in order if next_view[view][a] >= 0)
        view = int(next_view[view][action])
        trace.append(view)
        score = scores[view][target]
        revisit = view in visited
        visited.add(view)
        last = t == max_steps - 1
        if score > threshold or revisit or last:
            reward = score if (score > threshold or score > scores[start][target]) else 0.0
            return trace, reward
    return trace, reward


def test_replacement_and_revisit_against_plain_python():
    graph, scores = random_graph(3, n=30)
    rng = np.random.default_rng(4)
    env = aod.make_env_params(graph, scores, tasks="labelled", max_steps=5)
    train_env, _ = hist.env_configs(hist.Config(**SMALL))
    step = jax.jit(aod.step, static_argnums=4)
    checked = 0
    for _ in range(40):
        view = int(rng.integers(30))
        target = int(rng.integers(1, 3))
        actions = [int(a) for a in rng.integers(0, 6, 5)]
        if not (graph.next[view] >= 0).any():
            continue
        trace, reward = plain_python_episode(graph.next, scores, target, view, actions)
        obs, state = aod.reset_to(jax.random.key(0), env, train_env, view, target)
        recorded = [view]
        total = 0.0
        for a in actions:
            obs, state, r, terminated, truncated, _ = step(jax.random.key(1), state, a, env, train_env)
            recorded.append(int(state.view))
            total += float(r)
            if terminated or truncated:
                break
        assert recorded == trace, (view, target, actions)
        assert total == pytest.approx(reward)
        checked += 1
    assert checked > 20


def test_forward_policy_replaces_like_the_paper():
    mask = jnp.asarray([True, True, False, True, False, True])      # forward and left impossible
    obs = aod.Obs(jnp.int32(0), jnp.zeros(4), mask, jnp.full(3, -1), jnp.full(3, -1))
    assert int(forward_policy(None, jax.random.key(0), obs, 0)[1]) == RIGHT
    obs = obs.replace(mask=jnp.ones(6, bool))
    assert int(forward_policy(None, jax.random.key(0), obs, 0)[1]) == FORWARD
    draws = jax.vmap(lambda k: random_policy(None, k, obs, 0)[1])(jax.random.split(jax.random.key(0), 600))
    assert set(np.unique(draws)) == set(range(6))


# ----------------------------------------------------------------------------------- the loss
def test_reinforce_loss_matches_hand_computation():
    # Two episodes of two steps; the second episode ended after its first move.
    log_probs = jnp.log(jnp.asarray([[0.5, 0.25], [0.2, 0.9]]))
    alive = jnp.asarray([[True, True], [True, False]])
    returns = jnp.asarray([0.9, 0.0])
    # baselines: leave-one-out means = [0.0, 0.9]; advantages = [0.9, -0.9]
    expected = -((0.9 * (np.log(0.5) + np.log(0.25))) + (-0.9 * np.log(0.2))) / 2
    assert float(hist.reinforce_loss(log_probs, alive, returns)) == pytest.approx(expected, rel=1e-6)
    # the gradient pushes the first episode's moves up and the second's down
    grad = jax.grad(lambda lp: hist.reinforce_loss(lp, alive, returns))(log_probs)
    np.testing.assert_allclose(grad, [[-0.45, -0.45], [0.45, 0.0]], rtol=1e-6)


def test_standardised_advantage_divides_by_the_batch_spread():
    log_probs = jnp.log(jnp.asarray([[0.5, 0.25], [0.2, 0.9], [0.4, 0.3]]))
    alive = jnp.asarray([[True, True], [True, False], [True, True]])
    returns = np.asarray([0.9, 0.0, 0.6])
    advantage = returns - (returns.sum() - returns) / 2          # leave-one-out baselines
    advantage = advantage / (advantage.std() + 1e-6)
    taken = np.asarray([np.log(0.5) + np.log(0.25), np.log(0.2), np.log(0.4) + np.log(0.3)])
    expected = -(advantage * taken).mean()
    got = hist.reinforce_loss(log_probs, alive, jnp.asarray(returns), standardise=True)
    assert float(got) == pytest.approx(expected, rel=1e-5)
    plain = hist.reinforce_loss(log_probs, alive, jnp.asarray(returns), standardise=False)
    assert float(plain) != pytest.approx(expected, rel=1e-3)


def test_lr_falls_linearly_to_its_final_fraction():
    hparams = hist.HParams(lr=0.01, final_lr_fraction=0.2)
    rates = [float(hist.lr_at(hparams, jnp.asarray(u), 4)) for u in range(4)]
    np.testing.assert_allclose(rates, [0.01, 0.008, 0.006, 0.004], rtol=1e-6)
    constant = hist.HParams(lr=0.01)
    assert float(hist.lr_at(constant, jnp.asarray(3), 4)) == pytest.approx(0.01)


# ----------------------------------------------------------------------------------- learning
def probe_data():
    """Start views 0..5 each see the target badly; from start s exactly one move leads to a good view
    (score 0.95), the move s, and the feature map of s says which (channel s lit); every other move leads
    to a dead end of score 0.05 (below the start's 0.3: reward 0)."""
    n = 6 + 6 + 1
    good, dead = np.arange(6, 12), 12
    next_view = np.full((n, 6), -1, np.int32)
    for s in range(6):
        next_view[s] = dead
        next_view[s, s] = good[s]
    next_view[good] = dead
    next_view[dead] = dead
    visible = np.zeros((n, 2), bool)
    visible[:, 1] = True
    scores = np.zeros((n, 2), np.float32)
    scores[:6, 1], scores[good, 1], scores[dead, 1] = 0.3, 0.95, 0.05
    graph = make_graph(next_view, visible)
    maps = np.zeros((n, 4, 8, 8), np.float16)
    for s in range(6):
        maps[s, ..., s] = 1.0
    tasks = (np.arange(6, dtype=np.int32), np.ones(6, np.int32))
    env = aod.make_env_params(graph, scores, tasks=tasks)
    return history_data.make_data(env, maps, tasks)


@pytest.mark.parametrize("method", ["Ours3"])
def test_probe_task_is_learned(method):
    data = probe_data()
    config = hist.Config(method=method, conv_channels=(8, 8), lstm_size=8, embed_size=4, hidden_size=16,
                         batch_episodes=32, updates_per_chunk=300, num_chunks=1, eval_len=3)
    trainer = hist.make_train(config)
    # 3e-3 learns every start from each of the keys 0-7 tried; at 1e-2 one start now and then collapses
    # onto a dead end, which a change of rounding alone can bring about
    hparams = hist.HParams(lr=3e-3)
    state, metrics = jax.jit(trainer.train)(jax.random.key(0), hparams, data)
    scores = trainer.evaluate(state, hparams, data)["scores"]
    assert float((scores[:, 1] > 0.8).mean()) == 1.0        # the right move from every start, greedily
    assert float(metrics["success"][0, :5].mean()) < 0.6    # it had to learn it


def test_vmap_over_two_seeds_equals_two_single_runs():
    """As aodjax.sweep runs it: jit(vmap(init, chunk)) over seeds against each seed alone."""
    data = small_data(1)
    trainer = hist.make_train(hist.Config(method="Ours2", **SMALL))
    hparams = hist.HParams()
    keys = jax.random.split(jax.random.key(7), 2)
    both = jax.tree.map(lambda x: jnp.stack([x, x]), hparams)
    states = jax.jit(jax.vmap(trainer.init, (0, 0, None)))(keys, both, data)
    batched = jax.jit(jax.vmap(trainer.chunk, (0, 0, None)))(states, both, data)
    starts = [jax.jit(trainer.init)(k, hparams, data) for k in keys]
    chunk = jax.jit(trainer.chunk)
    singles = [chunk(start, hparams, data) for start in starts]
    for i, (state, metrics) in enumerate(singles):
        np.testing.assert_allclose(ravel_pytree(jax.tree.map(lambda x: x[i], batched[0].params))[0],
                                   ravel_pytree(state.params)[0], rtol=1e-4, atol=1e-5)
        np.testing.assert_allclose(batched[1]["return"][i], metrics["return"], rtol=1e-4, atol=1e-5)
    first = [ravel_pytree(start.params)[0] for start in starts]
    assert not np.allclose(first[0], first[1])              # different keys, different parameters


@pytest.mark.parametrize("method", hist.METHODS)
def test_gradient_pass_log_probs_equal_the_rollouts(method):
    """The gradient pass (memory rebuilt in batch) gives every drawn move the log_softmax(scores)[move]
    the sampling rollout drew it with (the act step records it); the update's log_prob_gap is the largest
    difference over the moves taken."""
    data = small_data(2)
    trainer = hist.make_train(hist.Config(method=method, **SMALL))
    hparams = hist.HParams()
    _, metrics = jax.jit(trainer.train)(jax.random.key(3), hparams, data)
    gaps = np.asarray(metrics["log_prob_gap"])
    assert gaps.shape == (SMALL["num_chunks"], SMALL["updates_per_chunk"])
    assert np.isfinite(gaps).all() and gaps.max() < 1e-5, gaps


def test_argmax_unvisited_skips_moves_back_into_the_history():
    next_view = jnp.asarray([[1, 2, 3, 4, 5, -1]] + [[0] * 6] * 5, jnp.int32)
    scores = jnp.asarray([0.0, 1.0, 2.0, 3.0, 4.0, 9.0])                 # best: backward (impossible: stays)
    obs = aod.Obs(jnp.int32(0), jnp.zeros(4), next_view[0] >= 0, jnp.asarray([-1, 5, 4]), jnp.full(3, -1))
    # backward stays (0), forward -> 5, right -> 4: all in the history; the next best is left (-> 3)
    assert int(hist.argmax_unvisited(scores, obs, next_view)) == LEFT
    obs = obs.replace(past_views=jnp.asarray([1, 2, 3]), mask=jnp.ones(6, bool))
    blocked = jnp.asarray([[1, 2, 3, 1, 2, 3]] + [[0] * 6] * 5, jnp.int32)
    assert int(hist.argmax_unvisited(scores, obs, blocked)) == BACKWARD  # all seen: plain argmax


def unvisited_reference(view, mask, past_views, next_view):
    """Plain Python: the possible moves whose next view is neither `view` nor in past_views (all when none)."""
    seen = set(past_views) | {view}
    allowed = [bool(m) and next_view[view][a] not in seen for a, m in enumerate(mask)]
    return allowed if any(allowed) else [True] * len(mask)


def test_random_unvisited_floor_draws_uniformly_over_the_unvisited_moves():
    rng = np.random.default_rng(0)
    next_view = rng.integers(0, 8, (8, 6)).astype(np.int32)
    for _ in range(30):
        view, mask, past = int(rng.integers(8)), rng.random(6) < 0.7, [int(v) for v in rng.integers(-1, 8, 3)]
        obs = aod.Obs(jnp.int32(view), jnp.zeros(4), jnp.asarray(mask), jnp.asarray(past), jnp.full(3, -1))
        allowed = unvisited_reference(view, mask, past, next_view)
        np.testing.assert_array_equal(baselines.unvisited_moves(obs, jnp.asarray(next_view)), allowed)
        floor = baselines.floor_policy("Random_unvisited", jnp.asarray(next_view))
        draws = jax.vmap(lambda k: floor(None, k, obs, 0)[1])(jax.random.split(jax.random.key(1), 600))
        counts = np.bincount(np.asarray(draws), minlength=6)
        expected = 600 * np.asarray(allowed, float) / sum(allowed)
        assert (counts[expected == 0] == 0).all(), (allowed, counts)
        assert (np.abs(counts - expected)[expected > 0] < 5 * np.sqrt(expected[expected > 0])).all(), counts


def test_task_sets_are_padded_and_selected():
    """make_data stacks one task set per split (padded with task (0, 0)); task_set picks one, with the box
    statistics of its own training tasks."""
    graph, scores = random_graph(5)
    views, targets = history_data.aod_tasks(graph, scores, ["Home_001_1"])
    env = aod.make_env_params(graph, scores, tasks=(views, targets))
    maps = np.zeros((graph.num_views, 4, 4, 2), np.float16)
    first, second = (views[:3], targets[:3]), (views[3:8], targets[3:8])
    data = history_data.make_data(env, maps, [first, second], [second, first])
    np.testing.assert_array_equal(data.num_eval, [3, 5])
    np.testing.assert_array_equal(data.eval_view[0], list(views[:3]) + [0, 0])
    chosen = history_data.task_set(data, jnp.asarray(1))
    np.testing.assert_array_equal(chosen.eval_view, views[3:8])
    np.testing.assert_array_equal(chosen.train_target[:int(chosen.num_train)], targets[:3])
    boxes = graph.normalised_boxes()[views[:3], targets[:3]]
    np.testing.assert_allclose(chosen.box_mean, boxes.mean(0), rtol=1e-6)
    np.testing.assert_allclose(chosen.box_std, np.maximum(boxes.std(0), 1e-3), rtol=1e-5)
    # eval_size pads the evaluation sets further (the known and unknown scenes' data share their shapes).
    wider = history_data.make_data(env, maps, [first, second], [second, first], eval_size=7)
    np.testing.assert_array_equal(wider.num_eval, [3, 5])
    np.testing.assert_array_equal(wider.eval_view[1], list(views[3:8]) + [0, 0])
    assert wider.train_view.shape == data.train_view.shape


def test_feature_maps_are_standardised_with_the_training_views_only():
    """Per set, the channel mean and deviation of the maps come from that set's training views: changing
    the other (test) views' maps leaves them as they are, and they match NumPy over the training views."""
    graph, scores = random_graph(6)
    views, targets = history_data.aod_tasks(graph, scores, ["Home_001_1"])
    env = aod.make_env_params(graph, scores, tasks=(views, targets))
    rng = np.random.default_rng(0)
    raw = rng.standard_normal((graph.num_views, 8, 6, 3)) * [1.0, 2.0, 5.0] + [3.0, -1.0, 10.0]
    maps = history_data.pool_feature_maps(raw, (4, 4))
    np.testing.assert_allclose(maps[:, 0, 0], raw[:, :2, :2].mean((1, 2)), rtol=1e-5)   # bins of 2 x 2
    train_views = [np.arange(0, 20), np.arange(10, 40)]
    tasks = [(views, targets)] * 2
    data = history_data.make_data(env, maps, tasks, tasks, train_views)
    for index, chosen in enumerate(train_views):
        picked = history_data.task_set(data, jnp.asarray(index))
        channels = maps[chosen].reshape(-1, 3)
        np.testing.assert_allclose(picked.feature_mean, channels.mean(0), rtol=1e-5)
        np.testing.assert_allclose(picked.feature_std, channels.std(0), rtol=1e-5)
    others = maps.copy()
    others[20:] += 100.0                                      # not a training view of set 0
    changed = history_data.make_data(env, others, tasks, tasks, train_views)
    np.testing.assert_array_equal(changed.feature_mean[0], data.feature_mean[0])
    np.testing.assert_array_equal(changed.feature_std[0], data.feature_std[0])
    assert not np.allclose(changed.feature_mean[1], data.feature_mean[1])


@pytest.mark.parametrize("line, key", [("eval_len = 10", "eval_len"), ('method = "RM"', "method")])
def test_history_config_rejects_keys_the_tables_set(tmp_path, line, key):
    text = Path("experiments/configs/history_table2.toml").read_text()
    text = text.replace("\n[agent]", f"\n[agent]\n{line}", 1)
    path = tmp_path / "history_bad.toml"
    path.write_text(text)
    with pytest.raises(ConfigError, match=rf"history_bad\.toml: \[agent\] {key} ") as err:
        read_settings(load_config(path))
    assert "\n" not in str(err.value)


def test_results_cache_key_follows_the_sweep_and_trainer_sources(tmp_path, monkeypatch):
    """The cached per-task results are keyed by the source of the code that makes them, the sweep's
    seeding and chunk loop included: editing any of those files is a new key."""
    import types
    names = {path.name for path in history_runners.RESULT_SOURCES}
    assert {"history.py", "aod.py", "baselines.py", "sweep.py", "trainer.py"} <= names
    cfg = load_config("experiments/configs/history_table1.toml")
    s, run = read_settings(cfg), RunContext(cfg["run"], tmp_path, "history_table1")
    bundle = types.SimpleNamespace(meta={"files": {}, "spatial": None})
    sources = [tmp_path / "a.py", tmp_path / "b.py"]
    for path in sources:
        path.write_text("x = 1\n")
    monkeypatch.setattr(history_runners, "RESULT_SOURCES", tuple(sources))
    before = history_runners._cache_key(s, run, "Ours3", bundle)
    assert history_runners._cache_key(s, run, "Ours3", bundle) == before
    sources[1].write_text("x = 2\n")
    assert history_runners._cache_key(s, run, "Ours3", bundle) != before


def test_table2_report_puts_score_given_success_beside_the_paper(tmp_path):
    """Table II's published score sits beside our score given success (the all-tasks mean in its own
    column); the oracle's one value prints bare; the strict-JSON nulls (one-value intervals) read back."""
    rows = [row("RM", "APL", [5.0, 6.0], scenes=sc) for sc in ("known", "unknown")]
    rows += [row("RM", "score_given_success", [0.91, 0.93], scenes=sc) for sc in ("known", "unknown")]
    rows += [row("RM", "score_all_tasks", [0.6, 0.7], scenes=sc) for sc in ("known", "unknown")]
    rows += [row("RM", "optimal_AS", [2.274], scenes="known"), row("RM", "optimal_AS", [2.165], scenes="unknown")]
    published = [{"method": "RM", "scenes": sc, "metric": me, "value": v}
                 for sc, me, v in (("known", "APL", 6.252), ("known", "score", 0.9289),
                                   ("unknown", "APL", 7.22), ("unknown", "score", 0.9319))]
    write_experiment("history_table2", {"paper": "history", "seeds": 2, "rows": rows, "published": published},
                     tmp_path)
    text = history_report.report_section(tmp_path)
    line = next(x for x in text.splitlines() if x.startswith("| RM |")).split(" | ")
    half = 12.706205 * np.std([0.91, 0.93], ddof=1) / np.sqrt(2)
    assert line[2] == f"0.920 ± {half:.3f} / 0.929"              # score given success, known / published
    assert line[5].startswith("0.650 ± ")                          # score all tasks, known: no published
    assert "known 2.274, unknown 2.165." in text


def test_report_shows_each_table_under_the_paper_protocol_then_its_variant_and_the_tuning(tmp_path):
    """The paper-protocol Table I comes first, its variant after with its departures in the title and the
    matched floor as a column; the validation run that chose the variant's bonus is summarised."""
    rows = [row(m, "SR", [0.2, 0.3], scan="average") for m in ("Random", "Ours3")]
    write_experiment("history_table1", {"paper": "history", "seeds": 2, "rows": rows, "published": []}, tmp_path)
    write_experiment("history_table1_variant", {
        "paper": "history", "seeds": 2, "published": [],
        "rows": rows + [row("Random_unvisited", "SR", [0.4, 0.5], scan="average")],
        "departures": {"agent.test_policy": "test rule argmax_unvisited (floor: Random_unvisited)"}}, tmp_path)
    tune_rows = [row("RM", "SR", [0.1, 0.2], split="average", scenes="validation", entropy_coef=c) for c in (0.0, 0.1)]
    write_experiment("history_tune", {"paper": "history", "seeds": 2, "rows": tune_rows, "published": [],
                                      "validation_scans": {"1": ["Home_004_1", "Home_005_1"]},
                                      "chosen": {"entropy_coef": 0.1}}, tmp_path)
    text = history_report.report_section(tmp_path)
    titles = [x for x in text.splitlines() if x.startswith("**Table I ")]
    assert len(titles) == 2 and "argmax_unvisited" not in titles[0] and "argmax_unvisited" in titles[1]
    assert "| Random_unvisited |" not in text.split(titles[1])[0]
    assert "Random_unvisited" in text.split(titles[1])[1].splitlines()[2]        # the variant's header row
    assert "split 1: Home_004_1 and Home_005_1" in text and "Chosen: entropy_coef = 0.1" in text
