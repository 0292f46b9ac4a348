"""TAM and the DQN family for robot active object detection (Liu et al. 2023; the readings this code
takes are docs/decisions.md D3).

One agent, one mechanism. The methods of Table 3 and Table 7 are settings of three HParams leaves, so
one compiled program trains all of them side by side under vmap:

    method          double-Q target   dueling head   action memory (Algorithm 1 lines 16-18, 36-38)
    DQN, RTA        no                no             none
    DDQN            yes               no             none
    DQN_dueling     no                yes            none
    D3QN            yes               yes            none
    TAM             no                no             per_state (the default reading)
    TAM_literal     no                no             literal

Model (Sec. 3.1, Fig. 2): concat(frozen view feature, box) -> Dense(64), ReLU -> 6 Q-values, the two
input groups scaled as NORMALISATIONS says ("balanced" by default, "none" is the printed model).
The dueling head (DQN_dueling, D3QN) adds a value output on the same hidden layer:
Q = V + A - mean(A), A being the 6 outputs that are Q itself without the dueling head. The CNN is frozen
and precomputed (`data.features`: rgb, depth or both concatenated, one row per view).

Targets: y = r + gamma * Q_t(s', a') with no bootstrap after the end state (a truncated episode still
bootstraps); a' = argmax Q_t(s') (DQN) or argmax Q_e(s') (double Q-learning, van Hasselt et al. 2016).
Loss: mean squared TD error over the minibatch; optimiser RMSProp (decay 0.9, optax's defaults).
Schedule (Algorithm 1, N_s counting environment steps, docs/decisions.md D3.4): random actions while
N_s <= 200, then epsilon-greedy; one minibatch update per step once N_s > 2000; the target network
copied when N_s % 2000 == 0. `Trainer.init` runs steps 1..learning_starts (nothing is learnt before
N_s > 2000, so they only fill the memory); every chunk then runs `chunk_steps` agent steps, one agent
step = one environment step + one minibatch update. Table 3 = 10 chunks of 465 = 4650 learning steps;
Fig. 8 evaluates after every chunk.

Test policy (Config.test_policy; the paper does not print one): "argmax" = greedy over the six Q-values;
"argmax_no_undo" (our default) = greedy over the possible moves (obs.mask) other than the inverse of the
last move (baselines.no_undo_moves, GMES's own rule against reciprocating moves). The state (feature, box)
is Markov and the plain greedy policy deterministic (ODA 1), so one impossible move (stay, same state) or
one A -> B -> A pair repeats until the budget ends. experiments/configs/tam_table3_argmax.toml runs
Table 3 under plain argmax beside the floors, for the comparison.

Test network (Config.test_network): Algorithm 1 line 44 returns Q_t(theta_t), but Fig. 8 tests every 465
learning steps and its curves move between the 2000-step target syncs, which a test of theta_t would not,
so "online" (theta_e, our default) is tested; "target" tests theta_t. Detector accuracy: HParams.oda
draws the boxes the agent learns from, test_oda those it is tested with (Table 5 reports both readings).

Action memory readings (docs/decisions.md D3.5): `literal` keeps action_list and continue_search for the whole
episode as printed; `per_state` gives them to the current view: both are reset (list full, flag down)
whenever the view changes, so only the moves already tried from this view without leaving it (the
impossible ones) are excluded, and a new view starts with an epsilon-greedy choice. Resetting the flag
too is our decision: with the flag kept, every move after the first of an episode would be drawn from a
full list at random and lines 11-15 would never act again.
"""

from __future__ import annotations

import dataclasses
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np
import optax
from flax import struct

from aodjax.config import POSITIVE, UNIT, check_ranges
from aodjax.actions import NUM_MOVES
from aodjax.agents.baselines import no_undo_moves
from aodjax.agents.dqn_data import TamData, episode_metrics, network_box, test_episodes
from aodjax.agents.dqn_network import embed_views, init_network, q_head, q_values
from aodjax.envs import aod
from aodjax.evaluation import test_key
from aodjax.jax_helpers import batch_min, where_any
from aodjax.replay import Replay, Transition, replay_add, replay_init, replay_sample
from aodjax.trainer import Trainer

MEMORY_NONE, MEMORY_LITERAL, MEMORY_PER_STATE = 0, 1, 2
READINGS = {"literal": MEMORY_LITERAL, "per_state": MEMORY_PER_STATE}

