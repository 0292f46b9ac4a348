"""Gymnasium adapters of the environments (aodjax.make's gymnax Environments), for agents outside JAX:

    env = aodjax.gym.GymEnv("AVD-TAM-v0", split="train")            # gymnasium.Env
    envs = aodjax.gym.GymVectorEnv("AVD-TAM-v0", num_envs=64)         # gymnasium.vector.VectorEnv

Observations, rewards and flags are NumPy; the transition underneath is the jitted JAX one, one
compiled call per step (GymVectorEnv: one call for all its envs, jit(vmap)). The JAX keys: reset(seed=s)
sets the key to jax.random.key(s) (GymVectorEnv: s's key split into one per env); each reset and step
first splits the key into (next key, key of this call). GymEnv is a plain gymnasium env: it steps with
the env's step_env and is_truncated, and the caller resets after an episode ends. GymVectorEnv resets
ended envs itself in the same step (gymnasium's AutoresetMode.SAME_STEP, the gymnax step): the
observation of an ended env is its new episode's first, and info["final_obs"] holds every env's
observation before any reset (info["_final_obs"]: which envs ended). With observation="index" the
observation is a dict of the Obs fields.
"""

from __future__ import annotations

from typing import Any

import gymnasium
import jax
import jax.numpy as jnp
import numpy as np
from gymnasium.vector import AutoresetMode
from gymnasium.vector.utils import batch_space
from gymnax.environments.spaces import gymnax_space_to_gym_space

from aodjax.envs import aod
from aodjax.registry import make


def to_numpy(tree) -> Any:
    """An observation (array, or aod.Obs as a dict of its fields) or info entry as NumPy."""
    if isinstance(tree, aod.Obs):   # the view as gymnasium's Discrete takes it
        return {name: np.int64(value) if name == "view" else np.asarray(value) for name, value in vars(tree).items()}
    return np.asarray(tree)


def _info(info: dict) -> dict:
    return {key: to_numpy(value) for key, value in info.items()
            if key not in ("final_observation", "terminated", "truncated")}


class GymEnv(gymnasium.Env):
    """One environment of aodjax.make(name, **options) as a gymnasium.Env."""

    metadata = {"render_modes": []}

    def __init__(self, name: str, **options):
        self.env, self.params = make(name, **options)
        self.observation_space = gymnax_space_to_gym_space(self.env.observation_space(self.params))
        self.action_space = gymnasium.spaces.Discrete(self.env.num_actions)
        self._key = None
        self._state = None
        env = self.env

        def reset(key, params):
            key, reset_key = jax.random.split(key)
            return (key, *env.reset_env(reset_key, params))

        def step(key, state, action, params):
            key, step_key = jax.random.split(key)
            obs, state, reward, terminated, info = env.step_env(step_key, state, action, params)
            truncated = env.is_truncated(state, params) & ~terminated
            return key, obs, state, reward, terminated, truncated, info

        self._reset, self._step = jax.jit(reset), jax.jit(step)

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        super().reset(seed=seed)
        if seed is not None or self._key is None:
            self._key = jax.random.key(int(self.np_random.integers(2 ** 31)) if seed is None else seed)
        self._key, obs, self._state = self._reset(self._key, self.params)
        return to_numpy(obs), {}

    def step(self, action):
        if self._state is None:
            raise RuntimeError("GymEnv.step before reset")
        self._key, obs, self._state, reward, terminated, truncated, info = self._step(
            self._key, self._state, jnp.asarray(action, jnp.int32), self.params)
        return to_numpy(obs), float(reward), bool(terminated), bool(truncated), _info(info)


class GymVectorEnv(gymnasium.vector.VectorEnv):
    """num_envs environments of aodjax.make(name, **options), stepped together under jit(vmap)."""

    metadata = {"autoreset_mode": AutoresetMode.SAME_STEP}

    def __init__(self, name: str, num_envs: int, **options):
        if num_envs < 1:
            raise ValueError(f"num_envs must be at least 1, not {num_envs}")
        self.env, self.params = make(name, **options)
        self.num_envs = num_envs
        self.single_observation_space = gymnax_space_to_gym_space(self.env.observation_space(self.params))
        self.single_action_space = gymnasium.spaces.Discrete(self.env.num_actions)
        self.observation_space = batch_space(self.single_observation_space, num_envs)
        self.action_space = batch_space(self.single_action_space, num_envs)
        self._keys = None
        self._state = None
        self._np_random_seed = None
        env = self.env

        def split(keys):
            pairs = jax.vmap(jax.random.split)(keys)
            return pairs[:, 0], pairs[:, 1]

        def reset(keys, params):
            keys, reset_keys = split(keys)
            return (keys, *jax.vmap(env.reset, in_axes=(0, None))(reset_keys, params))

        def step(keys, state, actions, params):
            keys, step_keys = split(keys)
            return (keys, *jax.vmap(env.step, in_axes=(0, 0, 0, None))(step_keys, state, actions, params))

        self._reset, self._step = jax.jit(reset), jax.jit(step)

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        if seed is not None or self._keys is None:
            if seed is None:
                seed = int(np.random.SeedSequence().generate_state(1)[0] >> 1)
            self._keys = jax.random.split(jax.random.key(seed), self.num_envs)
            self._np_random_seed = seed
        self._keys, obs, self._state = self._reset(self._keys, self.params)
        return to_numpy(obs), {}

    def step(self, actions):
        if self._state is None:
            raise RuntimeError("GymVectorEnv.step before reset")
        actions = jnp.asarray(np.asarray(actions), jnp.int32)
        self._keys, obs, self._state, reward, terminated, truncated, info = self._step(
            self._keys, self._state, actions, self.params)
        terminated, truncated = np.asarray(terminated), np.asarray(truncated)
        info = {**_info(info), "final_obs": to_numpy(info["final_observation"]), "_final_obs": terminated | truncated}
        return to_numpy(obs), np.asarray(reward), terminated, truncated, info
