"""DQL on a probe track set where one rotation (+pi/4 towards the informative end) is clearly best."""

import jax
import numpy as np

from aodjax.agents import dql, germs_baselines
from aodjax.envs import germs


def probe_tracks(num_tracks=16, classes=4):
    """Poses 0..2048 every 32 ticks; below 1700 every frame leans to a wrong class, above it the truth is clear."""
    poses = np.tile(np.arange(0, 2049, 32, dtype=np.int32), (num_tracks, 1))
    labels = (np.arange(num_tracks) % classes).astype(np.int32)
    beliefs = np.full(poses.shape + (classes,), 0.2, np.float32)
    for k in range(num_tracks):
        wrong = (labels[k] + 1) % classes
        beliefs[k, :, wrong] = 0.4
        clear = poses[k] >= 1700
        beliefs[k, clear] = 0.1 / (classes - 1)
        beliefs[k, clear, labels[k]] = 0.9
    beliefs /= beliefs.sum(-1, keepdims=True)
    return germs.TrackSet(beliefs=beliefs, poses=poses, lengths=np.full(num_tracks, poses.shape[1], np.int32),
                          labels=labels, arms=np.zeros(num_tracks, np.int8), track_ids=np.arange(num_tracks),
                          rows=np.tile(np.arange(poses.shape[1]), (num_tracks, 1)), class_names=tuple("abcd"))


def probe_data():
    params = germs.make_env_params(probe_tracks())
    return dql.GermsData(train=params, test=params)


def test_dql_learns_the_best_rotation():
    data = probe_data()
    config = dql.Config(hidden=32, batch_size=64, iterations=400, num_chunks=2, eval_steps=4)
    hparams = dql.HParams(lr_decay_every=300.0)
    trainer = dql.make_train(config)
    state, metrics = jax.jit(trainer.train)(jax.random.key(0), hparams, data)
    accuracy = np.asarray(jax.jit(trainer.evaluate)(state, hparams, data)["accuracy"])
    random = np.asarray(germs_baselines.random_curves(jax.random.key(1), data.test, config.env, 4)["accuracy"])
    assert np.isfinite(np.asarray(metrics["loss"])).all()
    assert accuracy[0] == random[0]                 # the same first frames
    assert accuracy[3] > 0.85 and accuracy[3] > random[3] + 0.4, (accuracy, random)
    # the greedy policy from the first frames is +pi/4 (action 9)
    q = trainer_q(trainer, state, config, data)
    assert np.mean(np.argmax(q, axis=1) == 9) > 0.9


def test_dql_with_this_projects_settings_learns_the_probe():
    """Minibatch-mean gradient, each distinct frame fused once, moves to fused frames masked: still +pi/4 first."""
    data = probe_data()
    config = dql.Config(hidden=32, batch_size=64, iterations=400, num_chunks=2, eval_steps=4,
                        batch_gradient="mean", fusion="new_frames", revisits="masked")
    hparams = dql.HParams(lr=0.1, lr_decay_every=300.0, temperature=5.0)   # at temperature 1 it never explores
    trainer = dql.make_train(config)
    state, _ = jax.jit(trainer.train)(jax.random.key(0), hparams, data)
    curves = jax.jit(trainer.evaluate)(state, hparams, data)
    random = germs_baselines.random_curves(jax.random.key(1), data.test, config.env, 4)
    assert float(curves["accuracy"][3]) > float(random["accuracy"][3]) + 0.3, (curves, random)
    np.testing.assert_allclose(np.asarray(curves["distinct_frames"]), np.arange(1, 6))   # never a fused frame
    assert np.mean(np.argmax(trainer_q(trainer, state, config, data), axis=1) == 9) > 0.9


def trainer_q(trainer, state, config, data):
    beliefs = np.exp(np.asarray(data.test.log_beliefs[:, 0]))
    return np.asarray(dql.QNetwork(config.hidden).apply(state.params, beliefs))


def test_sequential_baseline_against_python():
    tracks = probe_tracks(num_tracks=4)
    tracks.lengths[1] = 3          # a short track: its belief stays after its last frame
    accuracy = np.asarray(germs_baselines.sequential_accuracy(germs.make_env_params(tracks), 6))
    expected = np.zeros(7)
    for k in range(4):
        for step in range(7):
            seen = tracks.beliefs[k, :min(step, tracks.lengths[k] - 1) + 1]
            expected[step] += np.argmax(np.log(seen).sum(0)) == tracks.labels[k]
    np.testing.assert_allclose(accuracy, expected / 4)
