"""DQL under vmap: two seeds batched equal two single runs, and start from different parameters."""

import jax
import numpy as np

from aodjax.agents import dql
from test_germs_dql import probe_data


def test_vmap_over_seeds_equals_single_runs_and_seeds_differ():
    check_vmap_equals_single_runs(dql.Config(hidden=16, batch_size=8, iterations=10, num_chunks=2, eval_steps=3),
                                  dql.HParams())


def test_vmap_equals_single_runs_with_fused_frames_masked_and_pose_observed():
    check_vmap_equals_single_runs(dql.Config(hidden=16, batch_size=8, iterations=10, num_chunks=2, eval_steps=3,
                                             batch_gradient="mean", fusion="new_frames", revisits="masked",
                                             observation="belief_and_pose"), dql.HParams(temperature=5.0))


def check_vmap_equals_single_runs(config, hparams):
    data = probe_data()
    trainer = dql.make_train(config)
    keys = jax.random.split(jax.random.key(3), 2)
    init = jax.vmap(trainer.init, in_axes=(0, None, None))(keys, hparams, data)
    kernel = init.params["params"]["Dense_0"]["kernel"]
    assert not np.allclose(kernel[0], kernel[1])
    batched = jax.jit(jax.vmap(trainer.train, in_axes=(0, None, None)))(keys, hparams, data)
    single_train = jax.jit(trainer.train)
    for i in range(2):
        single = single_train(keys[i], hparams, data)
        jax.tree.map(lambda b, s: np.testing.assert_allclose(b[i], s, rtol=2e-5, atol=1e-6),
                     (batched[0].params, batched[1]), (single[0].params, single[1]))
