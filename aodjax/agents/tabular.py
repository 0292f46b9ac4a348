"""Tabular Q-learning over (view, target) on the TAM task: can its reward and end states be learnt at all?

The check of the TAM ceilings (aodjax/ceilings.py) that needs no function approximation: one Q-value per
(view, target, move), Watkins' Q-learning in the same environment as TAM (aodjax.agents.dqn.Config.env:
Eq. 8 reward, the GMES end state terminates, an impossible move stays with -1), `num_envs` environments
stepping side by side (vmapped auto_reset), every step one epsilon-greedy move in each and one update per
transition:

    Q(s, a) <- Q(s, a) + lr * (r + gamma * (1 - terminated) * max_a' Q(s', a') - Q(s, a))

with s = (view, target). A truncated episode (max_steps) bootstraps: truncation is not an end state.
Updates of the same (s, a) by several environments in one step add up (each against the old value).

HParams.end_reward replaces the reward of the move that reaches the end state (dqn.end_state_reward:
1.0 is Eq. 8 as printed; above 1 / (1 - gamma) ending is worth more than going on along a_max).

The test (Trainer.evaluate) runs the greedy policy of the table under Config.test_policy from data's
test tasks (the training tasks themselves where the check is whether the task can be learnt).
"""

from __future__ import annotations

import dataclasses
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np
from flax import struct

from aodjax import evaluation
from aodjax.actions import NUM_MOVES
from aodjax.agents import dqn, dqn_data
from aodjax.envs import aod
from aodjax.trainer import Trainer


@dataclasses.dataclass(frozen=True)
class Config:
    num_envs: int = 256               # environments stepping side by side
    chunk_steps: int = 500            # steps of every environment per chunk
    num_chunks: int = 20
    budgets: tuple[int, ...] = (25, 50, 100)
    num_test_groups: int = 1
    test_policy: str = "argmax_no_undo"   # dqn.TEST_POLICIES

    def __post_init__(self):
        if min(self.num_envs, self.chunk_steps, self.num_chunks, self.num_test_groups) < 1 or not self.budgets:
            raise ValueError("num_envs, chunk_steps, num_chunks and num_test_groups must be >= 1, budgets not empty")
        if self.test_policy not in dqn.TEST_POLICIES:
            raise ValueError(f"test_policy {self.test_policy!r}, expected one of {', '.join(dqn.TEST_POLICIES)}")

    @property
    def env(self) -> aod.EnvConfig:
        """TAM's environment settings (dqn.Config.env)."""
        return dqn.Config().env


@struct.dataclass
class HParams:
    lr: Any = 0.5
    gamma: Any = 0.9
    epsilon: Any = 0.2
    end_reward: Any = 1.0   # reward of reaching the end state; 1.0 = Eq. 8 as printed


def hparams(**overrides) -> HParams:
    defaults = HParams()
    return HParams(**{f.name: np.float32(overrides.get(f.name, getattr(defaults, f.name)))
                      for f in dataclasses.fields(HParams)})


@struct.dataclass
class TrainState:
    q: jax.Array                # float32 [N, K, 6]
    env_state: aod.EnvState     # leaves [num_envs, ...]
    obs: aod.Obs
    key: jax.Array


def make_train(config: Config = Config()) -> Trainer:
    """data: a dqn_data.TamData (its env's tasks are trained on, its test tasks tested from)."""

    def init(key, hparams: HParams, data: dqn_data.TamData) -> TrainState:
        k_env, key = jax.random.split(key)
        num_views, num_targets = data.env.visible.shape
        obs, env_state = jax.vmap(aod.reset, in_axes=(0, None, None))(
            jax.random.split(k_env, config.num_envs), data.env, config.env)
        return TrainState(q=jnp.zeros((num_views, num_targets, NUM_MOVES), jnp.float32), env_state=env_state,
                          obs=obs, key=key)

    def step(state: TrainState, hparams: HParams, data: dqn_data.TamData):
        key, k_explore, k_random, k_env = jax.random.split(state.key, 4)
        view, target = state.env_state.view, state.env_state.target
        explore = jax.random.uniform(k_explore, view.shape) < hparams.epsilon
        action = jnp.where(explore, jax.random.randint(k_random, view.shape, 0, NUM_MOVES),
                           jnp.argmax(state.q[view, target], -1)).astype(jnp.int32)
        obs, env_state, reward, terminated, _, info = jax.vmap(aod.auto_reset, in_axes=(0, 0, 0, None, None))(
            jax.random.split(k_env, config.num_envs), state.env_state, action, data.env, config.env)
        reward = dqn.end_state_reward(reward, terminated, hparams.end_reward)
        after = info["final_obs"].view
        target_value = reward + hparams.gamma * (1.0 - terminated) * state.q[after, target].max(-1)
        q = state.q.at[view, target, action].add(hparams.lr * (target_value - state.q[view, target, action]))
        return state.replace(q=q, env_state=env_state, obs=obs, key=key), terminated

    def chunk(state: TrainState, hparams: HParams, data: dqn_data.TamData):
        state, ended = jax.lax.scan(lambda s, _: step(s, hparams, data), state, None, config.chunk_steps)
        return state, {"end_states_reached": ended.sum().astype(jnp.int32)}

    def evaluate(state: TrainState, hparams: HParams, data: dqn_data.TamData) -> dict:
        def policy(target, key, obs, t):
            return target, dqn.test_move(state.q[obs.view, target], obs, config.test_policy), ()

        return dqn_data.test_metrics(policy, evaluation.test_key(state.key), data, config.env, config.budgets,
                                     config.num_test_groups, begin=evaluation.task_target)

    return Trainer(init=init, chunk=chunk, evaluate=evaluate, num_chunks=config.num_chunks)
