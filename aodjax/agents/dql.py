"""Deep Q-learning for active object recognition on GERMS (Malmir et al. 2015, Sec. 3, Algorithm 1).

The state is the naive-Bayes fused belief B_t over the objects (Eq. 1, aodjax/envs/germs.py); a policy
network of two ReLU layers and a linear layer maps B_t to the values of the ten wrist rotations
(Sec. 3.1; B_t as probabilities, as the paper feeds it: bounded in [0, 1] and summing to one, where the
log belief the environment keeps is unbounded below); it is trained on-policy by Q-learning (Eq. 2-3) on game plays of 5 moves over minibatches
of 128 start frames, one update per move with the sum over the minibatch of each game's gradient.

Two variants (Config.variant; docs/decisions.md D5.2 lists the differences):
- "paper": Boltzmann ("probabilistic") action selection, target R + gamma max_a Q(B_{t+1}, a), squared
  TD error, plain SGD with lr 0.01 x 0.1 every 1000 iterations, greedy actions at test.
- "public": the authors' DQL.py: "soft" selection (sample in proportion to Q - min Q) mixed with
  epsilon-greedy, also at test; target alpha (R + gamma max Q') + (1 - alpha) Q(B_t, a_t) with alpha and
  epsilon annealed over 20000 moves; RMSE loss; SGD with momentum 0.9 and weight decay 5e-4, lr floor
  1e-4. Use it with reward="margin" and range_rule="wrap" (public_code_config) for the code as published.

Options beyond the paper (defaults = the paper; experiments/configs/germs_*.toml say which a run uses and
why): batch_gradient "mean", fusion "new_frames" and observation "belief_and_pose" (aodjax/envs/germs.py),
revisits "masked", and a game length other than 5 (e.g. the evaluation horizon).
"""

from __future__ import annotations

import dataclasses
from typing import Literal

import flax.linen as nn
import jax
import jax.numpy as jnp
from flax import struct

from aodjax.config import NON_NEGATIVE, POSITIVE, UNIT, UNIT_OPEN_ABOVE, Interval, check_ranges
from aodjax.envs import germs
from aodjax.trainer import Trainer


TEST_SETTINGS = ("eval_steps",)   # the Config fields only Trainer.evaluate reads


@dataclasses.dataclass(frozen=True)
class Config:
    variant: Literal["paper", "public"] = "paper"
    hidden: int = 512                  # width of both ReLU layers (the public DQLArch.xml: 512)
    batch_size: int = 128              # game plays per minibatch (Sec. 3.2)
    game_length: int = 5               # moves per game play (Sec. 3.2)
    iterations: int = 3500             # minibatches (Sec. 3.2: 5 epochs = 3500 iterations)
    num_chunks: int = 7                # Trainer.chunk runs iterations / num_chunks minibatches
    eval_steps: int = 30               # test moves after the first frame (Fig. 7): TEST_SETTINGS
    range_rule: Literal["clamp", "wrap"] = "clamp"
    reward: Literal["paper", "margin"] = "paper"
    # Sec. 3.2 updates with "the sum of their gradients" over the minibatch's games; with lr 0.01 that is a
    # step 128 x the mean's. "mean": the minibatch mean (as DQL.py's RMSE).
    batch_gradient: Literal["sum", "mean"] = "sum"
    fusion: Literal["every_move", "new_frames"] = "every_move"            # germs.EnvConfig.fusion
    observation: Literal["belief", "belief_and_pose"] = "belief"         # germs.EnvConfig.observation
    # "allowed": any of the ten rotations (the paper). "masked": rotations that reach a frame already fused
    # are not selected, in training and test, while any rotation reaches a new one (with fusion
    # "new_frames" such a move adds nothing, and a greedy policy whose state did not change repeats it for ever).
    revisits: Literal["allowed", "masked"] = "allowed"

    def __post_init__(self):
        for name in ("hidden", "batch_size", "game_length", "iterations", "num_chunks", "eval_steps"):
            if getattr(self, name) < 1:
                raise ValueError(f"{name} = {getattr(self, name)} must be at least 1")
        if self.iterations % self.num_chunks:
            raise ValueError(f"iterations ({self.iterations}) must be a multiple of num_chunks ({self.num_chunks})")

    @property
    def env(self) -> germs.EnvConfig:
        return germs.EnvConfig(range_rule=self.range_rule, reward=self.reward, fusion=self.fusion,
                               observation=self.observation)


