"""Active object detection environment over an AVD view graph: gymnax style, pure, jit/vmap.

A task is (start view, target instance). The tables of the graph are leaves of EnvParams, passed as an
argument (never closed over); the settings that fix shapes or the program are in the static EnvConfig.

Observation (Obs): the view index (agents gather `features[obs.view]` themselves), the observed target
box (cx/W, cy/H, w/W, h/H; zeros when the target is not visible in the view), the 6-bit mask of possible
moves (aodjax.actions order), and the history_len previous views and moves in time order: entry H-1 is
the view one step ago and the move taken from it (the move executed, after any replacement), entry 0 the
oldest; -1 where the episode is shorter than H.

Detector accuracy (ODA, TAM paper Table 5): each observation, independently with probability 1 - oda,
the observed box is wrong: a box of the same width and height placed uniformly at random where it fits
inside the image (cx ~ U(w/2, 1 - w/2), cy ~ U(h/2, 1 - h/2)). A target that is not visible stays zeros.

Rewards (EnvConfig.reward):
- "tam", TAM paper Eq. 8-10 and Algorithm 1 lines 19-29: an impossible move stays in place with r = -1;
  a move that reaches the task's end state (GMES, params.end_view) gives r = +1 and terminates; any
  other move gives r = +1 if it is a_max (Eq. 9) of the current view for the target, else -1.
- "history", the history AOD paper (training section): with s = params.score[view after the move,
  target], s > success_score (0.8) terminates with r = s; when the episode ends otherwise (max_steps
  reached, or a revisit with end_on_revisit), r = s if s beats the score of the start view, else 0; every
  other step r = 0. The return of an episode is therefore its one non-zero reward (REINFORCE uses it).
  A move that is impossible (without replace_impossible) stays in place.
Options of the history paper's training strategy (apply to both rewards):
- replace_impossible: an impossible move is replaced by the first possible move in REPLACEMENT_ORDER =
  forward, left, right, backward, rotate_cw, rotate_ccw (the paper's list; "forward is always the default
  selection"); with no possible move at all the agent stays.
- end_on_revisit: reaching a view already visited in the episode (the start view included; staying in
  place counts) terminates it. Visits are remembered in a ring of the last max_visited views.
terminated (the task ended) and truncated (step count reached max_steps without termination) are apart.
Keys: auto_reset's key gives fold_in 0 to the step's ODA draw, 1 to the task draw, 2 to the reset's ODA
draw; reset's key gives 1 to the task draw and 0 to the ODA draw (fold_in, not split).
"""

from __future__ import annotations

import dataclasses
import math
from typing import Literal

import jax
import jax.numpy as jnp
import numpy as np
from flax import struct

from aodjax.actions import BACKWARD, FORWARD, LEFT, RIGHT, ROTATE_CCW, ROTATE_CW
from aodjax.gmes import MAX_MOVES, GMESResult, graph_gmes, shown_target, task_pairs
from aodjax.graph import ViewGraph
from aodjax.views import graph_best_moves

REPLACEMENT_ORDER = np.array([FORWARD, LEFT, RIGHT, BACKWARD, ROTATE_CW, ROTATE_CCW], np.int32)


@dataclasses.dataclass(frozen=True)
class EnvConfig:
    reward: Literal["tam", "history"] = "tam"
    history_len: int = 3             # H, past views and moves in the observation
    max_visited: int = 32            # ring of visited views for end_on_revisit
    replace_impossible: bool = False
    end_on_revisit: bool = False


@struct.dataclass
class EnvParams:
    next: jax.Array           # int32 [N, 6]: view reached by each move, -1 impossible
    box: jax.Array            # float32 [N, K, 4]: (cx/W, cy/H, w/W, h/H), zeros where not visible
    visible: jax.Array        # bool [N, K]
    score: jax.Array          # float32 [N, K]: detector score of the target in the view
    a_max: jax.Array          # int32 [N, K]: Eq. 9, -1 where no move has a finite score
    end_view: jax.Array       # int32 [N, K]: GMES end state, -1 none
    task_view: jax.Array      # int32 [M]: start view of each task
    task_target: jax.Array    # int32 [M]: target instance of each task
    max_steps: jax.Array      # int32 []: truncation
    oda: jax.Array            # float32 []: probability that the observed box is right
    success_score: jax.Array  # float32 []: "history" success threshold