METHODS = {
    "DQN": dict(double=False, dueling=False, action_memory=MEMORY_NONE),
    "RTA": dict(double=False, dueling=False, action_memory=MEMORY_NONE),
    "DDQN": dict(double=True, dueling=False, action_memory=MEMORY_NONE),
    "DQN_dueling": dict(double=False, dueling=True, action_memory=MEMORY_NONE),
    "D3QN": dict(double=True, dueling=True, action_memory=MEMORY_NONE),
    "TAM": dict(double=False, dueling=False, action_memory=MEMORY_PER_STATE),
    "TAM_per_state": dict(double=False, dueling=False, action_memory=MEMORY_PER_STATE),
    "TAM_literal": dict(double=False, dueling=False, action_memory=MEMORY_LITERAL),
}
TEST_POLICIES = ("argmax", "argmax_no_undo")
TEST_NETWORKS = ("online", "target")
TEST_SETTINGS = ("budgets", "test_policy", "test_network")   # the Config fields only Trainer.evaluate reads


@dataclasses.dataclass(frozen=True)
class Config:
    """Static, shape-setting settings (Table 2 defaults)."""
    hidden: int = 64                 # hidden layer of the MLP
    batch_size: int = 64             # minibatch
    memory_size: int = 2000          # replay memory
    random_steps: int = 200          # Algorithm 1 line 11: random actions while N_s <= 200
    learning_starts: int = 2000      # line 32: learn once N_s > 2000
    target_sync: int = 2000          # line 39: theta_t <- theta_e when N_s % 2000 == 0
    chunk_steps: int = 465           # agent steps (= learning steps) per chunk
    num_chunks: int = 10             # 10 x 465 = the 4650 learning steps of Table 3
    budgets: tuple[int, ...] = (25, 50, 100)  # test move budgets; SR/AS/SPL reported at each
    num_test_groups: int = 2         # test scans (Home_001_2, Home_005_2), rows of the test metrics
    test_policy: str = "argmax_no_undo"   # TEST_POLICIES (module docstring); "argmax" = plain greedy
    test_network: str = "online"     # TEST_NETWORKS: the network tested (module docstring)

    def __post_init__(self):
        if min(self.hidden, self.batch_size, self.memory_size, self.chunk_steps, self.num_chunks) < 1:
            raise ValueError("hidden, batch_size, memory_size, chunk_steps and num_chunks must be >= 1")
        if self.memory_size < self.batch_size:
            raise ValueError(f"memory_size = {self.memory_size} is smaller than batch_size = {self.batch_size}: "
                             f"the replay memory must hold at least one minibatch")
        if not 1 <= self.learning_starts or self.target_sync < 1 or not self.budgets:
            raise ValueError("learning_starts and target_sync must be >= 1 and budgets not empty")
        if self.test_policy not in TEST_POLICIES:
            raise ValueError(f"test_policy {self.test_policy!r}, expected one of {', '.join(TEST_POLICIES)}")
        if self.test_network not in TEST_NETWORKS:
            raise ValueError(f"test_network {self.test_network!r}, expected one of {', '.join(TEST_NETWORKS)}")

    @property
    def env(self) -> aod.EnvConfig:
        """The env's static settings: Eq. 8 reward, an impossible move stays with -1 (no replacement); TAM has
        no revisit rule, so the ring of visited views is one slot (unused)."""
        return aod.EnvConfig(reward="tam", max_visited=1)


@struct.dataclass
class HParams:
    """Vmappable leaves: a row per run of a sweep."""
    lr: Any = 0.001                   # Table 2
    gamma: Any = 0.9                  # Table 2 "reward decay"
    epsilon: Any = 0.1                # probability of a random action after N_s > 200 (Table 2 has none)
    oda: Any = 1.0                    # detector accuracy (Table 5) in training
    test_oda: Any = 1.0               # detector accuracy at test; with_test_oda makes it oda unless given
    double: Any = False               # double-Q target (DDQN, D3QN)
    dueling: Any = False              # dueling head (DQN_dueling, D3QN)
    action_memory: Any = MEMORY_NONE  # MEMORY_NONE (RTA and the baselines), MEMORY_LITERAL, MEMORY_PER_STATE
    end_reward: Any = 1.0             # reward of the move that reaches the end state (end_state_reward);
    # 1.0 = Eq. 8 as printed


# The scalars a config sets, with their ranges (the method sets the rest).
SHARED_HPARAMS = {"lr": POSITIVE, "gamma": UNIT, "epsilon": UNIT, "oda": UNIT, "test_oda": UNIT}


