"""The two environments as gymnax Environments (gymnax.environments.environment.Environment), for agents
written against gymnax: `aodjax.make(name)` builds them (aodjax/registry.py).

Each class wraps the functional API of its module (aodjax/envs/aod.py, germs.py), which stays the one
definition of the transition: `step` is the module's `auto_reset` (its key scheme, its task draw),
`reset` its `reset`, `step_env` its `step` without the time limit, as gymnax's base class asks. step
returns gymnax's six values (obs, state, reward, terminated, truncated, info); info holds the module's
entries, terminated and truncated, and final_observation, the observation before an auto-reset.

Observations of AODEnv (observation=):
- "vector" (the default): one float32 vector, what a generic agent takes in: the view's feature row
  (gathered inside the env from AODParams.features), the observed box (after ODA noise) as
  (box - box_shift) * box_scale, the 6 possible-move flags, and the history_len past moves one-hot
  (6 each; zeros where the episode is shorter). Dimension D + 10 + 6 H.
- "index": the module's Obs (view index, box, mask, past views and moves), for agents that gather
  features themselves, as the project's own do.
GermsEnv's observation is the module's: the fused belief (and, with "belief_and_pose", the wrist's place).
"""

from __future__ import annotations

import copy
from functools import partial
from typing import Literal

import jax
import jax.numpy as jnp
from flax import struct
from gymnax.environments import environment, spaces
from gymnax.wrappers.compat import LegacyStepAPIWrapper

from aodjax.actions import NUM_MOVES
from aodjax.envs import aod, germs

OBSERVATIONS = ("vector", "index")


@struct.dataclass
class AODParams:
    env: aod.EnvParams      # the graph's tables and the task set (training or test tasks)
    features: jax.Array     # float32 [N, D]: the state space's feature of every view, normalised
    box_shift: jax.Array    # float32 [4]: the vector observation holds (box - box_shift) * box_scale
    box_scale: jax.Array    # float32 [4]

    @property
    def max_steps_in_episode(self) -> jax.Array:
        return self.env.max_steps


def _with_flags(info: dict, terminated, truncated, final_observation) -> dict:
    info = {key: value for key, value in info.items() if key != "final_obs"}
    return {**info, "terminated": terminated, "truncated": truncated, "final_observation": final_observation}


class _NamedEnvironment(environment.Environment):
    """What both envs share: a name and the params they were made with."""

    _name: str
    _default_params: object

    @property
    def name(self) -> str:
        return self._name

    @property
    def default_params(self):
        return self._default_params


