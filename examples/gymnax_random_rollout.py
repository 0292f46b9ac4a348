"""A gymnax-style agent loop on AVD-History-v0: gymnax's LogWrapper over the env, 256 envs under jit(vmap)
in one lax.scan, uniformly random moves; prints the mean return and length of the finished episodes.

    .venv/bin/python examples/gymnax_random_rollout.py
"""

import jax
import jax.numpy as jnp
from gymnax.wrappers.purerl import LogWrapper

import aodjax

env, params = aodjax.make("AVD-History-v0", split="train")
env = LogWrapper(env)
num_envs, num_steps = 256, 200


@jax.jit
def rollout(key):
    reset_key, key = jax.random.split(key)
    _, state = jax.vmap(env.reset, in_axes=(0, None))(jax.random.split(reset_key, num_envs), params)

    def step(state, key):
        act_key, step_key = jax.random.split(key)
        actions = jax.random.randint(act_key, (num_envs,), 0, env.num_actions)
        _, state, _, _, _, info = jax.vmap(env.step, in_axes=(0, 0, 0, None))(
            jax.random.split(step_key, num_envs), state, actions, params)
        return state, (info["returned_episode"], info["returned_episode_returns"], info["returned_episode_lengths"])

    _, (ended, returns, lengths) = jax.lax.scan(step, state, jax.random.split(key, num_steps))
    return ended.sum(), jnp.sum(returns * ended) / ended.sum(), jnp.sum(lengths * ended) / ended.sum()


episodes, mean_return, mean_length = rollout(jax.random.key(0))
print(f"{int(episodes)} episodes: mean return {float(mean_return):.3f}, mean length {float(mean_length):.2f}")
