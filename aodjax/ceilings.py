"""What a TAM state space can support apart from RL: a supervised classifier of a_max (TAM paper Eq. 9).

TAM's reward (Eq. 8) pays +1 for a_max, the move of Eq. 9, and the task ends at the GMES end state, the
view the walk along a_max (with its rule against undoing the last move) stops at. A policy that picks
a_max at every view it passes, under the test policy "argmax_no_undo" (aodjax.agents.dqn.TEST_POLICIES,
GMES's own rule), walks exactly the GMES walk and succeeds on every task. So the best a Q-policy can do
from a state space is bounded by how well a_max can be read from that state, which this module measures:

- the classifier is the TAM network (aodjax.agents.dqn: concat(view feature, box) -> Dense(hidden),
  ReLU -> 6 outputs), its six outputs read as logits, trained by softmax cross-entropy on a_max at every
  (view, target) pair of the training scans where the target is visible and a_max exists (the pairs a
  walk can be at), with Adam on uniform minibatches;
- after every `eval_every` steps its a_max accuracy on validation scans (training scans held out from
  the classifier's training) is measured and the parameters of the best evaluation are kept (the number
  of steps is chosen on validation data, never on a test scan);
- it is then run from every test task as a policy, its logits in place of Q-values, under both test
  policies (dqn.test_move), with the Table 3 metrics (evaluation.evaluation_metrics).

The GMES walk itself is the same rollout with the Eq. 10 scores as logits (gmes_policy): SR 1.0 under
argmax_no_undo by construction, the sanity row of the ceilings; under plain argmax it is the greedy
a_max follower, the best the Eq. 8 reward's one-step preference can do without the last move.
"""

from __future__ import annotations

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np
import optax
from flax import struct

from aodjax.agents import dqn, dqn_data, dqn_network
from aodjax.envs import aod
from aodjax.evaluation import task_target
from aodjax.views import visible_pair_scores


@dataclasses.dataclass(frozen=True)
class ClassifierConfig:
    hidden: int = 64          # the TAM network's hidden layer (Table 2)
    batch_size: int = 256
    rounds: int = 20          # validation evaluations; the classifier trains rounds * eval_every steps
    eval_every: int = 250     # minibatch steps between validation evaluations
    lr: float = 1e-3          # Adam

    def __post_init__(self):
        if min(self.hidden, self.batch_size, self.rounds, self.eval_every) < 1 or not self.lr > 0:
            raise ValueError("hidden, batch_size, rounds and eval_every must be >= 1 and lr > 0")


@struct.dataclass
class Pairs:
    """(view, target) pairs with their a_max (Eq. 9), int32 [P] each."""
    view: jax.Array
    target: jax.Array
    label: jax.Array


@struct.dataclass
class CeilingData:
    tam: dqn_data.TamData     # the state space (features, box normalisation, env with its a_max), the test tasks
    train: Pairs         # the classifier's training pairs
    validation: Pairs    # pairs of the validation scans (its number of steps is chosen on them)
    test: Pairs          # pairs of the test scans (its reported a_max accuracy)


def labelled_pairs(env: aod.EnvParams, views: np.ndarray) -> Pairs:
    """Every (view, target) with view in `views` where the target is visible and a_max exists."""
    a_max = np.asarray(env.a_max)
    in_views = np.zeros(a_max.shape[0], bool)
    in_views[np.asarray(views)] = True
    view, target = np.nonzero(in_views[:, None] & np.asarray(env.visible) & (a_max >= 0))
    return Pairs(view=jnp.asarray(view, jnp.int32), target=jnp.asarray(target, jnp.int32),
                 label=jnp.asarray(a_max[view, target], jnp.int32))


def make_ceiling_data(tam_data: dqn_data.TamData, scan_of_view: np.ndarray, scan_names, train_scans, validation_scans,
                      test_scans) -> CeilingData:
    """The classifier's pairs: train_scans minus validation_scans, validation_scans, test_scans."""
    index = {name: i for i, name in enumerate(scan_names)}
    bad = [s for s in validation_scans if s not in train_scans]
    if bad:
        raise ValueError(f"validation scan {bad[0]!r} is not a training scan (validation comes from training scans)")
    fit = [s for s in train_scans if s not in validation_scans]
    if not fit or not validation_scans:
        raise ValueError("the classifier needs training scans left after the validation scans, and validation scans")

    def views_of(scans):
        return np.flatnonzero(np.isin(np.asarray(scan_of_view), [index[s] for s in scans]))

    return CeilingData(tam=tam_data, train=labelled_pairs(tam_data.env, views_of(fit)),
                       validation=labelled_pairs(tam_data.env, views_of(validation_scans)),
                       test=labelled_pairs(tam_data.env, views_of(test_scans)))


def pair_logits(params: dict, data: dqn_data.TamData, pairs: Pairs) -> jax.Array:
    """The network's six outputs [P, 6] at the pairs, from their true boxes (ODA 1)."""
    box = data.env.box[pairs.view, pairs.target]
    return dqn_network.q_values(params, data.features[pairs.view], dqn_data.network_box(data, box), False)