def check_hparams(hparams: HParams) -> HParams:
    """ValueError naming the first shared scalar that is not a number in its range (SHARED_HPARAMS)."""
    return check_ranges(hparams, SHARED_HPARAMS)


def with_test_oda(values: dict) -> dict:
    """HParams values with test_oda = oda where test_oda is not given (tested as trained)."""
    return {"test_oda": values.get("oda", HParams.oda), **values}


def hparams_for(method: str, **overrides) -> HParams:
    """HParams of a named method (METHODS), float32/int32/bool leaves, with overrides (lr, epsilon, oda...)."""
    if method not in METHODS:
        raise ValueError(f"unknown method {method!r}; known: {', '.join(METHODS)}")
    values = with_test_oda({**METHODS[method], **overrides})
    defaults = HParams()
    leaves = {f.name: values.get(f.name, getattr(defaults, f.name)) for f in dataclasses.fields(HParams)}
    dtypes = {"double": bool, "dueling": bool, "action_memory": np.int32}
    return HParams(**{k: np.asarray(v, dtypes.get(k, np.float32)) for k, v in leaves.items()})


def td_target(reward, terminated, q_next_target, q_next_online, gamma, double) -> jax.Array:
    """y = r + gamma * Q_t(s', a') (no bootstrap after the end state); a' = argmax_a Q_t(s', a), or with the
    double-Q target argmax_a Q_e(s', a)."""
    next_action = jnp.where(double, jnp.argmax(q_next_online, -1), jnp.argmax(q_next_target, -1))
    bootstrap = jnp.take_along_axis(q_next_target, next_action[..., None], -1)[..., 0]
    return reward + gamma * (1.0 - terminated) * bootstrap


def minibatch_targets(params, target_params, target_embedded, batch: Transition, data: TamData, hparams: HParams
                      ) -> jax.Array:
    """td_target of the minibatch. Q_t(s') from target_embedded = embed_views(target_params, data.features)
    (TrainState); the evaluation network's forward on s' only runs for double-Q (where_any: a run or a
    vmapped batch of runs without the double-Q target skips it)."""
    next_box = network_box(data, batch.next_box)
    q_next_target = q_head(target_params, target_embedded[batch.next_view], next_box, hparams.dueling)
    q_next_online = where_any(hparams.double, lambda p, features, view, box, dueling: q_values(
        p, features[view], box, dueling), (params, data.features, batch.next_view, next_box, hparams.dueling),
        q_next_target)
    return td_target(batch.reward, batch.terminated, q_next_target, q_next_online, hparams.gamma, hparams.double)


def td_loss(params, batch: Transition, target, data: TamData, hparams: HParams):
    """Mean squared TD error of the minibatch against its fixed targets (minibatch_targets)."""
    q = q_values(params, data.features[batch.view], network_box(data, batch.box), hparams.dueling)
    q_taken = jnp.take_along_axis(q, batch.action[:, None], -1)[:, 0]
    return jnp.mean(jnp.square(q_taken - target))


OPTIMIZER = optax.scale_by_rms(decay=0.9, eps=1e-8)   # RMSProp; the learning rate (a leaf) is applied after


# --------------------------------------------------------------------------------------------- agent
@struct.dataclass
class TrainState:
    params: dict                  # theta_e, the evaluation network
    target_params: dict           # theta_t
    target_embedded: jax.Array    # [N, hidden]: embed_views(theta_t, data.features), the feature part of the
    # target network's hidden layer for every view. theta_t changes only at a sync (every 2000 steps), so
    # embedding all N views then replaces a minibatch forward of the feature layer at every step
    opt_state: Any
    replay: Replay                # the storage S
    env_state: aod.EnvState
    obs: aod.Obs                  # s_t
    action_list: jax.Array        # bool [6]: moves still in the list (Algorithm 1 line 9)
    continue_search: jax.Array    # bool (line 8)
    env_steps: jax.Array          # int32: N_s
    key: jax.Array


def end_state_reward(reward, terminated, end_reward):
    """The reward with that of reaching the end state replaced by end_reward. Eq. 8 pays +1 there, as for
    any a_max move; with gamma 0.9 a walk along a_max that never ends is then worth up to 1 / (1 - gamma)
    = 10 against 1 for ending, so Q-learning need not prefer the end state; an end_reward above
    1 / (1 - gamma) makes ending worth more than going on (a variant, not in the paper)."""
    return jnp.where(terminated, end_reward, reward)


