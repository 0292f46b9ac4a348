"""GERMS baselines of Sec. 4: random (uniform rotations) and sequential (one direction, frame by frame)."""

from __future__ import annotations

import jax
import jax.numpy as jnp

from aodjax.envs import germs


def random_episodes(key: jax.Array, params: germs.EnvParams, config: germs.EnvConfig, steps: int,
                    revisits: str = "allowed") -> germs.Episodes:
    """Uniformly random rotations from every test frame (germs.policy_episodes).

    revisits="masked": uniform over the rotations that reach a frame not fused yet (any, if none does),
    the action set DQL chooses from with dql.Config.revisits="masked"."""
    if revisits not in ("allowed", "masked"):
        raise ValueError(f"revisits must be 'allowed' or 'masked', not {revisits!r}")

    def uniform(key, state):
        new = germs.moves_to_new_frames(state, params, config)
        allowed = new | ~new.any() | (revisits == "allowed")
        return jax.random.categorical(key, jnp.where(allowed, 0.0, -jnp.inf))
    return germs.policy_episodes(key, params, config, steps, uniform)


def random_curves(key: jax.Array, params: germs.EnvParams, config: germs.EnvConfig, steps: int,
                  revisits: str = "allowed") -> dict:
    """random_episodes' accuracy after 0..steps moves (germs.episode_accuracy)."""
    return germs.episode_accuracy(random_episodes(key, params, config, steps, revisits))


def sequential_plays(params: germs.EnvParams, steps: int) -> germs.Episodes:
    """"Always starts from the same position and moves in the same direction to the next immediate
    position" (Sec. 4), as the public code does it: from each track's first frame in pose order, the
    next frame each move; after the last frame the belief stays. One play per track (leaves [T, ...]); its
    moves are no rotation of ACTION_TICKS (-1)."""
    cumulative = jnp.cumsum(params.log_beliefs, axis=1)                    # [T, F, C]: frames 0..k fused
    lengths = jnp.sum(params.poses < germs.PAD_POSE, axis=1)
    seen = jnp.minimum(jnp.arange(steps + 1)[None, :], lengths[:, None] - 1)  # [T, steps + 1]
    fused = jnp.take_along_axis(cumulative, seen[..., None], axis=1)        # [T, steps + 1, C]
    return germs.Episodes(frames=seen.astype(jnp.int32), actions=jnp.full((seen.shape[0], steps), -1, jnp.int32),
                          log_belief=germs.normalise_log(fused),
                          correct=jnp.argmax(fused, axis=-1) == params.labels[:, None],
                          distinct=(seen + 1).astype(jnp.int32))


def sequential_accuracy(params: germs.EnvParams, steps: int) -> jax.Array:
    """sequential_plays' accuracy over tracks after 0..steps moves."""
    return germs.episode_accuracy(sequential_plays(params, steps))["accuracy"]
