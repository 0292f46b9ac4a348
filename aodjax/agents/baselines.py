"""Policies that learn nothing, and the rollout every AOD policy is run with.

Random and Forward are the history paper's baselines (Sec. IV-C): "Random: the robot randomly takes an
action from {forward, left, right, backward, clockwise rotation, counter-clockwise rotation} at each time
step"; "Forward: the robot takes forward action at each time step". Forward applies the paper's rule for
an impossible move itself (Sec. IV-B: "one of the remaining actions ... is selected ... and the forward
is always the default selection", the env's REPLACEMENT_ORDER), so it does the same whether or not the
env replaces impossible moves. Random draws uniformly over the six moves; an impossible draw is handled
by the env as the env's config says. Random_no_undo is the floor of the TAM test policy "argmax_no_undo"
(aodjax.agents.dqn): the same move rule, no_undo_moves, with a uniform draw in place of the Q-values.

A policy is a pure function `act(carry, key, obs, t) -> (carry, action, extras)`: `carry` is whatever the
policy remembers (None for the baselines), `extras` any per-step arrays it wants back (log-probabilities
for REINFORCE); `rollout` runs it for a fixed number of moves under `lax.scan`, freezing the episode once
it has ended, so it works under jit and vmap.
"""

from __future__ import annotations

from typing import Any, Callable, NamedTuple

import jax
import jax.numpy as jnp

from aodjax.actions import INVERSE, NUM_MOVES
from aodjax.envs import aod

Policy = Callable[[Any, jax.Array, aod.Obs, jax.Array], tuple[Any, jax.Array, Any]]


def random_policy(carry, key: jax.Array, obs: aod.Obs, t: jax.Array):
    """Random: one of the six moves, uniformly."""
    return carry, jax.random.randint(key, (), 0, NUM_MOVES), ()


def forward_policy(carry, key: jax.Array, obs: aod.Obs, t: jax.Array):
    """Forward: forward, or where it is impossible the first possible move of REPLACEMENT_ORDER."""
    order = jnp.asarray(aod.REPLACEMENT_ORDER)
    return carry, order[jnp.argmax(obs.mask[order])], ()


def no_undo_moves(obs: aod.Obs) -> jax.Array:
    """bool [6]: the possible moves (obs.mask) other than the inverse of the last move (GMES's rule against
    reciprocating moves, Algorithm 2); the inverse stays allowed when it is the only possible move."""
    last = obs.past_moves[-1]
    undo = (last >= 0) & (jnp.arange(NUM_MOVES) == jnp.asarray(INVERSE)[jnp.maximum(last, 0)])
    allowed = obs.mask & ~undo
    return jnp.where(allowed.any(), allowed, obs.mask)


def random_no_undo_policy(carry, key: jax.Array, obs: aod.Obs, t: jax.Array):
    """Random over no_undo_moves (uniformly; any move when none is possible)."""
    allowed = no_undo_moves(obs)
    allowed = jnp.where(allowed.any(), allowed, True)
    return carry, jax.random.categorical(key, jnp.where(allowed, 0.0, -jnp.inf)).astype(jnp.int32), ()


BASELINES: dict[str, Policy] = {"Random": random_policy, "Forward": forward_policy,
                                "Random_no_undo": random_no_undo_policy}


class Episode(NamedTuple):
    views: jax.Array    # int32 [T + 1]: view before each move and after the last (frozen once ended)
    rewards: jax.Array  # float32 [T]: env reward of each move (0 once ended)
    alive: jax.Array    # bool [T]: the move was taken (the episode had not ended before it)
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
        next_obs, next_state, reward, terminated, truncated, _ = aod.step(env_key, state, action, params, config)
        keep = lambda old, new: jnp.where(ended, old, new)  # noqa: E731
        obs, state = jax.tree.map(keep, obs, next_obs), jax.tree.map(keep, state, next_state)
        record = (state.view, jnp.where(ended, 0.0, reward), ~ended, extras)
        return (obs, state, carry, ended | terminated | truncated), record

    start_view = state.view
    inputs = (jnp.arange(num_moves), jax.random.split(key, num_moves))
    (_, _, carry, _), (views, rewards, alive, extras) = jax.lax.scan(
        move, (obs, state, carry, jnp.zeros((), bool)), inputs)
    return carry, Episode(jnp.concatenate([start_view[None], views]), rewards, alive, extras)


def no_memory(obs: aod.Obs):
    """The initial carry of a policy that remembers nothing."""
    return None


def run_tasks(act: Policy, key: jax.Array, params: aod.EnvParams, config: aod.EnvConfig,
              views: jax.Array, targets: jax.Array, num_moves: int,
              begin: Callable[[aod.Obs], Any] = no_memory) -> Episode:
    """One episode of `act` from each task (views[m], targets[m]) at once (vmap); leaves [M, ...].
    begin(first obs) gives the policy's initial carry of the episode."""

    def one(task_key, view, target):
        reset_key, run_key = jax.random.split(task_key)
        obs, state = aod.reset_to(reset_key, params, config, view, target)
        return rollout(act, begin(obs), run_key, obs, state, params, config, num_moves)[1]

    return jax.vmap(one)(jax.random.split(key, views.shape[0]), views, targets)