@struct.dataclass
class Obs:
    view: jax.Array        # int32 []
    box: jax.Array         # float32 [4], after ODA noise
    mask: jax.Array        # bool [6], possible moves
    past_views: jax.Array  # int32 [H], time order (H-1 = one step ago), -1 missing
    past_moves: jax.Array  # int32 [H], move executed from past_views[i], -1 missing


@struct.dataclass
class EnvState:
    view: jax.Array           # int32 []: current view
    target: jax.Array         # int32 []: target instance
    end_view: jax.Array       # int32 []: the task's end state ("tam"), -1 none
    initial_score: jax.Array  # float32 []: detector score in the start view ("history")
    steps: jax.Array          # int32 []: moves taken
    past_views: jax.Array     # int32 [H]
    past_moves: jax.Array     # int32 [H]
    visited: jax.Array        # int32 [max_visited]: ring of visited views (slot steps % max_visited), -1 empty


def make_env_params(graph: ViewGraph, scores: np.ndarray | None = None,
                    tasks: Literal["gmes", "labelled"] | tuple[np.ndarray, np.ndarray] = "gmes",
                    max_steps: int = MAX_MOVES, oda: float = 1.0, success_score: float = 0.8,
                    max_difficulty: int = 4, visibility: str = "any_box",
                    gmes: GMESResult | None = None) -> EnvParams:
    """Tables of `graph` as EnvParams; a_max (Eq. 9) and the GMES end states computed here.

    scores: float [N, K] detector scores (the bundle's scores.npy); None gives zeros (then the "history"
    reward is always 0). tasks: "gmes" = the labelled pairs with a GMES end state other than the start
    (TAM), "labelled" = every labelled (view, target) pair, difficulty <= max_difficulty (history paper),
    or explicit (views [M], targets [M]). visibility: the GMES visibility rule of a_max and the end states
    (aodjax.gmes.VISIBILITY_RULES, docs/decisions.md D3.3). gmes: graph_gmes(graph, max_difficulty,
    visibility=visibility) if the caller has it already."""
    result = graph_gmes(graph, max_difficulty, visibility=visibility) if gmes is None else gmes
    if isinstance(tasks, str):
        if tasks == "gmes":
            tasks = task_pairs(result)
        elif tasks == "labelled":
            tasks = np.nonzero(graph.labelled(max_difficulty))
        else:
            raise ValueError(f"tasks must be 'gmes', 'labelled' or (views, targets), not {tasks!r}")
    task_view, task_target = (np.asarray(t, np.int32) for t in tasks)
    if task_view.size == 0:
        raise ValueError("make_env_params: no tasks (no labelled target with an end state in this graph)")
    if scores is None:
        scores = np.zeros(graph.visible.shape, np.float32)
    return EnvParams(
        next=jnp.asarray(graph.next, jnp.int32), box=jnp.asarray(graph.normalised_boxes()),
        visible=jnp.asarray(graph.visible), score=jnp.asarray(scores, jnp.float32),
        a_max=graph_best_moves(graph, shown_target(graph, visibility, max_difficulty)), end_view=result.end_view,
        task_view=jnp.asarray(task_view), task_target=jnp.asarray(task_target),
        max_steps=jnp.asarray(max_steps, jnp.int32), oda=jnp.asarray(oda, jnp.float32),
        success_score=jnp.asarray(success_score, jnp.float32))


