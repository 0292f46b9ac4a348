"""bench/tam's FLOP accounting (the update's analytic count, the matmuls-alone ceiling shown beside it), its
resumable reference loop, the benchmarks' side-by-side timer and the reference pool (one process per core)."""

import jax.numpy as jnp
import numpy as np
import pytest

from experiments.bench import tam as bench
from experiments.bench import tam_reference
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
    assert calls == ["a", "b"] * 4 and len(medians) == 2
    assert all(wall >= 0 and cpu >= 0 for wall, cpu in medians)


def test_reference_pool_runs_every_process_once_per_round_and_sums_their_work_and_cpu():
    import os
    from pathlib import Path

    from experiments.bench.parallel import ReferencePool
    root, tests = Path(__file__).parents[1], Path(__file__).parent
    path = {"PYTHONPATH": os.pathsep.join([str(root), str(tests)])}
    with ReferencePool("counting_reference", "sum", 2, (200_000,), path) as pool:
        rounds = [pool.round() for _ in range(2)]
    for r in rounds:
        assert r.items == 400_000 and r.wall > 0 and r.cpu > 0
        assert r.per_s == pytest.approx(4e5 / r.wall) and r.per_cpu_s == pytest.approx(4e5 / r.cpu)


def test_reference_loop_continues_where_it_stopped():
    t = {"next": np.array([[1, -1, -1, -1, -1, -1], [0, -1, -1, -1, -1, -1]]), "a_max": np.zeros((2, 2), int),
         "end": np.full((2, 2), -1), "box": np.zeros((2, 2, 4), np.float32), "task_view": np.array([0]),
         "task_target": np.array([1])}
    buf = {k: np.zeros(200) for k in ("view", "target", "action", "reward", "next", "done")}
    learnt = []
    run = tam_reference.reference_loop(t, buf, 200, np.random.default_rng(0), lambda view, goal: 0,
                                       lambda i, n_s: learnt.append(n_s))
    assert run(50) == 50 and learnt == []                    # nothing learnt until the memory holds BATCH
    assert run(30) == 30 and learnt == list(range(tam_reference.BATCH + 1, 81))