def public_code_config(**overrides) -> Config:
    """The public DQL.py as published: its variant, margin reward and wrap-around wrist range."""
    return Config(**{"variant": "public", "reward": "margin", "range_rule": "wrap", **overrides})


@struct.dataclass
class HParams:
    lr: float = 0.01                   # lambda of Eq. 3
    lr_decay: float = 0.1              # x 0.1 ...
    lr_decay_every: float = 1000.0     # ... every 1000 iterations (the public code: every 5000 moves = 1000 x 5)
    lr_floor: float = 0.0              # public: 1e-4
    gamma: float = 0.9                 # discount of Eq. 2 (the public code's value)
    temperature: float = 1.0           # paper: Boltzmann selection, P(a) proportional to exp(Q / temperature)
    momentum: float = 0.0              # public: 0.9
    weight_decay: float = 0.0          # public: 5e-4
    anneal_moves: float = 20000.0      # public: alpha = max(0, 1 - moves / 20000), epsilon = max(min, 1 - moves / 20000)
    epsilon_min: float = 0.1           # public


def public_code_hparams(**overrides) -> HParams:
    return HParams(**{"lr_floor": 1e-4, "momentum": 0.9, "weight_decay": 5e-4, **overrides})


# The range of each HParams value outside which training is undefined or diverges: (low, low included,
# high, high included). gamma 1 sums rewards without end over games that never terminate; lr_decay_every 0
# divides by zero in learning_rate; temperature 0 divides Q by zero.
HPARAM_RANGES = {"lr": POSITIVE, "lr_decay": Interval(0.0, False, 1.0, True), "lr_decay_every": POSITIVE,
                 "lr_floor": NON_NEGATIVE, "gamma": UNIT_OPEN_ABOVE, "temperature": POSITIVE,
                 "momentum": UNIT_OPEN_ABOVE, "weight_decay": NON_NEGATIVE, "anneal_moves": POSITIVE,
                 "epsilon_min": UNIT}


def check_hparams(hparams: HParams) -> HParams:
    """ValueError naming the first value outside HPARAM_RANGES."""
    return check_ranges(hparams, HPARAM_RANGES)


class QNetwork(nn.Module):
    """Fig. 6: belief -> ReLU -> ReLU -> linear action values; the public code's init N(0, 0.01^2), biases 1."""
    hidden: int

    @nn.compact
    def __call__(self, belief):
        dense = lambda n: nn.Dense(n, kernel_init=nn.initializers.normal(0.01),  # noqa: E731
                                   bias_init=nn.initializers.constant(1.0))
        h = nn.relu(dense(self.hidden)(belief))
        h = nn.relu(dense(self.hidden)(h))
        return dense(germs.NUM_ACTIONS)(h)


@struct.dataclass
class GermsData:
    train: germs.EnvParams             # training tracks (start frames drawn from all their frames)
    test: germs.EnvParams              # test tracks (every frame a start state)


@struct.dataclass
class TrainState:
    params: dict
    velocity: dict                     # momentum trace (zero and unused with momentum 0)
    iteration: jax.Array               # minibatches done
    key: jax.Array


# ------------------------------------------------------------------------------------------ rules
def learning_rate(hparams: HParams, iteration) -> jax.Array:
    """lr 0.01 x 0.1 every 1000 iterations (Sec. 3.2), floored at lr_floor (the public code's 1e-4)."""
    decays = jnp.floor(iteration / hparams.lr_decay_every)
    return jnp.maximum(hparams.lr * hparams.lr_decay ** decays, hparams.lr_floor)


def annealed(hparams: HParams, moves) -> tuple[jax.Array, jax.Array]:
    """The public code's alpha and epsilon, both 1 - moves / 20000 (epsilon floored at 0.1)."""
    alpha = jnp.maximum(0.0, 1.0 - moves / hparams.anneal_moves)
    epsilon = jnp.maximum(hparams.epsilon_min, 1.0 - moves / hparams.anneal_moves)
    return alpha, epsilon


