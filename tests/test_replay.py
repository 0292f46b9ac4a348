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


def test_vmapped_writes_fill_each_seeds_ring():
    add = jax.jit(jax.vmap(replay_add))
    replays = jax.vmap(lambda _: replay_init(3))(jnp.arange(2))
    for i in range(4):
        replays = add(replays, jax.vmap(lambda seed: transition(10 * seed + i))(jnp.arange(2)))
    np.testing.assert_array_equal(replays.writes, [4, 4])
    np.testing.assert_array_equal(replays.data.view, [[3, 1, 2], [13, 11, 12]])   # slot 0 overwritten by step 3


def test_sample_only_from_written_slots():
    replay = replay_init(100)
    for i in range(1, 4):
        replay = replay_add(replay, transition(i))
    batch = replay_sample(replay, jax.random.key(0), 512)
    assert batch.view.shape == (512,) and batch.box.shape == (512, 4)
    assert set(np.asarray(batch.view).tolist()) == {1, 2, 3}
    np.testing.assert_array_equal(batch.next_view, batch.view + 100)
