"""The AOD environment against a plain-Python environment written here; vmap, ODA, history rules."""

import dataclasses
import functools

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from aodjax.actions import BACKWARD, FORWARD, LEFT, RIGHT, ROTATE_CCW, ROTATE_CW
from aodjax.envs.aod import EnvConfig, EnvParams, auto_reset, make_env_params, observed_box, reset, reset_to, step
from test_views_gmes import corridor_graph, shuffled_random_graph

step_jit = jax.jit(step, static_argnums=4)
reset_to_jit = jax.jit(reset_to, static_argnums=2)
reset_batch = jax.jit(jax.vmap(reset, in_axes=(0, None, None)), static_argnums=2)

CONFIGS = [EnvConfig(reward="tam"), EnvConfig(reward="tam", end_on_revisit=True, history_len=2),
           EnvConfig(reward="history"),
           EnvConfig(reward="history", replace_impossible=True, end_on_revisit=True, max_visited=16)]


# ---------------------------------------------------------------- plain-Python environment
class PythonEnv:
    """The environment of aodjax/envs/aod.py's docstring, one step at a time, with lists and ifs."""

    def __init__(self, params: EnvParams, config: EnvConfig):
        self.p = jax.tree.map(np.asarray, params)
        self.config = config

    def reset_to(self, view, target):
        h = self.config.history_len
        self.view, self.target, self.steps = int(view), int(target), 0
        self.end = int(self.p.end_view[view, target])
        self.initial = float(self.p.score[view, target])
        self.history = [(-1, -1)] * h
        self.visited = [self.view]
        return self.obs()

    def obs(self):
        p = self.p
        return {"view": self.view, "box": p.box[self.view, self.target].tolist(),
                "mask": [bool(p.next[self.view, a] >= 0) for a in range(6)],
                "past_views": [v for v, _ in self.history], "past_moves": [a for _, a in self.history]}

    def step(self, action):
        p, config = self.p, self.config
        possible = [bool(p.next[self.view, a] >= 0) for a in range(6)]
        if config.replace_impossible and not possible[action] and any(possible):
            action = next(a for a in (FORWARD, LEFT, RIGHT, BACKWARD, ROTATE_CW, ROTATE_CCW) if possible[a])
        moved = possible[action]
        new_view = int(p.next[self.view, action]) if moved else self.view
        self.steps += 1
        revisit = new_view in self.visited
        score = float(p.score[new_view, self.target])
        last_step = self.steps >= int(p.max_steps)
        if config.reward == "tam":
            success = moved and new_view == self.end
            if not moved:
                reward = -1.0
            elif success:
                reward = 1.0
            else:
                reward = 1.0 if action == p.a_max[self.view, self.target] else -1.0
            terminated = success
        else:
            success = score > float(p.success_score)
            terminated = success or (config.end_on_revisit and revisit)
            if success or ((terminated or last_step) and score > self.initial):
                reward = score
            else:
                reward = 0.0
        terminated = terminated or (config.end_on_revisit and revisit)
        truncated = last_step and not terminated
        if config.history_len:
            self.history = self.history[1:] + [(self.view, action)]
        self.view = new_view
        self.visited.append(new_view)
        return self.obs(), reward, terminated, truncated, {"success": success, "executed_action": action,
                                                           "moved": moved, "revisit": revisit}


def assert_obs_equal(obs, expected):
    assert int(obs.view) == expected["view"]
    np.testing.assert_allclose(np.asarray(obs.box), expected["box"], rtol=1e-6)
    assert np.asarray(obs.mask).tolist() == expected["mask"]
    assert np.asarray(obs.past_views).tolist() == expected["past_views"]
    assert np.asarray(obs.past_moves).tolist() == expected["past_moves"]


@functools.cache
def random_params() -> EnvParams:
    graph = shuffled_random_graph(0, num_positions=20, rewire=0.3)
    scores = np.random.default_rng(0).uniform(0, 1, graph.visible.shape) * graph.visible
    return make_env_params(graph, scores=scores, tasks="labelled")


