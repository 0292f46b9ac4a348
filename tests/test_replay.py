import jax
import jax.numpy as jnp
import numpy as np

from aodjax.replay import Transition, replay_add, replay_init, replay_sample


def transition(i):
    i = jnp.asarray(i, jnp.int32)
    return Transition(view=i, box=jnp.full((4,), i, jnp.float32), action=i % 6, reward=i.astype(jnp.float32),
                      next_view=i + 100, next_box=jnp.full((4,), -i, jnp.float32), terminated=i % 2 == 0)


def test_ring_overwrites_the_oldest():
    replay = replay_init(4)
    for i in range(6):
        replay = replay_add(replay, transition(i))
    assert int(replay.writes) == 6 and int(replay.size) == 4
    # slots 0, 1 were overwritten by transitions 4, 5
    np.testing.assert_array_equal(replay.data.view, [4, 5, 2, 3])
    np.testing.assert_array_equal(replay.data.next_view, [104, 105, 102, 103])
    np.testing.assert_array_equal(replay.data.box[:, 0], [4, 5, 2, 3])
    np.testing.assert_array_equal(replay.data.terminated, [True, False, True, False])


def test_gated_write_is_dropped_under_vmap():
    add = jax.jit(jax.vmap(replay_add))
    replays = jax.vmap(lambda _: replay_init(3))(jnp.arange(2))
    for i, gate in enumerate([(True, False), (True, True), (False, True)]):
        step = jax.vmap(lambda _: transition(i + 1))(jnp.arange(2))
        replays = add(replays, step, jnp.asarray(gate))
    np.testing.assert_array_equal(replays.writes, [2, 2])
    np.testing.assert_array_equal(replays.data.view[0], [1, 2, 0])  # seed 0 wrote steps 1, 2
    np.testing.assert_array_equal(replays.data.view[1], [2, 3, 0])  # seed 1 wrote steps 2, 3
    np.testing.assert_array_equal(replays.data.reward[1], [2, 3, 0])


def test_sample_only_from_written_slots():
    replay = replay_init(100)
    for i in range(1, 4):
        replay = replay_add(replay, transition(i))
    batch = replay_sample(replay, jax.random.key(0), 512)
    assert batch.view.shape == (512,) and batch.box.shape == (512, 4)
    assert set(np.asarray(batch.view).tolist()) == {1, 2, 3}
    np.testing.assert_array_equal(batch.next_view, batch.view + 100)
