"""Replay memory: a ring buffer of transitions that stores view indices, not features.

Features are gathered at sample time (`features[batch.view]`), so a 2000-transition memory is a few
tens of kilobytes per seed and vmaps over hundreds of seeds.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
from flax import struct


@struct.dataclass
class Transition:
    view: jax.Array         # int32 [...]: index into the feature arrays
    box: jax.Array          # float32 [..., 4]: the observed (possibly wrong, ODA) normalised box
    action: jax.Array       # int32 [...]
    reward: jax.Array       # float32 [...]
    next_view: jax.Array    # int32 [...]
    next_box: jax.Array     # float32 [..., 4]
    terminated: jax.Array   # bool [...]: the episode ended in the end state (no bootstrapping)


@struct.dataclass
class Replay:
    data: Transition        # leaves [capacity, ...]
    writes: jax.Array       # int32: transitions written so far (the ring position is writes % capacity)

    @property
    def capacity(self) -> int:
        return self.data.action.shape[0]

    @property
    def size(self) -> jax.Array:
        return jnp.minimum(self.writes, self.capacity)


def replay_init(capacity: int) -> Replay:
    data = Transition(view=jnp.zeros((capacity,), jnp.int32), box=jnp.zeros((capacity, 4), jnp.float32),
                      action=jnp.zeros((capacity,), jnp.int32), reward=jnp.zeros((capacity,), jnp.float32),
                      next_view=jnp.zeros((capacity,), jnp.int32),
                      next_box=jnp.zeros((capacity, 4), jnp.float32),
                      terminated=jnp.zeros((capacity,), bool))
    return Replay(data=data, writes=jnp.zeros((), jnp.int32))


def replay_add(replay: Replay, transition: Transition) -> Replay:
    """Write one transition at the ring position, overwriting the oldest."""
    slot = replay.writes % replay.capacity
    data = jax.tree.map(lambda buf, x: buf.at[slot].set(x), replay.data, transition)
    return Replay(data=data, writes=replay.writes + 1)


def replay_sample(replay: Replay, key: jax.Array, batch_size: int) -> Transition:
    """A uniform minibatch (with replacement) of the transitions written so far; needs size >= 1."""
    index = jax.random.randint(key, (batch_size,), 0, jnp.maximum(replay.size, 1))
    return jax.tree.map(lambda buf: buf[index], replay.data)