def with_leaves(params: EnvParams, max_steps=None, oda=None) -> EnvParams:
    """The same tables with other scalar leaves (no recompilation)."""
    if max_steps is not None:
        params = params.replace(max_steps=jnp.int32(max_steps))
    return params if oda is None else params.replace(oda=jnp.float32(oda))


@pytest.mark.parametrize("config", CONFIGS, ids=lambda c: f"{c.reward}-{c.replace_impossible}-{c.end_on_revisit}")
def test_step_matches_python_on_a_random_graph(config):
    params = with_leaves(random_params(), max_steps=7)
    python_env = PythonEnv(params, config)
    rng = np.random.default_rng(1)
    key = jax.random.key(0)
    seen = {"terminated": 0, "truncated": 0, "success": 0, "replaced": 0}
    for episode in range(25):
        task = rng.integers(params.task_view.shape[0])
        view, target = int(params.task_view[task]), int(params.task_target[task])
        obs, state = reset_to_jit(key, params, config, view, target)
        assert_obs_equal(obs, python_env.reset_to(view, target))
        done = False
        while not done:
            action = int(rng.integers(6))
            obs, state, reward, terminated, truncated, info = step_jit(key, state, action, params, config)
            expected_obs, expected_reward, expected_terminated, expected_truncated, expected_info = python_env.step(action)
            assert_obs_equal(obs, expected_obs)
            assert float(reward) == pytest.approx(expected_reward, rel=1e-6)
            assert (bool(terminated), bool(truncated)) == (expected_terminated, expected_truncated)
            for name, value in expected_info.items():
                assert info[name].item() == value, name
            done = expected_terminated or expected_truncated
            seen["terminated"] += expected_terminated
            seen["truncated"] += expected_truncated
            seen["success"] += expected_info["success"]
            seen["replaced"] += expected_info["executed_action"] != action
    assert seen["terminated"] and seen["truncated"]                     # both endings were exercised
    if config.replace_impossible:
        assert seen["replaced"]


# ---------------------------------------------------------------- hand-built corridor (known answers)
@functools.cache
def corridor_params(tasks="gmes", max_steps=100):
    scores = np.array([[0.1], [0.3], [0.5], [0.85], [0.9]])
    return make_env_params(corridor_graph(), scores=scores, tasks=tasks, max_steps=max_steps)


def run(params, config, view, actions):
    obs, state = reset_to_jit(jax.random.key(0), params, config, view, 0)
    out = []
    for action in actions:
        obs, state, reward, terminated, truncated, info = step_jit(jax.random.key(0), state, action, params, config)
        out.append((int(obs.view), round(float(reward), 6), bool(terminated), bool(truncated), int(info["executed_action"])))
    return out


def test_tam_rewards_on_the_corridor():
    params = corridor_params()
    np.testing.assert_array_equal(np.asarray(params.task_view), [0, 1, 2, 3])   # GMES tasks, end state 4
    config = EnvConfig(reward="tam")
    trace = run(params, config, 0, [FORWARD, ROTATE_CW, FORWARD, BACKWARD, FORWARD, FORWARD, FORWARD])
    assert [t[:4] for t in trace] == [(1, 1.0, False, False),    # a_max
                                      (1, -1.0, False, False),   # impossible: stay
                                      (2, 1.0, False, False),
                                      (1, -1.0, False, False),   # possible but not a_max
                                      (2, 1.0, False, False), (3, 1.0, False, False),
                                      (4, 1.0, True, False)]     # end state
    truncated = run(with_leaves(params, max_steps=2), config, 0, [LEFT, LEFT])
    assert [t[2:4] for t in truncated] == [(False, False), (False, True)]