def public_action_probabilities(q: jax.Array, epsilon) -> jax.Array:
    """DQL.py's selection over the permitted rotations (q: -inf elsewhere): with probability epsilon
    uniform, else "soft", in proportion to Q - min Q (uniform when every Q is equal)."""
    allowed = jnp.isfinite(q)
    shifted = jnp.where(allowed, q - jnp.min(jnp.where(allowed, q, jnp.inf)), 0.0)
    uniform = allowed / allowed.sum()
    soft = jnp.where(shifted.sum() > 0, shifted / jnp.maximum(shifted.sum(), 1e-30), uniform)
    return (1 - epsilon) * soft + epsilon * uniform


def q_targets(rewards, q_next, q_taken, alpha, hparams: HParams, public: bool) -> jax.Array:
    """Eq. 3's target R + gamma max_a Q(B_{t+1}, a) (q_next: -inf at rotations not permitted); the public
    code blends it with the current value, alpha (R + gamma max Q') + (1 - alpha) Q(B_t, a_t)."""
    targets = rewards + hparams.gamma * q_next.max(axis=-1)
    return alpha * targets + (1 - alpha) * q_taken if public else targets


def sgd(params, velocity, grads, lr, hparams: HParams):
    """W <- W - lambda g (Eq. 3); the public variant adds weight decay to g and momentum:
    v <- momentum v + g + weight_decay W, W <- W - lambda v."""
    velocity = jax.tree.map(lambda v, g, w: hparams.momentum * v + g + hparams.weight_decay * w,
                            velocity, grads, params)
    params = jax.tree.map(lambda w, v: w - lr * v, params, velocity)
    return params, velocity


def td_loss(params, network: QNetwork, config: Config, beliefs, actions, targets) -> jax.Array:
    """Eq. 3's squared TD error of the games' taken rotations, summed or averaged (batch_gradient); the
    public code: the RMSE over the minibatch."""
    q_taken = jnp.take_along_axis(network.apply(params, beliefs), actions[:, None], axis=1)[:, 0]
    if config.variant == "public":
        return jnp.sqrt(jnp.mean((q_taken - targets) ** 2))
    squared = 0.5 * (q_taken - targets) ** 2
    return jnp.sum(squared) if config.batch_gradient == "sum" else jnp.mean(squared)


def learn(network: QNetwork, config: Config, hparams: HParams, params, velocity, beliefs, actions, rewards,
          next_beliefs, next_allowed, lr, alpha):
    """Alg. 1 lines 15-16 for one move of every game in the minibatch: targets from the network before the
    update, one gradient step on td_loss. Returns (loss, params, velocity)."""
    q = network.apply(params, beliefs)
    q_next = jnp.where(next_allowed, network.apply(params, next_beliefs), -jnp.inf)
    q_taken = jnp.take_along_axis(q, actions[:, None], axis=1)[:, 0]
    targets = jax.lax.stop_gradient(q_targets(rewards, q_next, q_taken, alpha, hparams, config.variant == "public"))
    loss, grads = jax.value_and_grad(td_loss)(params, network, config, beliefs, actions, targets)
    params, velocity = sgd(params, velocity, grads, lr, hparams)
    return loss, params, velocity


