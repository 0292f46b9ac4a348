"""bench/tam's FLOP accounting (the update's analytic count, the matmuls-alone ceiling shown beside it) and the
benchmarks' side-by-side timer."""

import jax.numpy as jnp
import numpy as np
import pytest

from experiments.bench import tam as bench
from experiments.bench.timing import median_times


def test_update_flops_counts_forward_target_heads_and_backward():
    d, b, h = 512, 64, 64
    forward = 2 * b * ((d + 4) * h + h * 7)          # feature + box layer, advantage + value heads
    target = 2 * b * (4 * h + h * 7)                 # the target net reads its per-view feature embedding
    backward = 2 * b * ((d + 4) * h + 2 * h * 7)     # dW1, dW2 and d_hidden; no gradient into the features
    assert bench.update_flops(d, double=False) == forward + target + backward
    assert bench.update_flops(d, double=True) == 2 * forward + target + backward


def test_dots_alone_is_the_forward_and_gradient_matmul_chain():
    rng = np.random.default_rng(0)
    kernel = rng.normal(size=(8, 16)).astype(np.float32)       # [hidden, D], as dqn stores it
    rows = rng.normal(size=(5, 16)).astype(np.float32)         # [batch, D]
    expected = kernel.astype(np.float64)
    for _ in range(3):
        expected = expected - 1e-6 * ((rows @ expected.T).T @ rows)
    got = bench._dots_alone(jnp.asarray(kernel), jnp.asarray(rows), 3)
    np.testing.assert_allclose(np.asarray(got), expected, rtol=1e-6, atol=1e-6)
    assert not np.allclose(np.asarray(got), kernel, rtol=0, atol=1e-7)   # each round changes the kernel


def test_median_times_calls_each_function_once_per_round_after_a_warm_up():
    calls = []
    medians = median_times((lambda: calls.append("a"), lambda: calls.append("b")), repeats=3)
    assert calls == ["a", "b"] * 4 and len(medians) == 2 and all(m >= 0 for m in medians)