def test_history_rewards_replacement_and_revisit_on_the_corridor():
    params = corridor_params(tasks="labelled", max_steps=3)
    config = EnvConfig(reward="history", replace_impossible=True, end_on_revisit=True)
    # rotate_cw is impossible at 0: replaced by forward (first possible of forward, left, right, ...);
    # 0.85 at view 3 > 0.8: success, reward = score
    assert run(params, config, 0, [ROTATE_CW, FORWARD, FORWARD]) == [
        (1, 0.0, False, False, FORWARD), (2, 0.0, False, False, FORWARD), (3, 0.85, True, False, FORWARD)]
    # forward is impossible at 4: replaced by backward (to 3, 0.85: success)
    assert run(params, config, 4, [FORWARD]) == [(3, 0.85, True, False, BACKWARD)]
    # back at a visited view: the episode ends; reward = final score if it beats the initial one
    assert run(params, config, 1, [BACKWARD, FORWARD]) == [(0, 0.0, False, False, BACKWARD),
                                                           (1, 0.0, True, False, FORWARD)]
    assert run(params, config, 0, [FORWARD, FORWARD, BACKWARD]) == [
        (1, 0.0, False, False, FORWARD), (2, 0.0, False, False, FORWARD), (1, 0.3, True, False, BACKWARD)]
    # no success by max_steps: the final score 0.5 beats the initial 0.3 -> reward 0.5
    plain = EnvConfig(reward="history")
    assert [t[:4] for t in run(params, plain, 1, [LEFT, LEFT, FORWARD])] == [
        (1, 0.0, False, False), (1, 0.0, False, False), (2, 0.5, False, True)]
    # ... and a final score below the initial one gives 0
    assert run(params, plain, 2, [BACKWARD, LEFT, LEFT])[-1][:4] == (1, 0.0, False, True)


# ---------------------------------------------------------------- ODA, vmap, reset
def test_oda_one_never_corrupts_and_zero_always_does():
    params = random_params()
    visible_view, visible_target = params.task_view[0], params.task_target[0]
    keys = jax.random.split(jax.random.key(3), 500)
    boxes = jax.jit(jax.vmap(observed_box, in_axes=(0, None, None, None)))
    true_box = np.asarray(params.box[visible_view, visible_target])
    right = np.asarray(boxes(keys, params.replace(oda=jnp.float32(1.0)), visible_view, visible_target))
    np.testing.assert_array_equal(right, np.broadcast_to(true_box, right.shape))
    wrong = np.asarray(boxes(keys, params.replace(oda=jnp.float32(0.0)), visible_view, visible_target))
    np.testing.assert_array_equal(wrong[:, 2:], np.broadcast_to(true_box[2:], (500, 2)))      # same size
    assert (np.abs(wrong[:, :2] - true_box[:2]).max(-1) > 0).all()                            # moved
    assert (wrong[:, :2] >= wrong[:, 2:] / 2 - 1e-6).all() and (wrong[:, :2] <= 1 - wrong[:, 2:] / 2 + 1e-6).all()
    half = np.asarray(boxes(keys, params.replace(oda=jnp.float32(0.7)), visible_view, visible_target))
    assert abs((half != true_box).any(-1).mean() - 0.3) < 0.07
    hidden_view, hidden_target = np.argwhere(~np.asarray(params.visible))[0]
    assert not np.asarray(boxes(keys, params.replace(oda=jnp.float32(0.0)), hidden_view, hidden_target)).any()


def test_vmap_equals_a_loop_of_single_steps():
    params = with_leaves(random_params(), oda=0.5)
    config = EnvConfig(reward="history", replace_impossible=True, end_on_revisit=True)
    batch = 8
    keys = jax.random.split(jax.random.key(5), batch)
    _, states = reset_batch(keys, params, config)
    actions = jnp.arange(batch) % 6
    batched_step = jax.jit(jax.vmap(auto_reset, in_axes=(0, 0, 0, None, None)), static_argnums=4)
    single_step = jax.jit(auto_reset, static_argnums=4)
    for _ in range(3):
        keys = jax.vmap(lambda k: jax.random.split(k)[0])(keys)
        batched = batched_step(keys, states, actions, params, config)
        for i in range(batch):
            single = single_step(keys[i], jax.tree.map(lambda x: x[i], states), actions[i], params, config)
            jax.tree.map(lambda b, s: np.testing.assert_array_equal(np.asarray(b)[i], np.asarray(s)), batched, single)
        states = batched[1]