def _lookup(table: jax.Array, view: jax.Array, target: jax.Array | None = None) -> jax.Array:
    """table[view] of a [N, ...] table, or table[view, target] of a [N, K, ...] one, gathered one element
    at a time from the flattened table (one single-element gather per entry of the row, by flat index:
    a 2-D index costs a clamp per coordinate)."""
    index = view if target is None else view * table.shape[1] + target
    row_shape = table.shape[1 if target is None else 2:]
    row_size = math.prod(row_shape)
    flat = table.reshape(-1)
    if row_size == 1:
        return flat[index].reshape(row_shape)
    return jnp.stack([flat[index * row_size + i] for i in range(row_size)], -1).reshape(row_shape)


def observed_box(key: jax.Array, params: EnvParams, view: jax.Array, target: jax.Array) -> jax.Array:
    """The target box seen by a detector of accuracy params.oda (module docstring)."""
    box = _lookup(params.box, view, target)

    def detect(key):
        draw = jax.random.uniform(key, (3,))
        wrong = draw[0] >= params.oda                            # probability 1 - oda
        size = box[2:]
        wrong_box = jnp.concatenate([size / 2 + draw[1:] * (1 - size), size])
        return jnp.where(wrong & _lookup(params.visible, view, target), wrong_box, box)

    # oda = 1 never corrupts: skip the draws (a real branch unless oda itself is vmapped)
    return jax.lax.cond(params.oda < 1, detect, lambda _: box, key)


def _observe(key: jax.Array, state: EnvState, params: EnvParams) -> Obs:
    return Obs(view=state.view, box=observed_box(key, params, state.view, state.target),
               mask=_lookup(params.next, state.view) >= 0, past_views=state.past_views, past_moves=state.past_moves)


def reset_to(key: jax.Array, params: EnvParams, config: EnvConfig, view: jax.Array, target: jax.Array
             ) -> tuple[Obs, EnvState]:
    """Start the task (view, target); key draws the ODA noise of the first observation."""
    view = jnp.asarray(view, jnp.int32)
    target = jnp.asarray(target, jnp.int32)
    state = EnvState(view=view, target=target, end_view=_lookup(params.end_view, view, target),
                     initial_score=_lookup(params.score, view, target), steps=jnp.zeros((), jnp.int32),
                     past_views=jnp.full((config.history_len,), -1, jnp.int32),
                     past_moves=jnp.full((config.history_len,), -1, jnp.int32),
                     visited=jnp.full((config.max_visited,), -1, jnp.int32).at[0].set(view))
    return _observe(key, state, params), state


def _draw_task(key: jax.Array, params: EnvParams) -> jax.Array:
    """A task index uniform over the M tasks: the first word of fold_in(key, 1) (a threefry output)
    modulo M, bias below M / 2^32. auto_reset draws one for every env at every step, and under vmap on
    the CPU each threefry call is a while loop of its own; jax.random.randint would add three."""
    word = jax.random.key_data(jax.random.fold_in(key, 1)).reshape(-1)[0]
    return (word % jnp.uint32(params.task_view.shape[0])).astype(jnp.int32)


def reset(key: jax.Array, params: EnvParams, config: EnvConfig) -> tuple[Obs, EnvState]:
    """Start a task drawn uniformly from params.task_view / task_target."""
    task = _draw_task(key, params)
    view, target = params.task_view[task], params.task_target[task]
    return reset_to(jax.random.fold_in(key, 0), params, config, view, target)


