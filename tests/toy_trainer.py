"""A tiny Trainer (noisy SGD on a linear regression) for testing the sweep machinery on its own."""

import jax
import jax.numpy as jnp

from aodjax.trainer import Trainer

STEPS_PER_CHUNK = 5
NUM_CHUNKS = 4


def make_toy_trainer(num_chunks: int = NUM_CHUNKS) -> Trainer:
    def init(key, hparams, data):
        key, sub = jax.random.split(key)
        return {"w": jax.random.normal(sub, (data["x"].shape[1],)), "key": key}

    def step(state, hparams, data):
        key, sub = jax.random.split(state["key"])
        i = jax.random.randint(sub, (8,), 0, data["x"].shape[0])
        loss_fn = lambda w: jnp.mean((data["x"][i] @ w - data["y"][i]) ** 2) * hparams["scale"]  # noqa: E731
        loss, grad = jax.value_and_grad(loss_fn)(state["w"])
        return {"w": state["w"] - hparams["lr"] * grad, "key": key}, loss

    def chunk(state, hparams, data):
        state, losses = jax.lax.scan(lambda s, _: step(s, hparams, data), state, None, STEPS_PER_CHUNK)
        return state, {"loss": losses}

    def evaluate(state, hparams, data):
        return {"error": jnp.mean((data["x"] @ state["w"] - data["y"]) ** 2)}

    return Trainer(init, chunk, evaluate, num_chunks)


def toy_data():
    x = jax.random.normal(jax.random.key(123), (64, 3))
    return {"x": x, "y": x @ jnp.array([1.0, -2.0, 0.5])}