# ------------------------------------------------------------------------------------------ training
def make_train(config: Config) -> Trainer:
    network = QNetwork(config.hidden)
    env_config = config.env
    iterations_per_chunk = config.iterations // config.num_chunks
    public = config.variant == "public"

    def init(key, hparams, data):
        k_params, k_run = jax.random.split(key)
        params = network.init(k_params, jnp.zeros((germs.observation_size(data.train, env_config),)))
        return TrainState(params=params, velocity=jax.tree.map(jnp.zeros_like, params),
                          iteration=jnp.int32(0), key=k_run)

    def permitted(env_state, env_params):
        """bool [NUM_ACTIONS]: the rotations `revisits` lets the policy choose from."""
        if config.revisits == "allowed":
            return jnp.ones(germs.NUM_ACTIONS, bool)
        new = germs.moves_to_new_frames(env_state, env_params, env_config)
        return new | ~new.any()

    def select_action(key, q, hparams, epsilon):
        """Alg. 1 line 11, Action-Selection(Q(B_c, a)) for one game play (q: -inf at rotations not permitted)."""
        if public:
            return jax.random.categorical(key, jnp.log(public_action_probabilities(q, epsilon)))
        return jax.random.categorical(key, q / hparams.temperature)

    def observe(env_state, env_params):
        return jax.vmap(germs.observe, in_axes=(0, None, None))(env_state, env_params, env_config)

    def batch_permitted(env_state, env_params):
        return jax.vmap(permitted, in_axes=(0, None))(env_state, env_params)

    def iteration(carry, _, hparams, data):
        """One minibatch: game plays of config.game_length moves from batch_size start frames (Alg. 1 lines 4-18)."""
        params, velocity, step_count, key = carry
        key, k_reset, k_moves = jax.random.split(key, 3)
        reset = jax.vmap(germs.reset, in_axes=(0, None, None))
        _, env_state = reset(jax.random.split(k_reset, config.batch_size), data.train, env_config)
        lr = learning_rate(hparams, step_count)

        def move(carry, xs):
            params, velocity, env_state, allowed = carry          # allowed: permitted(env_state), carried
            key, move_index = xs
            moves = step_count * config.game_length + move_index
            alpha, epsilon = annealed(hparams, moves)
            beliefs = observe(env_state, data.train)                                  # B_c, line 9
            q = network.apply(params, beliefs)                                        # line 10
            q_allowed = jnp.where(allowed, q, -jnp.inf)
            k_select, k_step = jax.random.split(key)
            actions = jax.vmap(select_action, in_axes=(0, 0, None, None))(
                jax.random.split(k_select, config.batch_size), q_allowed, hparams, epsilon)  # line 11
            step = jax.vmap(germs.step, in_axes=(0, 0, 0, None, None))
            _, next_state, rewards, _, _, info = step(
                jax.random.split(k_step, config.batch_size), env_state, actions, data.train, env_config)  # 12-14
            next_allowed = batch_permitted(next_state, data.train)
            loss, params, velocity = learn(network, config, hparams, params, velocity, beliefs, actions, rewards,
                                           observe(next_state, data.train), next_allowed, lr, alpha)  # 15-16
            carry = (params, velocity, next_state, next_allowed)
            return carry, (loss, rewards.mean(), info["correct"].mean())                 # line 17

        xs = (jax.random.split(k_moves, config.game_length), jnp.arange(config.game_length))
        carry = (params, velocity, env_state, batch_permitted(env_state, data.train))
        (params, velocity, _, _), (loss, reward, correct) = jax.lax.scan(move, carry, xs)
        return (params, velocity, step_count + 1, key), (loss.mean(), reward.mean(), correct.mean())

    def chunk(state, hparams, data):
        body = lambda carry, x: iteration(carry, x, hparams, data)  # noqa: E731
        carry = (state.params, state.velocity, state.iteration, state.key)
        (params, velocity, done, key), (loss, reward, correct) = jax.lax.scan(
            body, carry, None, length=iterations_per_chunk)
        metrics = {"loss": loss.mean(), "reward": reward.mean(), "train_accuracy": correct.mean(),
                   "lr": learning_rate(hparams, done - 1)}
        return TrainState(params=params, velocity=velocity, iteration=done, key=key), metrics

    def episodes(state, hparams, data):
        """Sec. 4's test plays: eval_steps moves from every test frame (germs.policy_episodes)."""
        _, epsilon = annealed(hparams, state.iteration * config.game_length)

        def policy(key, env_state):
            q = network.apply(state.params, germs.observe(env_state, data.test, env_config))
            q = jnp.where(permitted(env_state, data.test), q, -jnp.inf)
            return select_action(key, q, hparams, epsilon) if public else jnp.argmax(q)

        key = jax.random.fold_in(state.key, 1)
        return germs.policy_episodes(key, data.test, env_config, config.eval_steps, policy)

    def evaluate(state, hparams, data):
        """Sec. 4: test accuracy after 0..eval_steps moves from every test frame."""
        return germs.episode_accuracy(episodes(state, hparams, data))

    return Trainer(init=init, chunk=chunk, evaluate=evaluate, num_chunks=config.num_chunks, episodes=episodes)