def accuracy(params: dict, data: dqn_data.TamData, pairs: Pairs) -> jax.Array:
    """Fraction of the pairs whose argmax output is a_max."""
    return jnp.mean(jnp.argmax(pair_logits(params, data, pairs), -1) == pairs.label)


def train_classifier(key: jax.Array, data: CeilingData, config: ClassifierConfig) -> tuple[dict, dict]:
    """(parameters of the best validation evaluation, {"validation_accuracy": [rounds], "best_round": []}).
    Pure; the same key gives the same classifier."""
    k_init, k_steps = jax.random.split(key)
    params = dqn_network.init_network(k_init, data.tam.features.shape[-1], config.hidden)
    optimizer = optax.adam(config.lr)
    num_train = data.train.label.shape[0]

    def loss(params, index):
        pairs = jax.tree.map(lambda x: x[index], data.train)
        logits = pair_logits(params, data.tam, pairs)
        return optax.softmax_cross_entropy_with_integer_labels(logits, pairs.label).mean()

    def step(carry, step_key):
        params, opt_state = carry
        index = jax.random.randint(step_key, (config.batch_size,), 0, num_train)
        grads = jax.grad(loss)(params, index)
        updates, opt_state = optimizer.update(grads, opt_state, params)
        return (optax.apply_updates(params, updates), opt_state), None

    def round_(carry, round_key):
        params, opt_state, best, best_accuracy, best_round, r = carry
        (params, opt_state), _ = jax.lax.scan(step, (params, opt_state), jax.random.split(round_key, config.eval_every))
        valid = accuracy(params, data.tam, data.validation)
        better = valid > best_accuracy
        best = jax.tree.map(lambda new, old: jnp.where(better, new, old), params, best)
        carry = (params, opt_state, best, jnp.where(better, valid, best_accuracy), jnp.where(better, r, best_round), r + 1)
        return carry, valid

    start = (params, optimizer.init(params), params, jnp.asarray(-1.0), jnp.asarray(-1), jnp.asarray(0))
    (_, _, best, _, best_round, _), curve = jax.lax.scan(round_, start, jax.random.split(k_steps, config.rounds))
    return best, {"validation_accuracy": curve, "best_round": best_round}


def classifier_policy(params: dict, data: dqn_data.TamData, test_policy: str):
    """The aodjax.evaluation.Policy (carry: the target, evaluation.task_target) of the classifier under a
    dqn.TEST_POLICIES rule."""
    embedded = dqn_network.embed_views(params, data.features)

    def policy(target, key, obs, t):
        q = dqn_network.q_head(params, embedded[obs.view], dqn_data.network_box(data, obs.box), False)
        return target, dqn.test_move(q, obs, test_policy), ()
    return policy


def gmes_scores(env: aod.EnvParams, image_size: tuple[int, int], boxes: np.ndarray) -> jax.Array:
    """float32 [N, K, 6]: the Eq. 10 scores GMES walks by (visible_pair_scores, so that their argmax is the
    env's a_max to the last bit), -inf at the pairs where the target is not visible. boxes: pixels [N, K, 4]."""
    visible = np.asarray(env.visible)
    pair = np.flatnonzero(visible).astype(np.int32)
    scores = jax.jit(visible_pair_scores, static_argnums=2)(env.next, jnp.asarray(boxes), tuple(image_size),
                                                           jnp.asarray(pair))
    return jnp.full((visible.size, 6), -jnp.inf).at[pair].set(scores).reshape(visible.shape + (6,))


def gmes_policy(scores: jax.Array, test_policy: str):
    """The aodjax.evaluation.Policy (carry: the target, evaluation.task_target) that moves by the true Eq. 10
    scores (the GMES walk under argmax_no_undo)."""
    return lambda target, key, obs, t: (target, dqn.test_move(scores[obs.view, target], obs, test_policy), ())


def test_metrics(policy, key: jax.Array, data: dqn_data.TamData, budgets: tuple[int, ...], num_groups: int) -> dict:
    """The Table 3 metrics (evaluation.evaluation_metrics) of `policy` from every test task of data."""
    return dqn_data.test_metrics(policy, key, data, dqn.Config().env, budgets, num_groups, begin=task_target)


def classifier_ceilings(keys: jax.Array, data: CeilingData, config: ClassifierConfig, budgets: tuple[int, ...],
                        num_groups: int) -> dict:
    """Train one classifier per key (vmapped) and test it under both test policies: {"accuracy": {"train",
    "validation", "test"}: [S], "validation_accuracy": [S, rounds], "best_round": [S],
    policy: metrics leaves [S, G, B]} for policy in dqn.TEST_POLICIES."""

    def one(key, data):
        params, history = train_classifier(key, data, config)
        out = {"accuracy": {split: accuracy(params, data.tam, getattr(data, split))
                            for split in ("train", "validation", "test")}, **history}
        for policy in dqn.TEST_POLICIES:
            out[policy] = test_metrics(classifier_policy(params, data.tam, policy), jax.random.fold_in(key, 1),
                                       data.tam, budgets, num_groups)
        return out

    return jax.jit(jax.vmap(one, in_axes=(0, None)))(keys, data)
