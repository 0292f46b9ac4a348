"""Episode metrics shared by all agents, from per-episode arrays (numpy or JAX; usable under jit).

success: bool [E]; steps: int [E] moves taken in the episode (for a success: moves until it succeeded).
- SR  = successes / episodes (TAM paper; history paper)
- AS  = mean steps of the successful episodes, NaN when there is none (TAM paper)
- APL = mean path length counting max_steps (T) for a failure (history paper)
- SPL = mean of success * optimal / max(steps, optimal) (Anderson et al. 2018), optimal = BFS moves
  (aodjax.oracle); an episode whose goal is unreachable (optimal < 0) counts 0, one solved at its start
  (optimal = steps = 0) counts 1.
"""

from __future__ import annotations

import jax.numpy as jnp


def success_rate(success) -> jnp.ndarray:
    return jnp.mean(jnp.asarray(success, jnp.float32))


def average_steps(success, steps) -> jnp.ndarray:
    success = jnp.asarray(success, jnp.float32)
    return jnp.sum(success * jnp.asarray(steps, jnp.float32)) / jnp.sum(success)  # 0 / 0 = NaN: no success


def average_path_length(success, steps, max_steps) -> jnp.ndarray:
    return jnp.mean(jnp.where(jnp.asarray(success), jnp.asarray(steps, jnp.float32), jnp.float32(max_steps)))


def spl_terms(success, optimal, steps) -> jnp.ndarray:
    """Each episode's term of SPL, success * optimal / max(steps, optimal), with the edge cases above."""
    optimal = jnp.asarray(optimal, jnp.float32)
    longest = jnp.maximum(jnp.asarray(steps, jnp.float32), optimal)
    ratio = jnp.where(longest > 0, optimal / jnp.maximum(longest, 1.0), 1.0)
    return jnp.where(jnp.asarray(success) & (optimal >= 0), ratio, 0.0)


def spl(success, optimal, steps) -> jnp.ndarray:
    return jnp.mean(spl_terms(success, optimal, steps))


def episode_metrics(success, steps, max_steps, optimal=None) -> dict[str, jnp.ndarray]:
    """{"SR", "AS", "APL"} and, given the optimal steps, "SPL"."""
    out = {"SR": success_rate(success), "AS": average_steps(success, steps),
           "APL": average_path_length(success, steps, max_steps)}
    if optimal is not None:
        out["SPL"] = spl(success, optimal, steps)
    return out