def training_env(hparams: HParams, data: TamData) -> aod.EnvParams:
    return data.env.replace(oda=jnp.asarray(hparams.oda, jnp.float32))


def select_action(key, state: TrainState, hparams: HParams, data: TamData, config: Config) -> jax.Array:
    """Algorithm 1 lines 11-18."""
    k_explore, k_random, k_list = jax.random.split(key, 3)
    q = q_values(state.params, data.features[state.obs.view], network_box(data, state.obs.box), hparams.dueling)
    explore = (state.env_steps <= config.random_steps) | (jax.random.uniform(k_explore) < hparams.epsilon)
    action = jnp.where(explore, jax.random.randint(k_random, (), 0, NUM_MOVES), jnp.argmax(q))  # 11-15
    from_list = (hparams.action_memory != MEMORY_NONE) & state.continue_search & state.action_list.any()
    listed = jax.random.categorical(k_list, jnp.where(state.action_list, 0.0, -jnp.inf))  # a_s from the list
    return jnp.where(from_list, listed, action).astype(jnp.int32)                      # 16-18


def update_action_memory(state: TrainState, action, obs_after: aod.Obs, terminated, episode_over, hparams):
    """Algorithm 1 lines 21 and 27 (continue_search), 36-38 (remove a_t), 7-9 (a new episode) and the
    per_state reading (a new view starts a new memory)."""
    continue_search = state.continue_search | ~terminated                              # lines 21, 27
    action_list = jnp.where(continue_search, state.action_list & (jnp.arange(NUM_MOVES) != action),
                            state.action_list)                                        # lines 36-38
    new_view = obs_after.view != state.obs.view
    fresh = episode_over | ((hparams.action_memory == MEMORY_PER_STATE) & new_view)  # lines 7-9 / per_state
    return jnp.where(fresh, True, action_list), jnp.where(fresh, False, continue_search)


def interact(state: TrainState, hparams: HParams, data: TamData, config: Config) -> TrainState:
    """One environment step, Algorithm 1 lines 4 and 11-31, 36-38."""
    key, k_action, k_env = jax.random.split(state.key, 3)
    env_steps = state.env_steps + 1                                                  # line 4
    state = state.replace(env_steps=env_steps)
    action = select_action(k_action, state, hparams, data, config)                   # lines 11-18
    obs, env_state, reward, terminated, truncated, info = aod.auto_reset(            # lines 19-29
        k_env, state.env_state, action, training_env(hparams, data), config.env)
    after = info["final_obs"]                                                        # s_{t+1}
    reward = end_state_reward(reward, terminated, hparams.end_reward)
    transition = Transition(view=state.obs.view, box=state.obs.box, action=action, reward=reward,
                            next_view=after.view, next_box=after.box, terminated=terminated)
    replay = replay_add(state.replay, transition)                                    # line 30
    action_list, continue_search = update_action_memory(
        state, action, after, terminated, terminated | truncated, hparams)
    state = state.replace(replay=replay, env_state=env_state, obs=obs, action_list=action_list,  # line 31
                          continue_search=continue_search, key=key)
    return state


def learn(state: TrainState, hparams: HParams, data: TamData, config: Config):
    """One minibatch update, lines 32-35 (the target sync, lines 39-41, is train_steps')."""
    key, k_batch = jax.random.split(state.key)
    batch = replay_sample(state.replay, k_batch, config.batch_size)                  # line 33
    target = minibatch_targets(state.params, state.target_params, state.target_embedded, batch, data, hparams)
    loss, grads = jax.value_and_grad(td_loss)(state.params, batch, target, data, hparams)
    scaled, opt_state = OPTIMIZER.update(grads, state.opt_state)                     # line 34, RMSProp
    params = jax.tree.map(lambda p, u: p - hparams.lr * u, state.params, scaled)
    state = state.replace(params=params, opt_state=opt_state, key=key)
    return state, {"loss": loss, "batch_positives": jnp.sum(batch.reward > 0).astype(jnp.int32)}