def test_vmap_over_oda_as_a_hyperparameter():
    params = random_params()
    config = EnvConfig()
    odas = jnp.array([0.0, 1.0])
    axes = jax.tree.map(lambda _: None, params).replace(oda=0)
    obs, _ = jax.jit(jax.vmap(reset, in_axes=(None, axes, None)), static_argnums=2)(
        jax.random.key(0), params.replace(oda=odas), config)
    _, state = jax.jit(reset, static_argnums=2)(jax.random.key(0), params, config)
    true_box = np.asarray(params.box[state.view, state.target])
    np.testing.assert_array_equal(np.asarray(obs.box[1]), true_box)
    assert (np.asarray(obs.box[0]) != true_box).any() and np.allclose(obs.box[0][2:], true_box[2:])


def test_reset_draws_tasks_and_auto_reset_restarts():
    params = with_leaves(corridor_params(), max_steps=1)
    config = EnvConfig()
    keys = jax.random.split(jax.random.key(0), 64)
    _, states = reset_batch(keys, params, config)
    assert set(np.asarray(states.view).tolist()) == {0, 1, 2, 3}
    assert (np.asarray(states.end_view) == 4).all() and (np.asarray(states.steps) == 0).all()
    obs, state = reset_to_jit(jax.random.key(1), params, config, 2, 0)
    obs, state, reward, terminated, truncated, info = jax.jit(auto_reset, static_argnums=4)(
        jax.random.key(2), state, FORWARD, params, config)
    assert bool(truncated) and int(info["final_obs"].view) == 3
    assert int(state.steps) == 0 and int(obs.view) == int(state.view) and int(obs.past_views[-1]) == -1


def test_config_is_static_and_hashable():
    assert hash(EnvConfig(reward="history")) == hash(dataclasses.replace(EnvConfig(), reward="history"))
    params = corridor_params()
    _, state = reset_to_jit(jax.random.key(0), params, EnvConfig(), 0, 0)
    with pytest.raises(ValueError, match="reward"):
        jax.eval_shape(functools.partial(step, config=EnvConfig(reward="other")), jax.random.key(0), state, 0, params)


def test_auto_reset_restarts_only_the_ended_envs():
    """Over many steps of a batch: where an episode ended the state and observation are reset_to's for one
    of the tasks, elsewhere they are step's; with oda = 1 the observations carry the true boxes."""
    params = with_leaves(random_params(), max_steps=3)
    config = EnvConfig(reward="history", end_on_revisit=True)
    batch = 32
    _, states = reset_batch(jax.random.split(jax.random.key(7), batch), params, config)
    batched_auto_reset = jax.jit(jax.vmap(auto_reset, in_axes=(0, 0, 0, None, None)), static_argnums=4)
    batched_step = jax.jit(jax.vmap(step, in_axes=(0, 0, 0, None, None)), static_argnums=4)
    tasks = set(zip(np.asarray(params.task_view).tolist(), np.asarray(params.task_target).tolist()))
    restarted = continued = 0
    for t in range(6):
        keys = jax.random.split(jax.random.key(100 + t), batch)
        actions = jax.random.randint(jax.random.key(200 + t), (batch,), 0, 6)
        obs, new_states, _, terminated, truncated, info = batched_auto_reset(keys, states, actions, params, config)
        stepped_obs, stepped, *_ = batched_step(keys, states, actions, params, config)
        jax.tree.map(np.testing.assert_array_equal, info["final_obs"], stepped_obs)
        for i in np.flatnonzero(~np.asarray(terminated | truncated)):
            jax.tree.map(lambda a, b: np.testing.assert_array_equal(a[i], b[i]),
                         (obs, new_states), (stepped_obs, stepped))
            continued += 1
        for i in np.flatnonzero(np.asarray(terminated | truncated)):
            view, target = int(new_states.view[i]), int(new_states.target[i])
            assert (view, target) in tasks
            expected = reset_to_jit(jax.random.key(0), params, config, view, target)
            jax.tree.map(lambda a, b: np.testing.assert_array_equal(a[i], b), (obs, new_states), expected)
            restarted += 1
        states = new_states
    assert restarted and continued



