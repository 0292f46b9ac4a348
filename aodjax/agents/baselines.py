"""Policies that learn nothing: the floors every AOD result is read against.

Random and Forward are the history paper's baselines (Sec. IV-C): "Random: the robot randomly takes an
action from {forward, left, right, backward, clockwise rotation, counter-clockwise rotation} at each time
step"; "Forward: the robot takes forward action at each time step". Forward applies the paper's rule for
an impossible move itself (Sec. IV-B: "one of the remaining actions ... is selected ... and the forward
is always the default selection", the env's REPLACEMENT_ORDER), so it does the same whether or not the
env replaces impossible moves. Random draws uniformly over the six moves; an impossible draw is handled
by the env as the env's config says. Random_no_undo is the floor of the TAM test policy "argmax_no_undo"
(aodjax.agents.dqn): the same move rule, no_undo_moves, with a uniform draw in place of the Q-values.
Random_unvisited is the floor of the history test policy "argmax_unvisited" (aodjax.agents.history): a
uniform draw over unvisited_moves; it reads the graph's move table, so floor_policy builds it for a graph.

Each is an aodjax.evaluation.Policy (carry None, no extras), run by the same rollout as the learned agents.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

from aodjax.actions import INVERSE, NUM_MOVES
from aodjax.envs import aod
from aodjax.evaluation import Policy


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


def unvisited_moves(obs: aod.Obs, next_view: jax.Array) -> jax.Array:
    """bool [6]: the possible moves that lead neither back to the current view nor to a view of the observed
    history (the history paper's training rule against revisits, carried to test); every move when each one
    does. next_view: the graph's move table [N, 6], -1 where impossible."""
    after = jnp.where(obs.mask, next_view[obs.view], obs.view)        # impossible: counted as the current view
    seen = (after[:, None] == jnp.append(obs.past_views, obs.view)[None]).any(-1)
    return ~seen | seen.all()


def uniform_over(key: jax.Array, allowed: jax.Array) -> jax.Array:
    """One of the allowed moves (bool [6]), uniformly; any move when none is allowed."""
    allowed = jnp.where(allowed.any(), allowed, True)
    return jax.random.categorical(key, jnp.where(allowed, 0.0, -jnp.inf)).astype(jnp.int32)


def random_no_undo_policy(carry, key: jax.Array, obs: aod.Obs, t: jax.Array):
    """Random over no_undo_moves."""
    return carry, uniform_over(key, no_undo_moves(obs)), ()


def random_unvisited_policy(next_view: jax.Array) -> Policy:
    """Random over unvisited_moves on the graph with move table next_view."""
    def act(carry, key: jax.Array, obs: aod.Obs, t: jax.Array):
        return carry, uniform_over(key, unvisited_moves(obs, next_view)), ()
    return act


BASELINES: dict[str, Policy] = {"Random": random_policy, "Forward": forward_policy,
                                "Random_no_undo": random_no_undo_policy}
FLOORS = (*BASELINES, "Random_unvisited")


def floor_policy(name: str, next_view: jax.Array) -> Policy:
    """The floor `name` (one of FLOORS) on the graph with move table next_view."""
    return random_unvisited_policy(next_view) if name == "Random_unvisited" else BASELINES[name]