def train_steps(state: TrainState, hparams: HParams, data: TamData, config: Config, num_steps: int):
    """num_steps agent steps (lines 4-38: an environment step, then a minibatch update), each followed by the
    target sync of lines 39-41 where N_s % target_sync == 0. The syncs run between stretches of steps, not
    as a conditional inside every step, which the loop over steps then holds none of. Under vmap the runs
    share the stretches: each ends at the earliest sync due in any run (batch_min) and syncs the runs
    whose N_s is due (sync_target). Returns the state and the steps' logs, leaves [num_steps]."""

    def one_step(i, carry):
        state, log = carry
        state, metrics = learn(interact(state, hparams, data, config), hparams, data, config)
        return state, jax.tree.map(lambda buf, value: buf.at[i].set(value), log, metrics)

    def stretch(carry):
        state, done, log = carry
        until_sync = batch_min(config.target_sync - state.env_steps % config.target_sync)   # 1..target_sync
        end = jnp.minimum(num_steps, done + until_sync)
        state, log = jax.lax.fori_loop(done, end, one_step, (state, log))
        return sync_target(state, state.env_steps % config.target_sync == 0, data), end, log   # lines 39-41

    log = {"loss": jnp.zeros(num_steps, jnp.float32), "batch_positives": jnp.zeros(num_steps, jnp.int32)}
    state, _, log = jax.lax.while_loop(lambda carry: carry[1] < num_steps, stretch,
                                       (state, jnp.zeros((), jnp.int32), log))
    return state, log


def sync_target(state: TrainState, sync, data: TamData) -> TrainState:
    """theta_t <- theta_e where `sync` (line 40), with the target embedding of every view."""
    target_params, target_embedded = where_any(
        sync, lambda p, features: (p, embed_views(p, features)), (state.params, data.features),
        (state.target_params, state.target_embedded))
    return state.replace(target_params=target_params, target_embedded=target_embedded)


def make_train(config: Config = Config()) -> Trainer:

    def init(key, hparams: HParams, data: TamData) -> TrainState:
        """Line 1-2 (networks, N_s = 0), then N_s = 1..learning_starts: steps that only fill the memory."""
        k_params, k_env, key = jax.random.split(key, 3)
        params = init_network(k_params, data.features.shape[-1], config.hidden)
        obs, env_state = aod.reset(k_env, training_env(hparams, data), config.env)
        state = TrainState(params=params, target_params=params,
                           target_embedded=embed_views(params, data.features), opt_state=OPTIMIZER.init(params),
                           replay=replay_init(config.memory_size), env_state=env_state, obs=obs,
                           action_list=jnp.ones(NUM_MOVES, bool), continue_search=jnp.zeros((), bool),
                           env_steps=jnp.zeros((), jnp.int32), key=key)
        fill = lambda s, _: (interact(s, hparams, data, config), None)  # noqa: E731
        state, _ = jax.lax.scan(fill, state, None, config.learning_starts)
        return state

    def chunk(state: TrainState, hparams: HParams, data: TamData):
        state, log = train_steps(state, hparams, data, config, config.chunk_steps)
        metrics = {"loss": log["loss"].mean(),                  # the sweep stops on a non-finite loss
                   "batch_positives": log["batch_positives"]}   # Numb(PT_t) per learning step (Eq. 13-14)
        return state, metrics

    def episodes(state: TrainState, hparams: HParams, data: TamData):
        """Config.test_policy of Config.test_network from every test task, boxes at hparams.test_oda, for the
        largest budget (dqn_data.test_episodes)."""
        params = state.params if config.test_network == "online" else state.target_params
        embedded = embed_views(params, data.features)             # the feature part once per view

        def greedy(carry, key, obs, t):
            return carry, test_move(q_head(params, embedded[obs.view], network_box(data, obs.box), hparams.dueling),
                                    obs, config.test_policy), ()

        test_env = data.env.replace(oda=jnp.asarray(hparams.test_oda, jnp.float32))
        return test_episodes(greedy, test_key(state.key), data, config.env, config.budgets, test_env)

    def evaluate(state: TrainState, hparams: HParams, data: TamData) -> dict:
        """The test episodes scored: SR, AS, SPL per test scan and budget, optimal AS per scan."""
        return episode_metrics(episodes(state, hparams, data), data, config.budgets, config.num_test_groups)

    return Trainer(init=init, chunk=chunk, evaluate=evaluate, num_chunks=config.num_chunks, episodes=episodes)


# ---------------------------------------------------------------------------------------- evaluation
def test_move(q: jax.Array, obs: aod.Obs, test_policy: str) -> jax.Array:
    """The move of a TEST_POLICIES policy from the six values q (module docstring)."""
    if test_policy == "argmax_no_undo":
        q = jnp.where(no_undo_moves(obs), q, -jnp.inf)
    return jnp.argmax(q)