def test_reset_draws_each_task_equally_often():
    params = corridor_params()                                      # 4 tasks with different start views
    _, states = reset_batch(jax.random.split(jax.random.key(9), 4000), params, EnvConfig())
    counts = np.bincount(np.asarray(states.view), minlength=4)[np.asarray(params.task_view)]
    assert (np.abs(counts - 1000) < 5 * np.sqrt(4000 * 0.25 * 0.75)).all(), counts   # 5 binomial sigmas


def python_threefry_first_word(key_words, counter):
    """Threefry-2x32 with 20 rounds (Salmon et al. 2011) of the counter pair (0, counter) under the key
    (k0, k1), plain Python: its first output word, which is jax.random.fold_in(key, counter)'s first."""
    mask = 0xFFFFFFFF
    k0, k1 = (int(w) for w in key_words)
    schedule = (k0, k1, k0 ^ k1 ^ 0x1BD11BDA)
    x0, x1 = k0, (counter + k1) & mask
    for group in range(5):
        for rotation in ((13, 15, 26, 6), (17, 29, 16, 24))[group % 2]:
            x0 = (x0 + x1) & mask
            x1 = (((x1 << rotation) | (x1 >> (32 - rotation))) & mask) ^ x0
        x0 = (x0 + schedule[(group + 1) % 3]) & mask
        x1 = (x1 + schedule[(group + 2) % 3] + group + 1) & mask
    return x0


def test_auto_reset_random_streams_follow_the_documented_keys():
    """The streams the committed results were made with: over 150 steps of 16 envs, a restarted env's task
    is task number (first word of fold_in(key, 1)) mod M, and with oda < 1 the observed box is drawn from
    uniform(fold_in(key, 0), (3,)) after a step and from uniform(fold_in(key, 2), (3,)) after a reset."""
    oda = 0.6
    params = with_leaves(random_params(), max_steps=4, oda=oda)
    config = EnvConfig(reward="tam", max_visited=1)
    batch = 16
    _, states = reset_batch(jax.random.split(jax.random.key(3), batch), params, config)
    batched_auto_reset = jax.jit(jax.vmap(auto_reset, in_axes=(0, 0, 0, None, None)), static_argnums=4)
    uniform_draws = jax.jit(jax.vmap(lambda key, data: jax.random.uniform(jax.random.fold_in(key, data), (3,))))
    p = jax.tree.map(np.asarray, params)
    num_tasks = p.task_view.shape[0]
    restarts = corrupted = 0
    for t in range(150):
        keys = jax.random.split(jax.random.key(1000 + t), batch)
        actions = jax.random.randint(jax.random.key(2000 + t), (batch,), 0, 6)
        obs, states, _, terminated, truncated, _ = batched_auto_reset(keys, states, actions, params, config)
        done = np.asarray(terminated | truncated)
        draws = np.asarray(uniform_draws(keys, jnp.where(done, 2, 0)))
        key_words = np.asarray(jax.random.key_data(keys))
        views, targets, boxes = np.asarray(states.view), np.asarray(states.target), np.asarray(obs.box)
        for i in range(batch):
            if done[i]:
                task = python_threefry_first_word(key_words[i], 1) % num_tasks
                assert (views[i], targets[i]) == (p.task_view[task], p.task_target[task])
                restarts += 1
            true_box = p.box[views[i], targets[i]]
            wrong = draws[i, 0] >= oda and p.visible[views[i], targets[i]]
            size = true_box[2:]
            expected = np.concatenate([size / 2 + draws[i, 1:] * (1 - size), size]) if wrong else true_box
            np.testing.assert_allclose(boxes[i], expected, rtol=1e-6, atol=1e-7)
            corrupted += wrong
    assert restarts > 100 and corrupted > 100