def step(key: jax.Array, state: EnvState, action: jax.Array, params: EnvParams, config: EnvConfig
         ) -> tuple[Obs, EnvState, jax.Array, jax.Array, jax.Array, dict[str, jax.Array]]:
    """One move. Returns (obs, state, reward, terminated, truncated, info); info: success (end state
    reached / score above success_score), moved (a possible move was taken; False = stayed),
    executed_action (after replacement), revisit (the new view was visited before), score (detector
    score of the target in the new view)."""
    action = jnp.asarray(action, jnp.int32)
    if config.replace_impossible:
        possible = _lookup(params.next, state.view) >= 0
        order = jnp.asarray(REPLACEMENT_ORDER)
        first_possible = order[jnp.argmax(possible[order])]
        action = jnp.where(possible[action] | ~possible.any(), action, first_possible)
    after = _lookup(params.next, state.view, action)                      # -1: impossible
    moved = after >= 0
    view = jnp.where(moved, after, state.view)                            # impossible: stay (Alg. 1 l. 22)
    steps = state.steps + 1
    revisit = (state.visited == view).any()
    ends_on_revisit = revisit & config.end_on_revisit
    score = _lookup(params.score, view, state.target)

    if config.reward == "tam":
        success = moved & (view == state.end_view)                            # Alg. 1 line 24
        on_a_max = action == _lookup(params.a_max, state.view, state.target)          # Eq. 8 with Eq. 9
        reward = jnp.where(~moved, -1.0, jnp.where(success | on_a_max, 1.0, -1.0))
    elif config.reward == "history":
        success = score > params.success_score
        episode_ends = success | ends_on_revisit | (steps >= params.max_steps)
        reward = jnp.where(success | (episode_ends & (score > state.initial_score)), score, 0.0)
    else:
        raise ValueError(f"EnvConfig.reward must be 'tam' or 'history', not {config.reward!r}")
    terminated = success | ends_on_revisit
    truncated = (steps >= params.max_steps) & ~terminated

    state = state.replace(
        view=view, steps=steps,
        past_views=jnp.concatenate([state.past_views, state.view[None]])[1:],
        past_moves=jnp.concatenate([state.past_moves, action[None]])[1:],
        visited=jnp.where(jnp.arange(config.max_visited) == steps % config.max_visited, view, state.visited))
    info = {"success": success, "moved": moved, "executed_action": action, "revisit": revisit, "score": score}
    return _observe(key, state, params), state, reward.astype(jnp.float32), terminated, truncated, info


def auto_reset(key: jax.Array, state: EnvState, action: jax.Array, params: EnvParams, config: EnvConfig
               ) -> tuple[Obs, EnvState, jax.Array, jax.Array, jax.Array, dict[str, jax.Array]]:
    """step, then (as gymnax) a fresh task from reset where the episode ended; the observation before
    the reset is info["final_obs"] (for bootstrapping a truncated episode)."""
    step_key, reset_key = _noise_keys(key, params)
    final_obs, next_state, reward, terminated, truncated, info = step(step_key, state, action, params, config)
    done = terminated | truncated
    task = _draw_task(key, params)
    # Envs that go on pass (view 0, target 0) through reset_to and discard the result: its gathers then
    # all read the same few cache lines, and only the envs that start a task read random places of the
    # large tables (cache misses that were the largest part of a step when every env read them).
    _, reset_state = reset_to(reset_key, params, config, jnp.where(done, params.task_view[task], 0),
                              jnp.where(done, params.task_target[task], 0))
    pick = lambda fresh, old: jnp.where(done, fresh, old)  # noqa: E731
    state = jax.tree.map(pick, reset_state, next_state)
    # the observation of the state kept, with the key its own step or reset would have used: the same
    # values as picking between the two observations, for one set of lookups instead of two (final_obs
    # is left to XLA to drop where the caller does not read it)
    obs = _observe(pick(reset_key, step_key), state, params)
    return obs, state, reward, terminated, truncated, {**info, "final_obs": final_obs}


def _noise_keys(key: jax.Array, params: EnvParams) -> tuple[jax.Array, jax.Array]:
    """The keys of auto_reset's two ODA draws (the step's observation, the reset's), derived only where
    the detector is noisy: with oda = 1 observed_box draws nothing, the keys go unused, and each
    derivation would be a threefry while loop per step on the CPU."""
    derive = lambda key: (jax.random.fold_in(key, 0), jax.random.fold_in(key, 2))  # noqa: E731
    return jax.lax.cond(params.oda < 1, derive, lambda key: (key, key), key)
