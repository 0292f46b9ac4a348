"""The environments as a library: aodjax.make's registry, the gymnax classes against the functional envs,
an off-the-shelf agent (rejax's PPO) learning on AVD-TAM-v0, and the gymnasium adapters (check_env,
lock-step against the JAX env)."""

import dataclasses
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

import aodjax
import aodjax.gym
from aodjax.bundle import AVDBundle
from aodjax.envs import aod, germs
from aodjax.envs.gymnax_envs import LegacyStepAPI
from aodjax.germs_io import write_germs_pickle
from aodjax.graph import BundleError
from aodjax.synthetic_graphs import random_graph

SCANS = dict(train_scans=("Home_001_1",), test_scans=("Home_001_2",))


def tiny_bundle(seed=0) -> AVDBundle:
    """An AVD-like graph of 240 views split into two scans, random 8-dimensional features and scores."""
    graph = random_graph(seed, num_positions=40, headings=6, num_instances=6)
    n = graph.num_views
    graph = dataclasses.replace(graph, scan_of_view=(np.arange(n) >= n // 2).astype(np.int32),
                                scan_names=("Home_001_1", "Home_001_2"))
    rng = np.random.default_rng(seed)
    features = {m: rng.standard_normal((n, 8)).astype(np.float16) for m in ("rgb", "depth")}
    scores = np.where(graph.visible, rng.random(graph.visible.shape), 0).astype(np.float32)
    return AVDBundle(Path("tiny-bundle"), graph, features, None, scores, {})


BUNDLE = tiny_bundle()


def tiny_beliefs(root: Path) -> Path:
    rng = np.random.default_rng(0)
    for split in ("train", "test"):
        for arm in germs.ARMS:
            labels = np.repeat(np.arange(3), 6)
            tracks = np.repeat(np.arange(3), 6)
            poses = np.tile(np.arange(6) * 300, 3)
            beliefs = rng.dirichlet(np.ones(3), labels.size)
            write_germs_pickle(root / f"{split}-{arm}.pickle", beliefs, poses, labels, tracks, {"a": 0, "b": 1, "c": 2})
    return root


def test_registry_names_options_and_one_line_errors(tmp_path):
    assert aodjax.registered() == ("AVD-TAM-v0", "AVD-History-v0", "GERMS-v0")
    with pytest.raises(ValueError, match="unknown environment 'CartPole-v1'; registered: AVD-TAM-v0"):
        aodjax.make("CartPole-v1")
    with pytest.raises(ValueError, match="unknown option 'max_step'"):
        aodjax.make("AVD-TAM-v0", bundle=BUNDLE, max_step=3)
    with pytest.raises(BundleError, match=r"nothing-here: no bundle here \(run `make precompute`\)"):
        aodjax.make("AVD-TAM-v0", bundle=tmp_path / "nothing-here")
    with pytest.raises(BundleError, match=r"no-beliefs: no GERMS belief files here \(run `make precompute`\)"):
        aodjax.make("GERMS-v0", beliefs=tmp_path / "no-beliefs")
    with pytest.raises(ValueError, match="scan 'Home_009_1' is not in the bundle"):
        aodjax.make("AVD-TAM-v0", bundle=BUNDLE, train_scans=("Home_009_1",))
    with pytest.raises(ValueError, match="split must be one of train, test"):
        aodjax.make("AVD-History-v0", bundle=BUNDLE, test_scans=("Home_001_2",), split="val")


def test_splits_hold_the_tasks_of_their_scans():
    graph = BUNDLE.graph
    for name, options in (("AVD-TAM-v0", SCANS), ("AVD-History-v0", {"test_scans": ("Home_001_2",)})):
        for split, scan in (("train", 0), ("test", 1)):
            _, params = aodjax.make(name, bundle=BUNDLE, split=split, **options)
            views = np.asarray(params.env.task_view)
            assert views.size > 0 and np.all(graph.scan_of_view[views] == scan)
    env, params = aodjax.make("AVD-History-v0", bundle=BUNDLE, test_scans=("Home_001_2",))
    assert env.config == aod.EnvConfig(reward="history", history_len=3, max_visited=6, replace_impossible=True,
                                       end_on_revisit=True)
    assert int(params.max_steps_in_episode) == 5 and float(params.env.success_score) == pytest.approx(0.8)


def test_params_live_on_one_device(tmp_path):
    """With two devices (conftest), every table of each env's params is on the first device alone: an
    array on both would spread every step of the env over both."""
    assert len(jax.local_devices()) >= 2
    for name, options in (("AVD-TAM-v0", dict(bundle=BUNDLE, **SCANS)),
                          ("AVD-History-v0", dict(bundle=BUNDLE, test_scans=("Home_001_2",))),
                          ("GERMS-v0", dict(beliefs=tiny_beliefs(tmp_path)))):
        _, params = aodjax.make(name, **options)
        assert {device for leaf in jax.tree.leaves(params) for device in leaf.devices()} == {jax.local_devices()[0]}


@pytest.mark.parametrize("name, options", [("AVD-TAM-v0", dict(SCANS, oda=0.7, history_len=2)),
                                           ("AVD-History-v0", {"test_scans": ("Home_001_2",)})])
def test_class_step_is_auto_reset_with_the_features_gathered_in(name, options):
    """Over a batch of steps, the vector observation is features[view], the normalised box, the mask and
    the one-hot past moves of the module's Obs (built here in NumPy), and state, reward and flags are
    aod.auto_reset's with the same keys; the observations lie in the observation space."""
    env, params = aodjax.make(name, bundle=BUNDLE, **options)
    index_env, _ = aodjax.make(name, bundle=BUNDLE, observation="index", **options)
    step = jax.jit(jax.vmap(env.step, in_axes=(0, 0, 0, None)))
    module_step = jax.jit(jax.vmap(aod.auto_reset, in_axes=(0, 0, 0, None, None)), static_argnums=4)
    keys = jax.random.split(jax.random.key(0), 16)
    obs, state = jax.vmap(env.reset, in_axes=(0, None))(keys, params)
    index_obs, index_state = jax.vmap(index_env.reset, in_axes=(0, None))(keys, params)
    features, shift, scale = (np.asarray(x) for x in (params.features, params.box_shift, params.box_scale))
    space = env.observation_space(params)
    assert space.shape == (8 + 10 + 6 * env.config.history_len,)

    def expected(o: aod.Obs):
        moves = np.asarray(o.past_moves)
        one_hot = (moves[..., None] == np.arange(6)).reshape(len(moves), -1)
        return np.concatenate([features[np.asarray(o.view)], (np.asarray(o.box) - shift) * scale,
                               np.asarray(o.mask, np.float32), one_hot], -1)

    for t in range(12):
        np.testing.assert_allclose(np.asarray(obs), expected(index_obs), rtol=1e-6, atol=1e-6)
        assert bool(jax.vmap(space.contains)(obs).all())
        keys = jax.random.split(jax.random.key(t + 1), 16)
        actions = jax.random.randint(jax.random.key(100 + t), (16,), 0, 6)
        obs, state, reward, terminated, truncated, info = step(keys, state, actions, params)
        index_obs, index_state, *want = module_step(keys, index_state, actions, params.env, env.config)
        for got, wanted in zip((reward, terminated, truncated), want[:3]):
            np.testing.assert_array_equal(np.asarray(got), np.asarray(wanted))
        jax.tree.map(np.testing.assert_array_equal, state, index_state)
        np.testing.assert_allclose(np.asarray(info["final_observation"]), expected(want[3]["final_obs"]), atol=1e-6)
        np.testing.assert_array_equal(np.asarray(info["terminated"]), np.asarray(terminated))


def test_germs_class_is_the_module_env(tmp_path):
    env, params = aodjax.make("GERMS-v0", beliefs=tiny_beliefs(tmp_path), arm="left", max_steps=3,
                              observation="belief_and_pose")
    assert env.observation_space(params).shape == (4,) and env.action_space(params).n == 10
    auto_reset = jax.jit(germs.auto_reset, static_argnums=4)
    obs, state = env.reset(jax.random.key(0), params)
    _, want_state = germs.reset(jax.random.key(0), params, env.config)
    jax.tree.map(np.testing.assert_array_equal, state, want_state)
    for t in range(4):
        key = jax.random.key(t)
        obs, state, reward, terminated, truncated, info = env.step(key, state, t % 10, params)
        assert bool(env.observation_space(params).contains(obs))
        want = auto_reset(key, want_state, t % 10, params, env.config)
        want_state = want[1]
        np.testing.assert_allclose(np.asarray(obs), np.asarray(want[0]), rtol=1e-6)   # jit and eager round apart
        assert float(reward) == float(want[2]) and bool(truncated) == bool(want[4]) == (t == 2)


def test_rejax_ppo_learns_the_training_tasks_and_beats_random():
    """rejax's PPO, as published, through gymnax's five-value step wrapper: over the training tasks of the
    tiny bundle (episodes of 20 moves), the trained policy reaches the end state more often and earns a
    higher return than uniformly random moves, both measured by rejax's own evaluate over 256 episodes."""
    from rejax import PPO
    from rejax.evaluate import evaluate

    env, params = aodjax.make("AVD-TAM-v0", bundle=BUNDLE, max_steps=20, **SCANS)
    legacy = LegacyStepAPI(env)
    algo = PPO.create(env=legacy, env_params=params, total_timesteps=8192, eval_freq=8192,
                      skip_initial_evaluation=True, num_envs=16, num_steps=32, num_epochs=4, num_minibatches=4,
                      learning_rate=3e-3)
    train_state, _ = jax.jit(algo.train)(jax.random.key(0))
    random_act = lambda obs, key: jax.random.randint(key, (), 0, 6)  # noqa: E731
    results = {}
    for policy, act in (("PPO", algo.make_act(train_state)), ("Random", random_act)):
        lengths, returns = evaluate(act, jax.random.key(1), legacy, params, 256, 20)
        results[policy] = float(np.mean(np.asarray(lengths) < 20)), float(np.mean(returns))
    assert results["PPO"][0] > results["Random"][0] + 0.2, results
    assert results["PPO"][1] > results["Random"][1] + 5.0, results


@pytest.mark.parametrize("name, options", [("AVD-TAM-v0", dict(SCANS, max_steps=8)),
                                           ("AVD-TAM-v0", dict(SCANS, observation="index", history_len=2)),
                                           ("AVD-History-v0", {"test_scans": ("Home_001_2",)})])
def test_gymnasium_check_env(name, options):
    check_env(aodjax.gym.GymEnv(name, bundle=BUNDLE, **options), skip_render_check=True)


def test_gymnasium_check_env_germs(tmp_path):
    check_env(aodjax.gym.GymEnv("GERMS-v0", beliefs=tiny_beliefs(tmp_path)), skip_render_check=True)


def test_gym_env_in_lock_step_with_the_jax_env():
    """GymEnv's observations, rewards and flags are the JAX env's step_env for the keys of its documented
    scheme (reset(seed) -> key(seed), every call splits off its own key), episode after episode."""
    gym_env = aodjax.gym.GymEnv("AVD-TAM-v0", bundle=BUNDLE, max_steps=6, oda=0.8, **SCANS)
    env, params = aodjax.make("AVD-TAM-v0", bundle=BUNDLE, max_steps=6, oda=0.8, **SCANS)
    reset_env, step_env = jax.jit(env.reset_env), jax.jit(env.step_env)
    is_truncated = jax.jit(env.is_truncated)
    rng = np.random.default_rng(0)
    key = None
    episodes = 0
    for episode in range(3):
        obs, _ = gym_env.reset(seed=7 if episode == 0 else None)
        key = jax.random.key(7) if episode == 0 else key
        key, reset_key = jax.random.split(key)
        want_obs, state = reset_env(reset_key, params)
        np.testing.assert_array_equal(obs, np.asarray(want_obs))
        done = False
        while not done:
            action = int(rng.integers(6))
            obs, reward, terminated, truncated, _ = gym_env.step(action)
            key, step_key = jax.random.split(key)
            want_obs, state, want_reward, want_terminated, _ = step_env(step_key, state, action, params)
            want_truncated = bool(is_truncated(state, params)) and not bool(want_terminated)
            np.testing.assert_array_equal(obs, np.asarray(want_obs))
            assert (reward, terminated, truncated) == (float(want_reward), bool(want_terminated), want_truncated)
            done = terminated or truncated
        episodes += 1
    assert episodes == 3


def test_gym_vector_env_in_lock_step_with_the_vmapped_jax_env():
    """GymVectorEnv = jit(vmap(env.step)) with one key per env (split from the seed's), auto-resetting in
    the same step; info["final_obs"] is the observation before the reset."""
    num_envs = 5
    vector = aodjax.gym.GymVectorEnv("AVD-TAM-v0", num_envs=num_envs, bundle=BUNDLE, max_steps=4, **SCANS)
    env, params = aodjax.make("AVD-TAM-v0", bundle=BUNDLE, max_steps=4, **SCANS)
    assert vector.observation_space.shape == (num_envs, 18)
    split = jax.vmap(jax.random.split)
    obs, _ = vector.reset(seed=3)
    pairs = split(jax.random.split(jax.random.key(3), num_envs))
    keys = pairs[:, 0]
    want_obs, state = jax.vmap(env.reset, in_axes=(0, None))(pairs[:, 1], params)
    np.testing.assert_array_equal(obs, np.asarray(want_obs))
    rng = np.random.default_rng(1)
    ended = 0
    for _ in range(10):
        actions = rng.integers(0, 6, num_envs)
        obs, reward, terminated, truncated, info = vector.step(actions)
        pairs = split(keys)
        keys = pairs[:, 0]
        want_obs, state, *want = jax.vmap(env.step, in_axes=(0, 0, 0, None))(pairs[:, 1], state,
                                                                            jnp.asarray(actions), params)
        np.testing.assert_array_equal(obs, np.asarray(want_obs))
        for got, wanted in zip((reward, terminated, truncated), want[:3]):
            np.testing.assert_array_equal(got, np.asarray(wanted))
        np.testing.assert_array_equal(info["final_obs"], np.asarray(want[3]["final_observation"]))
        np.testing.assert_array_equal(info["_final_obs"], terminated | truncated)
        ended += int((terminated | truncated).sum())
    assert ended >= num_envs       # every env went through at least one auto-reset (4-move episodes)
