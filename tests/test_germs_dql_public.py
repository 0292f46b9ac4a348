"""The public code's DQL variant: its rules against NumPy / plain Python (soft selection and the epsilon mix,
the alpha-blended target, RMSE loss, momentum with weight decay, the lr floor and the annealing), and
vmap over seeds equal to single runs."""

import jax.numpy as jnp
import numpy as np
import pytest
from test_germs_dql_seeds import check_vmap_equals_single_runs

from aodjax.agents import dql
from aodjax.envs import germs


def test_public_variant_vmap_over_seeds_equals_single_runs():
    check_vmap_equals_single_runs(
        dql.public_code_config(hidden=16, batch_size=8, iterations=10, num_chunks=2, eval_steps=3),
        dql.public_code_hparams())


def test_soft_selection_and_epsilon_mix_against_python():
    q = [2.0, -1.0, float("-inf"), 0.5, 3.0, float("-inf"), -1.0, 1.0, 0.0, 2.5]   # two rotations not permitted
    epsilon = 0.25
    allowed = [v != float("-inf") for v in q]
    low = min(v for v in q if v != float("-inf"))
    shifted = [v - low if ok else 0.0 for v, ok in zip(q, allowed)]
    expected = [(1 - epsilon) * s / sum(shifted) + epsilon * ok / sum(allowed) for s, ok in zip(shifted, allowed)]
    got = np.asarray(dql.public_action_probabilities(jnp.array(q), epsilon))
    np.testing.assert_allclose(got, expected, rtol=1e-6)
    assert got[2] == got[5] == 0 and got[1] == got[6] == epsilon / 8      # min Q: reached only by exploring
    # every permitted Q equal: soft selection has nothing to go by and is uniform too
    equal = np.asarray(dql.public_action_probabilities(jnp.array([1.0] * 9 + [float("-inf")]), 0.1))
    np.testing.assert_allclose(equal, [1 / 9] * 9 + [0.0], rtol=1e-6)


def test_lr_floor_and_annealing_against_python():
    hparams = dql.public_code_hparams(lr=0.01, lr_decay=0.1, lr_decay_every=1000.0, anneal_moves=20000.0)
    for iteration in (0, 999, 1000, 2500, 3000, 9000):
        expected = max(0.01 * 0.1 ** (iteration // 1000), 1e-4)          # 0.01, 0.001, then the 1e-4 floor
        assert float(dql.learning_rate(hparams, iteration)) == pytest.approx(expected, rel=1e-6)
    for moves in (0, 5000, 18000, 20000, 40000):
        alpha, epsilon = dql.annealed(hparams, moves)
        assert float(alpha) == pytest.approx(max(0.0, 1 - moves / 20000), abs=1e-7)
        assert float(epsilon) == pytest.approx(max(0.1, 1 - moves / 20000), abs=1e-7)


def numpy_forward(p, x):
    h1 = np.maximum(x @ p[0][0] + p[0][1], 0)
    h2 = np.maximum(h1 @ p[1][0] + p[1][1], 0)
    return h1, h2, h2 @ p[2][0] + p[2][1]


@pytest.mark.parametrize("variant", ["public", "paper"])
def test_one_update_against_numpy_backprop(variant):
    """learn() on a batch of transitions = targets from the old network (alpha-blended for the public code),
    the RMSE (public) or summed squared TD error (paper) gradient by hand, then v <- m v + g + wd W, W <- W - lr v."""
    rng = np.random.default_rng(0)
    batch, classes, hidden = 6, 5, 7
    config = (dql.public_code_config if variant == "public" else dql.Config)(hidden=hidden)
    # weight decay 0.05 (the public code: 5e-4) so that a missing decay term shows beyond float32 rounding
    hparams = dql.public_code_hparams(gamma=0.9, weight_decay=0.05) if variant == "public" else dql.HParams(gamma=0.9)
    network = dql.QNetwork(hidden)
    shapes = [(classes, hidden), (hidden, hidden), (hidden, germs.NUM_ACTIONS)]
    layers = [[rng.normal(0, 0.7, s), rng.normal(0, 0.3, s[1])] for s in shapes]   # some ReLUs off
    params = {"params": {f"Dense_{i}": {"kernel": jnp.asarray(w, jnp.float32), "bias": jnp.asarray(b, jnp.float32)}
                         for i, (w, b) in enumerate(layers)}}
    velocity_np = [[rng.normal(0, 0.1, w.shape), rng.normal(0, 0.1, b.shape)] for w, b in layers]
    velocity = {"params": {f"Dense_{i}": {"kernel": jnp.asarray(v, jnp.float32), "bias": jnp.asarray(c, jnp.float32)}
                           for i, (v, c) in enumerate(velocity_np)}}
    beliefs = rng.dirichlet(np.ones(classes), batch)
    next_beliefs = rng.dirichlet(np.ones(classes), batch)
    actions = rng.integers(0, germs.NUM_ACTIONS, batch)
    rewards = rng.choice([-10.0, 10.0], batch)
    next_allowed = rng.random((batch, germs.NUM_ACTIONS)) < 0.6
    next_allowed[:, 0] = True
    lr, alpha = 0.05, 0.3
    loss, new_params, new_velocity = dql.learn(
        network, config, hparams, params, velocity, jnp.asarray(beliefs, jnp.float32), jnp.asarray(actions),
        jnp.asarray(rewards, jnp.float32), jnp.asarray(next_beliefs, jnp.float32), jnp.asarray(next_allowed),
        lr, alpha)

    layers64 = [[w.astype(np.float64), b.astype(np.float64)] for w, b in
                [(np.asarray(params["params"][f"Dense_{i}"]["kernel"]), np.asarray(params["params"][f"Dense_{i}"]["bias"]))
                 for i in range(3)]]
    h1, h2, q = numpy_forward(layers64, beliefs)
    q_next = np.where(next_allowed, numpy_forward(layers64, next_beliefs)[2], -np.inf).max(1)
    q_taken = q[np.arange(batch), actions]
    targets = rewards + 0.9 * q_next
    if variant == "public":
        targets = alpha * targets + (1 - alpha) * q_taken
        expected_loss = np.sqrt(np.mean((q_taken - targets) ** 2))
        d_taken = (q_taken - targets) / (batch * expected_loss)
    else:
        expected_loss = np.sum(0.5 * (q_taken - targets) ** 2)
        d_taken = q_taken - targets
    dq = np.zeros_like(q)
    dq[np.arange(batch), actions] = d_taken
    dh2 = dq @ layers64[2][0].T * (h2 > 0)
    dh1 = dh2 @ layers64[1][0].T * (h1 > 0)
    grads = [[beliefs.T @ dh1, dh1.sum(0)], [h1.T @ dh2, dh2.sum(0)], [h2.T @ dq, dq.sum(0)]]
    momentum, decay = (0.9, 0.05) if variant == "public" else (0.0, 0.0)
    assert float(loss) == pytest.approx(expected_loss, rel=1e-4)
    for i in range(3):
        for j, name in enumerate(("kernel", "bias")):
            v = momentum * velocity_np[i][j] + grads[i][j] + decay * layers64[i][j]
            np.testing.assert_allclose(np.asarray(new_velocity["params"][f"Dense_{i}"][name]), v, rtol=1e-4, atol=1e-5)
            np.testing.assert_allclose(np.asarray(new_params["params"][f"Dense_{i}"][name]),
                                       layers64[i][j] - lr * v, rtol=1e-4, atol=1e-5)
