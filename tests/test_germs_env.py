"""The GERMS environment against plain Python: naive-Bayes fusion, nearest pose, both range rules."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from aodjax.envs import germs


def python_wrap(p, lo, hi):
    """DataLoader.get_data_for_pose of the public code, transcribed."""
    if p > hi:
        p = p - hi
    elif 0 < p < lo:
        p = hi - p
    elif p < 0:
        p = hi - (lo - p)
    return p


def python_nearest(poses, target):
    best = 0
    for i, pose in enumerate(poses):
        if abs(pose - target) < abs(poses[best] - target):
            best = i
    return best


def test_fusion_equals_direct_product():
    rng = np.random.default_rng(0)
    frames = rng.dirichlet(np.ones(7) * 0.5, 6).astype(np.float32)
    log_b = germs.normalise_log(jnp.log(frames[0]))
    for x in frames[1:]:
        log_b = germs.fuse(log_b, jnp.log(x))
    product = np.prod(frames.astype(np.float64), axis=0)
    np.testing.assert_allclose(np.exp(log_b), product / product.sum(), rtol=1e-5)


def test_public_code_wrap_cases():
    for p, expected in [(90, 1910), (-30, 1870), (2050, 50)]:
        assert python_wrap(p, 100, 2000) == expected
        assert int(germs.target_pose(p, 0, 100, 2000, "wrap")) == expected
    assert int(germs.target_pose(90, 0, 100, 2000, "clamp")) == 100
    assert int(germs.target_pose(2050, 0, 100, 2000, "clamp")) == 2000


def test_range_rules_and_nearest_pose_against_python():
    rng = np.random.default_rng(1)
    poses = np.sort(rng.choice(np.arange(200, 2300), 40, replace=False)).astype(np.int32)
    padded = np.concatenate([poses, np.full(5, germs.PAD_POSE, np.int32)])
    lo, hi = int(poses[0]), int(poses[-1])
    starts = rng.integers(-700, 3100, 300)
    offsets = rng.choice(germs.ACTION_TICKS, 300)
    for rule in ("clamp", "wrap"):
        got_pose = np.asarray(jax.vmap(lambda p, o: germs.target_pose(p, o, lo, hi, rule))(starts, offsets))
        got_frame = np.asarray(jax.vmap(lambda t: germs.nearest_frame(jnp.asarray(padded), t))(got_pose))
        for s, o, gp, gf in zip(starts, offsets, got_pose, got_frame):
            want = min(max(s + o, lo), hi) if rule == "clamp" else python_wrap(s + o, lo, hi)
            assert gp == want
            assert gf == python_nearest(list(poses), want)


def test_step_follows_track_and_rewards():
    # one track of 3 classes, poses 0, 100, ..., 900; frame k believes class k % 3 most
    poses = np.arange(10, dtype=np.int32)[None] * 100
    beliefs = np.full((1, 10, 3), 0.1, np.float32)
    beliefs[0, np.arange(10), np.arange(10) % 3] = 0.8
    tracks = germs.TrackSet(beliefs=beliefs, poses=poses, lengths=np.array([10], np.int32),
                            labels=np.array([1], np.int32), arms=np.zeros(1, np.int8),
                            track_ids=np.zeros(1, np.int64), rows=np.arange(10)[None],
                            class_names=("a", "b", "c"))
    params = germs.make_env_params(tracks)
    for reward_kind in ("paper", "margin"):
        config = germs.EnvConfig(reward=reward_kind)
        _, state = germs.reset_to(jax.random.key(0), params, config, 0, 1)       # frame 1 (pose 100) says class 1
        _, state, reward, term, trunc, info = germs.step(jax.random.key(0), state, 7, params, config)  # +128
        assert int(state.frame) == 2 and int(state.steps) == 1 and not bool(term)
        fused = np.array([0.1 * 0.1, 0.8 * 0.1, 0.1 * 0.8])   # tie between classes 1 and 2: argmax picks 1
        np.testing.assert_allclose(np.exp(state.log_belief), fused / fused.sum(), rtol=1e-5)
        assert bool(info["correct"]) and float(reward) == (10.0 if reward_kind == "paper" else pytest.approx(0.0))
        _, state, reward, *_ = germs.step(jax.random.key(0), state, 0, params, config)  # -32 from 200 -> frame 2
        assert int(state.frame) == 2 and float(reward) == -10.0


def test_margin_reward_off_a_tie_against_hand_values():
    """From frame 1 (pose 100, class 1 at 0.8) a +32 rotation reaches pose 132, nearest frame 1 again, which
    every_move fuses a second time: P proportional to (0.1^2, 0.8^2, 0.1^2), top-2 margin 0.63 / 0.66."""
    poses = np.arange(10, dtype=np.int32)[None] * 100
    beliefs = np.full((1, 10, 3), 0.1, np.float32)
    beliefs[0, np.arange(10), np.arange(10) % 3] = 0.8
    tracks = germs.TrackSet(beliefs=beliefs, poses=poses, lengths=np.array([10], np.int32),
                            labels=np.array([1], np.int32), arms=np.zeros(1, np.int8),
                            track_ids=np.zeros(1, np.int64), rows=np.arange(10)[None], class_names=("a", "b", "c"))
    params = germs.make_env_params(tracks)
    fused = np.array([0.01, 0.64, 0.01]) / 0.66                   # frame 1 fused twice, normalised
    for label, reward in ((1, 10 * 0.63 / 0.66), (0, -10.0)):   # right: 10 x margin; wrong: -10
        params = params.replace(labels=jnp.array([label], jnp.int32))
        config = germs.EnvConfig(reward="margin")
        _, state = germs.reset_to(jax.random.key(0), params, config, 0, 1)
        _, state, got, *_ = germs.step(jax.random.key(0), state, 5, params, config)   # +32: pose 132 -> frame 1
        assert int(state.frame) == 1
        np.testing.assert_allclose(np.exp(state.log_belief), fused, rtol=1e-5)
        assert float(got) == pytest.approx(reward, rel=1e-5)


def line_tracks(num_frames=10, classes=3):
    """One track, poses 0, 100, ..., frame k believes class k % classes most."""
    poses = np.arange(num_frames, dtype=np.int32)[None] * 100
    beliefs = np.full((1, num_frames, classes), 0.1, np.float32)
    beliefs[0, np.arange(num_frames), np.arange(num_frames) % classes] = 0.8
    beliefs /= beliefs.sum(-1, keepdims=True)
    return germs.TrackSet(beliefs=beliefs, poses=poses, lengths=np.array([num_frames], np.int32),
                          labels=np.array([1], np.int32), arms=np.zeros(1, np.int8),
                          track_ids=np.zeros(1, np.int64), rows=np.arange(num_frames)[None],
                          class_names=tuple("abcdefg"[:classes]))


@pytest.mark.parametrize("fusion", ["every_move", "new_frames"])
def test_fusion_rules_against_direct_product(fusion):
    """A walk that runs into the low end (clamp) and comes back: every_move multiplies every frame reached,
    new_frames each distinct frame once."""
    tracks = line_tracks()
    params = germs.make_env_params(tracks)
    config = germs.EnvConfig(fusion=fusion)
    actions = [4, 0, 4, 4, 7, 7, 0]            # -512, -32, -512, -512, +128, +128, -32 ticks
    _, state = germs.reset_to(jax.random.key(0), params, config, 0, 3)
    frames = [3]
    for a in actions:                          # each move starts from the pose of the frame reached
        _, state, *_ = germs.step(jax.random.key(0), state, a, params, config)
        pose = min(max(int(tracks.poses[0, frames[-1]]) + int(germs.ACTION_TICKS[a]), 0), 900)
        frames.append(python_nearest(list(tracks.poses[0]), pose))
        assert int(state.frame) == frames[-1]
    counted = frames if fusion == "every_move" else sorted(set(frames))
    product = np.prod(tracks.beliefs[0, counted].astype(np.float64), axis=0)
    np.testing.assert_allclose(np.exp(state.log_belief), product / product.sum(), rtol=1e-4)
    assert np.asarray(state.fused).nonzero()[0].tolist() == sorted(set(frames))


def test_moves_to_new_frames_and_pose_observation_against_python():
    tracks = line_tracks()
    params = germs.make_env_params(tracks)
    for rule in ("clamp", "wrap"):
        config = germs.EnvConfig(range_rule=rule, fusion="new_frames", observation="belief_and_pose")
        _, state = germs.reset_to(jax.random.key(0), params, config, 0, 8)
        for a in (0, 2, 7):                    # fused: 8, 7, 6 (or as the range rule takes it), ...
            _, state, *_ = germs.step(jax.random.key(0), state, a, params, config)
        fused = set(np.asarray(state.fused).nonzero()[0].tolist())
        pose = int(tracks.poses[0, int(state.frame)])
        for a, offset in enumerate(germs.ACTION_TICKS):
            target = min(max(pose + offset, 0), 900) if rule == "clamp" else python_wrap(pose + offset, 0, 900)
            want_new = python_nearest(list(tracks.poses[0]), target) not in fused
            assert bool(germs.moves_to_new_frames(state, params, config)[a]) == want_new
        observation = np.asarray(germs.observe(state, params, config))
        assert observation.shape == (4,) and observation[3] == pytest.approx(pose / 900)
        np.testing.assert_allclose(observation[:3], np.exp(state.log_belief))


def test_evaluate_policy_counts_distinct_frames():
    params = germs.make_env_params(line_tracks())
    config = germs.EnvConfig(fusion="new_frames")
    always_up = lambda key, state: jnp.int32(7)      # +128 ticks: one frame up, then the clamp at 900  # noqa: E731
    curves = germs.evaluate_policy(jax.random.key(0), params, config, 4, always_up)
    starts = np.arange(10)
    want = [np.mean([len(set(min(s + j, 9) for j in range(k + 1))) for s in starts]) for k in range(5)]
    np.testing.assert_allclose(np.asarray(curves["distinct_frames"]), want, rtol=1e-6)


def test_random_on_the_masked_action_set_always_reaches_a_new_frame():
    """With at most four frames fused, some rotation always reaches a new one on this track, so Random-new
    sees k + 1 distinct frames after k moves, where uniform Random sometimes stays or returns."""
    from aodjax.agents import germs_baselines
    params = germs.make_env_params(line_tracks())
    config = germs.EnvConfig(fusion="new_frames")
    masked = germs_baselines.random_curves(jax.random.key(0), params, config, 3, revisits="masked")
    uniform = germs_baselines.random_curves(jax.random.key(0), params, config, 3)
    np.testing.assert_allclose(np.asarray(masked["distinct_frames"]), [1, 2, 3, 4])
    assert float(uniform["distinct_frames"][3]) < 4
    with pytest.raises(ValueError, match="revisits"):
        germs_baselines.random_curves(jax.random.key(0), params, config, 3, revisits="never")


def test_auto_reset_truncates_at_max_steps_and_restarts_from_reset():
    """max_steps is a leaf: the episode is truncated after it (never terminated) and the next state is
    reset(key)'s, the observation before it in info["final_obs"]; before that auto_reset is step."""
    params = germs.make_env_params(line_tracks(), max_steps=2)
    config = germs.EnvConfig()
    auto_reset = jax.jit(germs.auto_reset, static_argnums=4)
    _, state = germs.reset_to(jax.random.key(0), params, config, 0, 3)
    key = jax.random.key(5)
    obs, state, _, terminated, truncated, info = auto_reset(key, state, 7, params, config)
    assert not terminated and not truncated and int(state.steps) == 1
    np.testing.assert_array_equal(np.asarray(obs), np.asarray(info["final_obs"]))
    stepped = germs.step(key, state, 7, params, config)
    obs, state, _, terminated, truncated, info = auto_reset(key, state, 7, params, config)
    assert not terminated and truncated and int(state.steps) == 0
    reset_obs, reset_state = germs.reset(key, params, config)
    np.testing.assert_array_equal(np.asarray(obs), np.asarray(reset_obs))
    assert int(state.frame) == int(reset_state.frame) and int(state.track) == int(reset_state.track)
    np.testing.assert_array_equal(np.asarray(info["final_obs"]), np.asarray(stepped[0]))
