"""The one way an AOD policy is run and scored: learned agents and the floors alike.

A policy is a pure function `act(carry, key, obs, t) -> (carry, action, extras)`: `carry` is whatever the
policy remembers (None for the floors), `extras` any per-step arrays it wants back (log-probabilities
for REINFORCE); `rollout` runs it for a fixed number of moves under `lax.scan`, freezing the episode once
it has ended, so it works under jit and vmap. `run_tasks` runs one episode from each task, `budget_episodes`
those a test scores (cut at its move budget), `moves_to_end` reads the moves to the end state off them and
`evaluation_metrics` turns those into SR, AS and SPL. The episodes themselves are what
`aodjax episodes` draws (experiments/episodes.py).
"""

from __future__ import annotations

from typing import Any, Callable, NamedTuple

import jax
import jax.numpy as jnp

from aodjax.envs import aod
from aodjax.metrics import spl_terms

Policy = Callable[[Any, jax.Array, aod.Obs, jax.Array], tuple[Any, jax.Array, Any]]


class Episode(NamedTuple):
    views: jax.Array    # int32 [T + 1]: view before each move and after the last (frozen once ended)
    rewards: jax.Array  # float32 [T]: env reward of each move (0 once ended)
    alive: jax.Array    # bool [T]: the move was taken (the episode had not ended before it)
    arrived: jax.Array  # bool [T]: the move ended the episode at its end state (terminated, not truncated)
    moves: jax.Array    # int32 [T]: the move taken, after any replacement (an impossible one stays), -1 once ended
    extras: Any         # the policy's per-step extras, leaves [T, ...]


def rollout(act: Policy, carry, key: jax.Array, obs: aod.Obs, state: aod.EnvState,
            params: aod.EnvParams, config: aod.EnvConfig, num_moves: int) -> tuple[Any, Episode]:
    """Run `act` from (obs, state) for num_moves moves; after termination or truncation the episode
    stays frozen (no more moves, zero reward, alive False). Returns the final carry and the Episode."""

    def move(loop, inputs):
        obs, state, carry, ended = loop
        t, step_key = inputs
        act_key, env_key = jax.random.split(step_key)
        carry, action, extras = act(carry, act_key, obs, t)
        next_obs, next_state, reward, terminated, truncated, info = aod.step(env_key, state, action, params, config)
        keep = lambda old, new: jnp.where(ended, old, new)  # noqa: E731
        obs, state = jax.tree.map(keep, obs, next_obs), jax.tree.map(keep, state, next_state)
        record = (state.view, jnp.where(ended, 0.0, reward), ~ended, ~ended & terminated,
                  jnp.where(ended, -1, info["executed_action"]), extras)
        return (obs, state, carry, ended | terminated | truncated), record

    start_view = state.view
    inputs = (jnp.arange(num_moves), jax.random.split(key, num_moves))
    (_, _, carry, _), (views, rewards, alive, arrived, moves, extras) = jax.lax.scan(
        move, (obs, state, carry, jnp.zeros((), bool)), inputs)
    return carry, Episode(jnp.concatenate([start_view[None], views]), rewards, alive, arrived, moves, extras)


def no_memory(obs: aod.Obs, target: jax.Array):
    """The initial carry of a policy that remembers nothing."""
    return None


def task_target(obs: aod.Obs, target: jax.Array) -> jax.Array:
    """The initial carry of a policy that is told the task's target (the ceilings' oracle policies)."""
    return target


def run_tasks(act: Policy, key: jax.Array, params: aod.EnvParams, config: aod.EnvConfig,
              views: jax.Array, targets: jax.Array, num_moves: int,
              begin: Callable[[aod.Obs, jax.Array], Any] = no_memory) -> Episode:
    """One episode of `act` from each task (views[m], targets[m]) at once (vmap); leaves [M, ...].
    begin(first obs, target) gives the policy's initial carry of the episode."""

    def one(task_key, view, target):
        reset_key, run_key = jax.random.split(task_key)
        obs, state = aod.reset_to(reset_key, params, config, view, target)
        return rollout(act, begin(obs, target), run_key, obs, state, params, config, num_moves)[1]

    return jax.vmap(one)(jax.random.split(key, views.shape[0]), views, targets)


def budget_episodes(act: Policy, key: jax.Array, params: aod.EnvParams, config: aod.EnvConfig, views, targets,
                    budget: int, begin: Callable[[aod.Obs, jax.Array], Any] = no_memory) -> Episode:
    """run_tasks for `budget` moves, truncated there: the episodes steps_to_end scores."""
    return run_tasks(act, key, params.replace(max_steps=jnp.asarray(budget, jnp.int32)), config,
                     views, targets, budget, begin)


def moves_to_end(episodes: Episode, budget: int) -> jax.Array:
    """int32 [...]: the moves of each episode to its end state; budget + 1 where it did not reach it."""
    return jnp.where(episodes.arrived.any(-1), episodes.alive.sum(-1, dtype=jnp.int32), budget + 1)


def steps_to_end(act: Policy, key: jax.Array, params: aod.EnvParams, config: aod.EnvConfig, views, targets,
                 budget: int, begin: Callable[[aod.Obs, jax.Array], Any] = no_memory) -> jax.Array:
    """Moves each task (views[m], targets[m]) needs to reach its end state under `act`, int32 [M];
    budget + 1 where the end state is not reached within `budget` moves."""
    return moves_to_end(budget_episodes(act, key, params, config, views, targets, budget, begin), budget)


def test_key(state_key: jax.Array) -> jax.Array:
    """The key of a trained state's test episodes: drawn apart from its training's."""
    return jax.random.fold_in(state_key, 0x7e57)


def evaluation_metrics(steps, optimal, group, num_groups: int, budgets: tuple[int, ...]) -> dict:
    """Per test group g and budget b (leaves [G, len(budgets)]): SR = successes / tasks, AS = mean moves of
    the successes (NaN with none), SPL = mean of metrics.spl_terms; optimal_AS [G] =
    mean shortest path over the group's tasks."""
    per_group = lambda x: jax.ops.segment_sum(x, group, num_groups)  # noqa: E731
    tasks = per_group(jnp.ones_like(steps, jnp.float32))
    sr, as_, spl = [], [], []
    for budget in budgets:
        success = (steps <= budget).astype(jnp.float32)
        successes = per_group(success)
        sr.append(successes / tasks)
        as_.append(jnp.where(successes > 0, per_group(success * steps) / jnp.maximum(successes, 1), jnp.nan))
        spl.append(per_group(spl_terms(steps <= budget, optimal, steps)) / tasks)
    return {"SR": jnp.stack(sr, -1), "AS": jnp.stack(as_, -1), "SPL": jnp.stack(spl, -1),
            "optimal_AS": per_group(optimal.astype(jnp.float32)) / tasks}
