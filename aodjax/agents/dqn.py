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
How the update is computed (the same numbers as the direct formulation, tests/test_dqn.py): Q_t(s') reads
the target network's feature layer from a per-view table made at each sync (TrainState.target_embedded);
the evaluation network's forward on s' runs only when some run is double-Q and the sync only when some run
syncs (where_any); the feature layer's kernel is stored as [hidden, D] (init_network).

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
from typing import Any, Callable

import jax
import jax.numpy as jnp
import numpy as np
import optax
from flax import struct

from aodjax.actions import NUM_MOVES
from aodjax.agents.baselines import no_undo_moves
from aodjax.envs import aod
from aodjax.gmes import difficulty5_end_count, exclusion_counts, graph_gmes
from aodjax.graph import ViewGraph
from aodjax.metrics import spl_terms
from aodjax.oracle import optimal_steps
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
NO_TRUNCATION = np.iinfo(np.int32).max   # train_episode_steps = 0: episodes end only at the end state
TEST_NETWORKS = ("online", "target")
# state space -> the bundle's frozen view features it concatenates; "box" has none (a constant column),
# "oracle" none either: its view part is the move mask, and the target's position in the camera frame
# (oracle_box) takes the box's place (the ceilings' oracle state, aodjax/ceilings.py)
STATE_SPACES = {"box": (), "rgb+box": ("rgb",), "depth+box": ("depth",), "rgb+depth+box": ("rgb", "depth"),
                "oracle": ()}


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
    test_oda: Any = 1.0               # detector accuracy at test; hparams_for makes it oda unless given
    double: Any = False               # double-Q target (DDQN, D3QN)
    dueling: Any = False              # dueling head (DQN_dueling, D3QN)
    action_memory: Any = MEMORY_NONE  # MEMORY_NONE (RTA and the baselines), MEMORY_LITERAL, MEMORY_PER_STATE
    end_reward: Any = 1.0             # reward of the move that reaches the end state (end_state_reward);
    # 1.0 = Eq. 8 as printed


SHARED_HPARAMS = {"lr": (0.0, None), "gamma": (0.0, 1.0), "epsilon": (0.0, 1.0), "oda": (0.0, 1.0),
                  "test_oda": (0.0, 1.0)}   # the scalars a config sets (the method sets the rest): lr > 0, others in [0, 1]


def check_hparams(hparams: HParams) -> HParams:
    """ValueError naming the first shared scalar that is not a number in its range (SHARED_HPARAMS). A
    function, not __post_init__: jit and vmap rebuild HParams from tracers, which cannot be compared."""
    for key, (low, high) in SHARED_HPARAMS.items():
        value = getattr(hparams, key)
        if not isinstance(value, (int, float, np.floating)) or isinstance(value, bool):
            raise ValueError(f"{key} = {value!r} is not a number")
        if not (value > low if high is None else low <= value <= high):
            raise ValueError(f"{key} = {value!r} is out of range ({'> 0' if high is None else f'[{low:g}, {high:g}]'})")
    return hparams


def hparams_for(method: str, **overrides) -> HParams:
    """HParams of a named method (METHODS), float32/int32/bool leaves, with overrides (lr, epsilon, oda...)."""
    if method not in METHODS:
        raise ValueError(f"unknown method {method!r}; known: {', '.join(METHODS)}")
    values = {**METHODS[method], **overrides}
    values.setdefault("test_oda", values.get("oda", HParams.oda))
    defaults = HParams()
    leaves = {f.name: values.get(f.name, getattr(defaults, f.name)) for f in dataclasses.fields(HParams)}
    dtypes = {"double": bool, "dueling": bool, "action_memory": np.int32}
    return HParams(**{k: np.asarray(v, dtypes.get(k, np.float32)) for k, v in leaves.items()})


@struct.dataclass
class TamData:
    """Everything the Trainer reads, passed explicitly (never closed over)."""
    env: aod.EnvParams         # the whole graph; task_view/task_target = the training tasks
    features: jax.Array        # float32 [N, D]: the state-space feature of every view (already normalised)
    box_shift: jax.Array       # float32 [4]: the network sees (box - box_shift) * box_scale
    box_scale: jax.Array       # float32 [4]
    test_view: jax.Array       # int32 [M]: start views of the test tasks
    test_target: jax.Array     # int32 [M]
    test_group: jax.Array      # int32 [M]: test scan of each task (0..num_test_groups-1)
    test_optimal: jax.Array    # int32 [M]: shortest number of moves to the end state (oracle)


# How the two input groups, the frozen feature [D] and the box [4], are scaled before concat (Fig. 2):
# - "none": as they are (the paper's printed model: concat(CNN feature, box));
# - "per_dimension": each feature dimension standardised, the box as it is (in [0, 1]);
# - "balanced": each feature dimension and each box coordinate standardised, then each group divided by
#   the square root of its size, so both groups carry the same total variance (1), where otherwise the D
#   feature dimensions outweigh the 4 box numbers in the hidden layer's input.
# All statistics come from the training scans' views and tasks only.
NORMALISATIONS = ("none", "per_dimension", "balanced")


def normalise_state(features: np.ndarray, train_views: np.ndarray, train_boxes: np.ndarray, normalisation: str
                    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(features [N, D], box_shift [4], box_scale [4]) for `normalisation` (NORMALISATIONS), statistics
    over features[train_views] and train_boxes [T, 4] (the boxes of the training tasks' start views)."""
    if normalisation not in NORMALISATIONS:
        raise ValueError(f"normalisation {normalisation!r}, expected one of {', '.join(NORMALISATIONS)}")
    box_shift, box_scale = np.zeros(4, np.float32), np.ones(4, np.float32)
    if normalisation == "none":
        return features, box_shift, box_scale
    seen = features[train_views]
    features = (features - seen.mean(0)) / np.maximum(seen.std(0), 1e-6)
    if normalisation == "balanced":
        features = features / np.sqrt(features.shape[1])
        box_shift = train_boxes.mean(0)
        box_scale = 1.0 / (np.maximum(train_boxes.std(0), 1e-6) * np.sqrt(4))
    return features.astype(np.float32), box_shift.astype(np.float32), box_scale.astype(np.float32)


def oracle_box(target_position: np.ndarray) -> np.ndarray:
    """float32 [N, K, 4]: (X, Y, Z) metres of the target in the camera frame and its distance
    sqrt(X^2 + Y^2 + Z^2), all zeros where it has no position (precompute's target_position.npy, mm): the
    oracle state's per-(view, target) part. (Not a has-position flag: it is 1 at every training task's
    start, so "balanced" would standardise it by a zero spread and blow up the 0 of a view without the target.)"""
    position = np.asarray(target_position, np.float32) / 1000.0
    return np.concatenate([position, np.linalg.norm(position, axis=-1, keepdims=True)], -1)


def state_features(graph: ViewGraph, features: dict[str, np.ndarray], state_space: str) -> np.ndarray:
    """float32 [N, D]: the per-view part of a state space (STATE_SPACES)."""
    if state_space == "oracle":
        return (np.asarray(graph.next) >= 0).astype(np.float32)                     # the move mask
    if not STATE_SPACES[state_space]:
        return np.zeros((graph.num_views, 1), np.float32)
    return np.concatenate([np.asarray(features[name], np.float32) for name in STATE_SPACES[state_space]], -1)


def make_data(graph: ViewGraph, features: dict[str, np.ndarray], state_space: str, train_scans, test_scans,
              scores: np.ndarray | None = None, train_episode_steps: int = 100,
              normalisation: str = "balanced", target_position: np.ndarray | None = None,
              visibility: str = "any_box") -> tuple[TamData, dict]:
    """TamData for the TAM split: training tasks = every (start view, target) of train_scans with a GMES end
    state, test tasks the same on test_scans (test_group = index in test_scans), optimal moves by BFS.

    features: {"rgb": [N, D], "depth": [N, D]} (the bundle's frozen features); state_space one of
    STATE_SPACES ("oracle" needs target_position [N, K, 3], the bundle's); normalisation one of NORMALISATIONS
    (statistics from the training scans only). The oracle state is exact: use it with ODA 1 only (the ODA
    noise draws a wrong box, not a wrong position). train_episode_steps: truncation of a training episode,
    0 = none (Algorithm 1 runs to the end state); visibility: the GMES visibility rule
    (aodjax.gmes.VISIBILITY_RULES).
    Returns the data and a summary (task counts, GMES exclusions, end states seen only at difficulty 5)."""
    if state_space not in STATE_SPACES:
        raise ValueError(f"state_space {state_space!r}, expected one of {', '.join(STATE_SPACES)}")
    unknown = sorted((set(train_scans) | set(test_scans)) - set(graph.scan_names))
    if unknown:
        raise ValueError(f"scan {unknown[0]!r} is not in the bundle (it has {', '.join(graph.scan_names)})")
    if state_space == "oracle" and target_position is None:
        raise ValueError("state_space 'oracle' needs the bundle's target positions (target_position)")
    if train_episode_steps < 0:
        raise ValueError(f"train_episode_steps = {train_episode_steps}: 0 (no truncation) or more")
    state = state_features(graph, features, state_space)
    env = aod.make_env_params(graph, scores, tasks="gmes", max_steps=train_episode_steps or NO_TRUNCATION,
                              visibility=visibility)
    if state_space == "oracle":
        env = env.replace(box=jnp.asarray(oracle_box(target_position)))
    views, targets = np.asarray(env.task_view), np.asarray(env.task_target)
    scan_of_task = np.asarray(graph.scan_of_view)[views]
    scan_index = {name: i for i, name in enumerate(graph.scan_names)}
    train = np.isin(scan_of_task, [scan_index[s] for s in train_scans])
    test_group = np.full(views.shape, -1)
    for g, scan in enumerate(test_scans):
        test_group[scan_of_task == scan_index[scan]] = g
    test = test_group >= 0
    if not train.any() or not test.any():
        raise ValueError(f"no {'training' if not train.any() else 'test'} task with a GMES end state")
    train_views = np.nonzero(np.isin(np.asarray(graph.scan_of_view), [scan_index[s] for s in train_scans]))[0]
    train_boxes = np.asarray(env.box)[views[train], targets[train]]
    state, box_shift, box_scale = normalise_state(state, train_views, train_boxes, normalisation)
    end = np.asarray(env.end_view)[views[test], targets[test]]
    data = TamData(env=env.replace(task_view=jnp.asarray(views[train]), task_target=jnp.asarray(targets[train])),
                   features=jnp.asarray(state), box_shift=jnp.asarray(box_shift), box_scale=jnp.asarray(box_scale),
                   test_view=jnp.asarray(views[test]),
                   test_target=jnp.asarray(targets[test]), test_group=jnp.asarray(test_group[test], jnp.int32),
                   test_optimal=jnp.asarray(optimal_steps(graph.next, views[test], end)))
    gmes_result = graph_gmes(graph, visibility=visibility)
    summary = {"train_tasks": int(train.sum()), "feature_dim": int(state.shape[1]),
               "test_tasks": {scan: int((test_group == g).sum()) for g, scan in enumerate(test_scans)},
               "gmes_visibility": visibility, "gmes_pairs": exclusion_counts(gmes_result),
               "gmes_end_states_only_at_difficulty_5": difficulty5_end_count(graph, gmes_result)}
    return data, summary


# ------------------------------------------------------------------------------------------- network
def init_network(key: jax.Array, feature_dim: int, hidden: int) -> dict:
    """LeCun-normal weights (flax's Dense default), zero biases. The hidden layer's kernel is drawn for
    concat(feature, box) and kept as its two row blocks, concat(f, b) @ W = f @ W_feature + b @ W_box, so
    that neither the forward nor the gradient slices or concatenates the large feature block. The feature
    block is stored transposed, [hidden, D]: its gradient d_hidden^T @ features is then a dot over the
    minibatch's rows as they are gathered, with no transposed copy of the minibatch."""
    k_hidden, k_advantage, k_value = jax.random.split(key, 3)
    dense = jax.nn.initializers.lecun_normal()
    kernel = dense(k_hidden, (feature_dim + 4, hidden))
    return {"hidden": {"feature_kernel": kernel[:-4].T, "box_kernel": kernel[-4:], "bias": jnp.zeros(hidden)},
            "advantage": {"kernel": dense(k_advantage, (hidden, NUM_MOVES)), "bias": jnp.zeros(NUM_MOVES)},
            "value": {"kernel": dense(k_value, (hidden, 1)), "bias": jnp.zeros(1)}}


def embed_views(params: dict, features: jax.Array) -> jax.Array:
    """The feature part of the hidden layer, features [..., D] -> [..., hidden]."""
    return features @ params["hidden"]["feature_kernel"].T


def q_head(params: dict, embedded: jax.Array, box: jax.Array, dueling) -> jax.Array:
    """Q-values [..., 6] from embed_views(...) and the normalised box [..., 4] (network_box)."""
    hidden = jax.nn.relu(embedded + box @ params["hidden"]["box_kernel"] + params["hidden"]["bias"])
    advantage = hidden @ params["advantage"]["kernel"] + params["advantage"]["bias"]
    value = hidden @ params["value"]["kernel"] + params["value"]["bias"]
    return jnp.where(dueling, value + advantage - advantage.mean(-1, keepdims=True), advantage)


def q_values(params: dict, features: jax.Array, box: jax.Array, dueling) -> jax.Array:
    return q_head(params, embed_views(params, features), box, dueling)


def network_box(data: TamData, box: jax.Array) -> jax.Array:
    """The observed box [..., 4] as the network sees it (NORMALISATIONS)."""
    return (box - data.box_shift) * data.box_scale


def where_any(pred, fn: Callable, operands: tuple, otherwise):
    """jnp.where(pred, fn(*operands), otherwise) leaf by leaf, with fn computed only where some run needs
    it: a lax.cond on pred for one run; under vmap (pred a flag per run), fn runs for every run when any
    run's flag is set and not at all otherwise (a lax.cond on a batched flag would compute both sides
    for every run at every step). fn and otherwise must not close over traced values (pass them in
    operands)."""

    @jax.custom_batching.custom_vmap
    def pick(pred, operands, otherwise):
        return jax.lax.cond(pred, lambda: fn(*operands), lambda: otherwise)

    @pick.def_vmap
    def pick_batched(axis_size, in_batched, pred, operands, otherwise):
        pred_batched, operands_batched, otherwise_batched = in_batched
        stack = lambda x, batched: x if batched else jnp.broadcast_to(x, (axis_size,) + jnp.shape(x))  # noqa: E731
        axes = lambda batched: jax.tree.map(lambda b: 0 if b else None, batched)  # noqa: E731
        per_run = jax.vmap(lambda p, ops, other: jax.tree.map(lambda a, b: jnp.where(p, a, b), fn(*ops), other),
                           in_axes=(axes(pred_batched), axes(operands_batched), axes(otherwise_batched)),
                           axis_size=axis_size)
        result = jax.lax.cond(jnp.any(pred), lambda: per_run(pred, operands, otherwise),
                              lambda: jax.tree.map(stack, otherwise, otherwise_batched))
        return result, jax.tree.map(lambda _: True, result)

    return pick(pred, operands, otherwise)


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
    """One minibatch update (lines 32-35) and the target sync (lines 39-41)."""
    key, k_batch = jax.random.split(state.key)
    batch = replay_sample(state.replay, k_batch, config.batch_size)                  # line 33
    target = minibatch_targets(state.params, state.target_params, state.target_embedded, batch, data, hparams)
    loss, grads = jax.value_and_grad(td_loss)(state.params, batch, target, data, hparams)
    scaled, opt_state = OPTIMIZER.update(grads, state.opt_state)                     # line 34, RMSProp
    params = jax.tree.map(lambda p, u: p - hparams.lr * u, state.params, scaled)
    state = state.replace(params=params, opt_state=opt_state, key=key)
    state = sync_target(state, state.env_steps % config.target_sync == 0, data)     # lines 39-41
    return state, {"loss": loss, "batch_positives": jnp.sum(batch.reward > 0).astype(jnp.int32)}


def sync_target(state: TrainState, sync, data: TamData) -> TrainState:
    """theta_t <- theta_e where `sync` (line 40), with the target embedding of every view."""
    target_params, target_embedded = where_any(
        sync, lambda p, features: (p, embed_views(p, features)), (state.params, data.features),
        (state.target_params, state.target_embedded))
    return state.replace(target_params=target_params, target_embedded=target_embedded)


def make_train(config: Config = Config()) -> Trainer:

    def agent_step(state, hparams, data):
        return learn(interact(state, hparams, data, config), hparams, data, config)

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
        state, log = jax.lax.scan(lambda s, _: agent_step(s, hparams, data), state, None, config.chunk_steps)
        metrics = {"loss": log["loss"].mean(),                  # the sweep stops on a non-finite loss
                   "batch_positives": log["batch_positives"]}   # Numb(PT_t) per learning step (Eq. 13-14)
        return state, metrics

    def evaluate(state: TrainState, hparams: HParams, data: TamData) -> dict:
        """Config.test_policy of Config.test_network from every test task, boxes at hparams.test_oda; SR, AS,
        SPL per test scan and budget, optimal AS per scan."""
        params = state.params if config.test_network == "online" else state.target_params
        embedded = embed_views(params, data.features)             # the feature part once per view

        def greedy(key, obs, target):
            return test_move(q_head(params, embedded[obs.view], network_box(data, obs.box), hparams.dueling),
                             obs, config.test_policy)

        key = jax.random.fold_in(state.key, 0x7e57)
        test_env = data.env.replace(oda=jnp.asarray(hparams.test_oda, jnp.float32))
        steps = steps_to_end(greedy, key, test_env, config.env, data.test_view, data.test_target, max(config.budgets))
        return evaluation_metrics(steps, data.test_optimal, data.test_group, config.num_test_groups, config.budgets)

    return Trainer(init=init, chunk=chunk, evaluate=evaluate, num_chunks=config.num_chunks)


# ---------------------------------------------------------------------------------------- evaluation
def test_move(q: jax.Array, obs: aod.Obs, test_policy: str) -> jax.Array:
    """The move of a TEST_POLICIES policy from the six values q (module docstring)."""
    if test_policy == "argmax_no_undo":
        q = jnp.where(no_undo_moves(obs), q, -jnp.inf)
    return jnp.argmax(q)


def steps_to_end(policy: Callable, key, env_params: aod.EnvParams, env_config: aod.EnvConfig, views, targets,
                 budget: int) -> jax.Array:
    """Moves each task (views[m], targets[m]) needs to reach its end state under policy(key, obs, target)
    -> move, int32 [M]; budget + 1 where the end state is not reached within `budget` moves."""
    env_params = env_params.replace(max_steps=jnp.asarray(budget, jnp.int32))

    def run_task(task_key, view, target):
        reset_key, walk_key = jax.random.split(task_key)
        obs, env_state = aod.reset_to(reset_key, env_params, env_config, view, target)

        def move(carry, step_key):
            obs, env_state, steps, arrived = carry
            policy_key, env_key = jax.random.split(step_key)
            action = policy(policy_key, obs, target)
            obs, env_state, _, terminated, _, _ = aod.step(env_key, env_state, action, env_params, env_config)
            return (obs, env_state, steps + ~arrived, arrived | terminated), None

        start = (obs, env_state, jnp.zeros((), jnp.int32), jnp.zeros((), bool))
        (_, _, steps, arrived), _ = jax.lax.scan(move, start, jax.random.split(walk_key, budget))
        return jnp.where(arrived, steps, budget + 1)

    return jax.vmap(run_task)(jax.random.split(key, views.shape[0]), views, targets)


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
