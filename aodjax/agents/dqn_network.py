"""TAM's Q-network (Sec. 3.1, Fig. 2): concat(frozen view feature, box) -> Dense(hidden), ReLU -> 6 Q-values,
with the dueling head's value output on the same hidden layer; plain functions of a parameter dict."""

from __future__ import annotations

import jax
import jax.numpy as jnp

from aodjax.actions import NUM_MOVES


def init_network(key: jax.Array, feature_dim: int, hidden: int) -> dict:
    """LeCun-normal weights (flax's Dense default), zero biases. The hidden layer's kernel is drawn for
    concat(feature, box) and kept as its two row blocks, concat(f, b) @ W = f @ W_feature + b @ W_box, so
    that neither the forward nor the gradient slices or concatenates the large feature block. The feature
    block is stored transposed, [hidden, D]: its gradient d_hidden^T @ features is then a dot over the
    minibatch's rows as they are gathered, with no transposed copy of the minibatch."""
    k_hidden, k_advantage, k_value = jax.random.split(key, 3)
    dense = jax.nn.initializers.lecun_normal()
    kernel = dense(k_hidden, (feature_dim + 4, hidden))
    return {"hidden": {"feature_kernel": kernel[:-4].T, "box_kernel": kernel[-4:], "bias": jnp.zeros(hidden)},
            "advantage": {"kernel": dense(k_advantage, (hidden, NUM_MOVES)), "bias": jnp.zeros(NUM_MOVES)},
            "value": {"kernel": dense(k_value, (hidden, 1)), "bias": jnp.zeros(1)}}


def embed_views(params: dict, features: jax.Array) -> jax.Array:
    """The feature part of the hidden layer, features [..., D] -> [..., hidden]."""
    return features @ params["hidden"]["feature_kernel"].T


def q_head(params: dict, embedded: jax.Array, box: jax.Array, dueling) -> jax.Array:
    """Q-values [..., 6] from embed_views(...) and the normalised box [..., 4] (network_box)."""
    hidden = jax.nn.relu(embedded + box @ params["hidden"]["box_kernel"] + params["hidden"]["bias"])
    advantage = hidden @ params["advantage"]["kernel"] + params["advantage"]["bias"]
    value = hidden @ params["value"]["kernel"] + params["value"]["bias"]
    return jnp.where(dueling, value + advantage - advantage.mean(-1, keepdims=True), advantage)


def q_values(params: dict, features: jax.Array, box: jax.Array, dueling) -> jax.Array:
    return q_head(params, embed_views(params, features), box, dueling)