class AODEnv(_NamedEnvironment):
    """Active object detection over an AVD view graph (aodjax/envs/aod.py): 6 moves, TAM or history reward."""

    def __init__(self, config: aod.EnvConfig, params: AODParams, observation: Literal["vector", "index"] = "vector",
                 name: str = "AVD"):
        if observation not in OBSERVATIONS:
            raise ValueError(f"observation must be one of {', '.join(OBSERVATIONS)}, not {observation!r}")
        self.config = config
        self.observation = observation
        self._default_params = params
        self._name = name

    @property
    def num_actions(self) -> int:
        return NUM_MOVES

    def observe_obs(self, obs: aod.Obs, params: AODParams):
        """The observation of `self.observation` for the module's Obs."""
        if self.observation == "index":
            return obs
        past_moves = jax.nn.one_hot(obs.past_moves, NUM_MOVES, dtype=jnp.float32).reshape(-1)  # -1: zeros
        box = (obs.box - params.box_shift) * params.box_scale
        return jnp.concatenate([params.features[obs.view], box, obs.mask.astype(jnp.float32), past_moves])

    @partial(jax.jit, static_argnames=("self",))
    def step(self, key: jax.Array, state: aod.EnvState, action, params: AODParams | None = None):
        params = self.default_params if params is None else params
        obs, state, reward, terminated, truncated, info = aod.auto_reset(key, state, action, params.env, self.config)
        final = self.observe_obs(info["final_obs"], params)
        return (self.observe_obs(obs, params), state, reward, terminated, truncated,
                _with_flags(info, terminated, truncated, final))

    @partial(jax.jit, static_argnames=("self",))
    def reset(self, key: jax.Array, params: AODParams | None = None):
        return self.reset_env(key, self.default_params if params is None else params)

    def step_env(self, key, state, action, params: AODParams):
        obs, state, reward, terminated, _, info = aod.step(key, state, action, params.env, self.config)
        return self.observe_obs(obs, params), state, reward, terminated, info

    def reset_env(self, key, params: AODParams):
        obs, state = aod.reset(key, params.env, self.config)
        return self.observe_obs(obs, params), state

    def is_truncated(self, state: aod.EnvState, params: AODParams) -> jax.Array:
        return state.steps >= params.env.max_steps

    def action_space(self, params: AODParams | None = None) -> spaces.Discrete:
        return spaces.Discrete(NUM_MOVES)

    def observation_space(self, params: AODParams | None = None) -> spaces.Space:
        params = self.default_params if params is None else params
        history = self.config.history_len
        if self.observation == "vector":
            size = params.features.shape[1] + 4 + NUM_MOVES + NUM_MOVES * history
            return spaces.Box(-jnp.inf, jnp.inf, (size,), jnp.float32)
        num_views = params.env.next.shape[0]
        return spaces.Dict({"view": spaces.Discrete(num_views), "box": spaces.Box(0.0, 1.0, (4,), jnp.float32),
                            "mask": spaces.Box(0, 1, (NUM_MOVES,), jnp.bool_),
                            "past_views": spaces.Box(-1, num_views - 1, (history,), jnp.int32),
                            "past_moves": spaces.Box(-1, NUM_MOVES - 1, (history,), jnp.int32)})


class GermsEnv(_NamedEnvironment):
    """Active recognition on GERMS (aodjax/envs/germs.py): 10 wrist rotations over one arm's tracks."""

    def __init__(self, config: germs.EnvConfig, params: germs.EnvParams, name: str = "GERMS"):
        self.config = config
        self._default_params = params
        self._name = name

    @property
    def num_actions(self) -> int:
        return germs.NUM_ACTIONS

    @partial(jax.jit, static_argnames=("self",))
    def step(self, key: jax.Array, state: germs.EnvState, action, params: germs.EnvParams | None = None):
        params = self.default_params if params is None else params
        obs, state, reward, terminated, truncated, info = germs.auto_reset(key, state, action, params, self.config)
        return obs, state, reward, terminated, truncated, _with_flags(info, terminated, truncated, info["final_obs"])

    @partial(jax.jit, static_argnames=("self",))
    def reset(self, key: jax.Array, params: germs.EnvParams | None = None):
        return self.reset_env(key, self.default_params if params is None else params)

    def step_env(self, key, state, action, params: germs.EnvParams):
        obs, state, reward, terminated, _, info = germs.step(key, state, action, params, self.config)
        return obs, state, reward, terminated, info

    def reset_env(self, key, params: germs.EnvParams):
        return germs.reset(key, params, self.config)

    def is_truncated(self, state: germs.EnvState, params: germs.EnvParams) -> jax.Array:
        return state.steps >= params.max_steps

    def action_space(self, params: germs.EnvParams | None = None) -> spaces.Discrete:
        return spaces.Discrete(germs.NUM_ACTIONS)

    def observation_space(self, params: germs.EnvParams | None = None) -> spaces.Box:
        params = self.default_params if params is None else params
        return spaces.Box(0.0, 1.0, (germs.observation_size(params, self.config),), jnp.float32)


class LegacyStepAPI(LegacyStepAPIWrapper):
    """gymnax's LegacyStepAPIWrapper: the five-value step (obs, state, reward, done, info) of gymnax 0.x,
    which agents written before gymnax 1.0 (rejax among them) unpack. It adds only a deep copy, which the
    parent lacks (its __getattr__ recurses on a copy not yet given its env) and rejax's create makes of
    its whole config, the env included."""

    def __deepcopy__(self, memo):
        return type(self)(copy.deepcopy(self._env, memo))
