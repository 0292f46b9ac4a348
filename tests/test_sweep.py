import gc
import json
import os
import subprocess
import sys
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from aodjax import checkpoints, sweep
from experiments.cli import parse_slice
from toy_trainer import make_toy_trainer, toy_data

SETTINGS = [{"lr": jnp.float32(0.05), "scale": jnp.float32(1.0)},
            {"lr": jnp.float32(0.2), "scale": jnp.float32(1.0)}]


def single_run(trainer, setting, seed, base_seed=0):
    key = jax.random.fold_in(jax.random.key(base_seed), seed)
    return trainer.train(key, setting, toy_data())


def test_vmapped_sweep_equals_single_runs():
    trainer = make_toy_trainer()
    result = sweep.run_sweep(trainer, toy_data(), SETTINGS, seeds=[0, 1, 2])
    assert len(result.runs) == 6
    for r, run in enumerate(result.runs):
        state, metrics = single_run(trainer, SETTINGS[run.setting], run.seed)
        np.testing.assert_allclose(result.state["w"][r], state["w"], rtol=1e-5, atol=1e-6)
        np.testing.assert_allclose(result.metrics["loss"][r], metrics["loss"], rtol=1e-5, atol=1e-6)
    # Different seeds start from different parameters and end apart.
    assert not np.allclose(result.state["w"][0], result.state["w"][1])


def _trainers_with_data():
    from aodjax.agents import dql, dqn, history
    from test_dqn import TRACE_CONFIG, trace_data
    from test_germs_dql import probe_data
    from test_history import SMALL, small_data
    return [(dqn.make_train(TRACE_CONFIG), dqn.hparams_for("TAM"), trace_data()),
            (history.make_train(history.Config(method="Ours3", **SMALL)), history.HParams(), small_data()),
            (dql.make_train(dql.Config(hidden=32)), dql.HParams(), probe_data())]


def test_the_lightly_optimised_init_draws_the_same_bits():
    # INIT_COMPILER_OPTIONS may change how fast init compiles, never a parameter: every agent's vmapped init
    # equals the default compilation's, bit for bit.
    for trainer, hparams, data in _trainers_with_data():
        keys = jax.random.split(jax.random.key(3), 2)
        batched = jax.tree.map(lambda x: jnp.stack([jnp.asarray(x)] * 2), hparams)
        per_run = jax.sharding.SingleDeviceSharding(jax.devices()[0])
        light = sweep.compiled_init(trainer, per_run)(keys, batched, data)
        default = jax.jit(jax.vmap(trainer.init, in_axes=(0, 0, None)))(keys, batched, data)
        leaves = [jax.tree.leaves(checkpoints.to_storable(state)) for state in (light, default)]
        assert len(leaves[0]) == len(leaves[1]) > 2
        for a, b in zip(*leaves):
            np.testing.assert_array_equal(np.asarray(a), np.asarray(b))


def test_one_device_and_two_devices_agree():
    assert jax.device_count() >= 2, "tests run with JAX_NUM_CPU_DEVICES=2 (conftest)"
    trainer = make_toy_trainer()
    one = sweep.run_sweep(trainer, toy_data(), SETTINGS, seeds=[0, 1, 2], devices=jax.devices()[:1])
    two = sweep.run_sweep(trainer, toy_data(), SETTINGS, seeds=[0, 1, 2], devices=jax.devices()[:2])
    np.testing.assert_allclose(one.state["w"], two.state["w"], rtol=1e-6, atol=1e-7)
    np.testing.assert_allclose(one.evaluations["error"], two.evaluations["error"], rtol=1e-6, atol=1e-7)


def test_seed_slices_cover_the_seeds_and_reproduce_the_full_sweep():
    assert sweep.seeds_of_slice(10, None) == list(range(10))
    slices = [sweep.seeds_of_slice(10, (i, 3)) for i in range(3)]
    assert sum(slices, []) == list(range(10))
    trainer = make_toy_trainer()
    full = sweep.run_sweep(trainer, toy_data(), SETTINGS[:1], seeds=list(range(4)))
    part = sweep.run_sweep(trainer, toy_data(), SETTINGS[:1], seeds=sweep.seeds_of_slice(4, (1, 2)))
    np.testing.assert_allclose(part.state["w"], full.state["w"][2:], rtol=1e-6)
    with pytest.raises(ValueError, match="--slice"):
        parse_slice("3/3")


def test_periodic_evaluation():
    trainer = make_toy_trainer(num_chunks=4)
    result = sweep.run_sweep(trainer, toy_data(), SETTINGS[:1], seeds=[0], evaluate_every=2)
    assert result.evaluation_chunks == [2, 4]
    assert result.evaluations["error"].shape == (1, 2)
    assert result.evaluations["error"][0, 1] < result.evaluations["error"][0, 0]


def test_final_tests_evaluate_the_final_state_on_other_data(tmp_path):
    trainer = make_toy_trainer()
    x = jax.random.normal(jax.random.key(7), (64, 3))
    other = {"x": x, "y": x @ jnp.array([0.5, 1.0, -1.0])}
    result = sweep.run_sweep(trainer, toy_data(), SETTINGS, seeds=[0, 1, 2], checkpoint_dir=tmp_path,
                             test_sets={"other": other, "same": toy_data()})
    assert result.final_tests["other"]["error"].shape == (6,)
    for r, run in enumerate(result.runs):
        state = jax.tree.map(lambda leaf: leaf[r], result.state)
        expected = trainer.evaluate(state, SETTINGS[run.setting], other)["error"]
        np.testing.assert_allclose(result.final_tests["other"]["error"][r], expected, rtol=1e-5)
    np.testing.assert_array_equal(result.final_tests["same"]["error"], result.evaluations["error"][:, -1])
    # A finished run resumed from its checkpoint tests its final state on them again.
    resumed = sweep.run_sweep(trainer, toy_data(), SETTINGS, seeds=[0, 1, 2], checkpoint_dir=tmp_path,
                              resume=True, test_sets={"other": other})
    np.testing.assert_array_equal(resumed.final_tests["other"]["error"], result.final_tests["other"]["error"])


def test_nan_loss_names_seed_and_step():
    trainer = make_toy_trainer()
    bad = [{"lr": jnp.float32(0.05), "scale": jnp.float32(np.nan)}]
    with pytest.raises(sweep.TrainingDiverged, match=r"seed 0.*chunk 0, step 0"):
        sweep.run_sweep(trainer, toy_data(), bad, seeds=[0])


RESUMABLE_SCRIPT = """
import json, os, signal, sys
sys.path.insert(0, {tests!r})
import jax, numpy as np, jax.numpy as jnp
from aodjax import sweep
from experiments.cli import parse_slice
from toy_trainer import make_toy_trainer, toy_data
kill_after = int(sys.argv[1])
def on_chunk(done, total):
    if done == kill_after:
        os.kill(os.getpid(), signal.SIGKILL)
settings = [{{"lr": jnp.float32(0.05), "scale": jnp.float32(1.0)}}]
result = sweep.run_sweep(make_toy_trainer(num_chunks=6), toy_data(), settings, seeds=[0, 1, 2],
                         checkpoint_dir=sys.argv[2], resume=True, evaluate_every=2, on_chunk=on_chunk)
json.dump({{"w": np.asarray(result.state["w"]).tolist(), "loss": np.asarray(result.metrics["loss"]).tolist(),
           "error": np.asarray(result.evaluations["error"]).tolist()}}, open(sys.argv[3], "w"))
"""


def test_sigkill_then_resume_matches_an_uninterrupted_run(tmp_path):
    script = tmp_path / "resumable.py"
    script.write_text(RESUMABLE_SCRIPT.format(tests=str(Path(__file__).parent)))
    env = {**os.environ, "JAX_PLATFORMS": "cpu", "JAX_NUM_CPU_DEVICES": "2"}
    run = lambda kill, ckpt, out: subprocess.run(  # noqa: E731
        [sys.executable, str(script), str(kill), str(tmp_path / ckpt), str(tmp_path / out)],
        env=env, capture_output=True, text=True, timeout=300)
    killed = run(3, "ckpt", "never.json")
    assert killed.returncode == -9, killed.stderr
    assert not (tmp_path / "never.json").exists()
    resumed = run(-1, "ckpt", "resumed.json")
    assert resumed.returncode == 0, resumed.stderr
    clean = run(-1, "ckpt_clean", "clean.json")
    assert clean.returncode == 0, clean.stderr
    a = json.loads((tmp_path / "resumed.json").read_text())
    b = json.loads((tmp_path / "clean.json").read_text())
    for name in ("w", "loss", "error"):
        np.testing.assert_array_equal(np.asarray(a[name]), np.asarray(b[name]))


def test_a_fresh_run_replaces_stale_checkpoints(tmp_path):
    trainer = make_toy_trainer(num_chunks=2)
    first = sweep.run_sweep(trainer, toy_data(), SETTINGS[:1], seeds=[0], checkpoint_dir=tmp_path / "ckpt")
    other = [{"lr": jnp.float32(0.2), "scale": jnp.float32(1.0)}]
    again = sweep.run_sweep(trainer, toy_data(), other, seeds=[0], checkpoint_dir=tmp_path / "ckpt")
    single, _ = single_run(trainer, other[0], 0)
    np.testing.assert_allclose(again.state["w"][0], single["w"], rtol=1e-5)
    assert not np.allclose(first.state["w"], again.state["w"])


# orbax leaves the failed restore's read coroutines unawaited; they are collected (and warn) inside this test
@pytest.mark.filterwarnings("ignore::pytest.PytestUnraisableExceptionWarning")
@pytest.mark.parametrize("change", ["shape", "structure"])
def test_resuming_from_a_checkpoint_of_another_state_is_a_one_line_error(tmp_path, change):
    sweep.run_sweep(make_toy_trainer(num_chunks=2), toy_data(), SETTINGS[:1], seeds=[0],
                    checkpoint_dir=tmp_path / "ckpt")
    if change == "shape":   # another config: a wider regression
        x = jax.random.normal(jax.random.key(1), (64, 4))
        trainer, data = make_toy_trainer(num_chunks=4), {"x": x, "y": x @ jnp.ones(4)}
    else:                   # another code version: the state gained a leaf
        toy = make_toy_trainer(num_chunks=4)
        grown = lambda state: {**state, "extra": jnp.zeros(2)}  # noqa: E731
        trainer = toy._replace(init=lambda k, h, d: grown(toy.init(k, h, d)),
                               chunk=lambda s, h, d: (lambda out: (grown(out[0]), out[1]))(
                                   toy.chunk({"w": s["w"], "key": s["key"]}, h, d)))
        data = toy_data()
    with pytest.raises(sweep.CheckpointMismatch) as error:
        sweep.run_sweep(trainer, data, SETTINGS[:1], seeds=[0], checkpoint_dir=tmp_path / "ckpt", resume=True)
    message = str(error.value)
    del error
    gc.collect()
    assert len(message.splitlines()) == 1
    assert str(tmp_path / "ckpt") in message and "rerun without --resume" in message


def _interrupted_after(chunks: int):
    def on_chunk(done, total):
        if done == chunks:
            raise KeyboardInterrupt
    return on_chunk


def test_a_checkpoint_resumes_on_another_device_count(tmp_path):
    """Three runs: padded to four on two devices, not padded on one; the checkpoint holds the three."""
    trainer, seeds = make_toy_trainer(), [0, 1, 2]
    with pytest.raises(KeyboardInterrupt):
        sweep.run_sweep(trainer, toy_data(), SETTINGS[:1], seeds, checkpoint_dir=tmp_path / "ckpt",
                        on_chunk=_interrupted_after(2))
    one_device = jax.devices()[:1]
    resumed = sweep.run_sweep(trainer, toy_data(), SETTINGS[:1], seeds, checkpoint_dir=tmp_path / "ckpt",
                              resume=True, devices=one_device)
    clean = sweep.run_sweep(trainer, toy_data(), SETTINGS[:1], seeds, devices=one_device)
    np.testing.assert_allclose(resumed.state["w"], clean.state["w"], rtol=1e-5)
    np.testing.assert_allclose(resumed.metrics["loss"], clean.metrics["loss"], rtol=1e-5)


def test_resuming_a_finished_run_tests_it_again_under_the_new_test(tmp_path):
    """`aodjax eval` with another test setting: the final state is tested again, never the stored numbers
    relabelled; evaluations taken during training cannot be redone, so then it refuses."""
    trainer = make_toy_trainer()
    first = sweep.run_sweep(trainer, toy_data(), SETTINGS[:1], [0, 1], checkpoint_dir=tmp_path / "ckpt")
    doubled = trainer._replace(evaluate=lambda s, h, d: {"error": 2 * trainer.evaluate(s, h, d)["error"]})
    again = sweep.run_sweep(doubled, toy_data(), SETTINGS[:1], [0, 1], checkpoint_dir=tmp_path / "ckpt", resume=True)
    np.testing.assert_allclose(again.evaluations["error"], 2 * first.evaluations["error"], rtol=1e-6)
    same = sweep.run_sweep(trainer, toy_data(), SETTINGS[:1], [0, 1], checkpoint_dir=tmp_path / "ckpt", resume=True)
    np.testing.assert_array_equal(same.evaluations["error"], first.evaluations["error"])

    sweep.run_sweep(trainer, toy_data(), SETTINGS[:1], [0, 1], checkpoint_dir=tmp_path / "curve", evaluate_every=2)
    with pytest.raises(sweep.CheckpointMismatch, match="evaluations during training cannot be redone"):
        sweep.run_sweep(doubled, toy_data(), SETTINGS[:1], [0, 1], checkpoint_dir=tmp_path / "curve",
                        resume=True, evaluate_every=2)
    curve = sweep.run_sweep(trainer, toy_data(), SETTINGS[:1], [0, 1], checkpoint_dir=tmp_path / "curve",
                            resume=True, evaluate_every=2)
    assert curve.evaluations["error"].shape == (2, 2)


def test_evaluate_sweep_of_the_stored_state_equals_the_sweeps_final_evaluation():
    # evaluate_sweep rebuilds the state from its stored leaves (typed keys from their raw data) without running
    # init: an evaluate that also draws from the state's key gives the sweep's own final evaluation, bit for bit.
    base = make_toy_trainer()
    draws = lambda state, hparams, data: {**base.evaluate(state, hparams, data),  # noqa: E731
                                          "draw": jax.random.uniform(state["key"])}
    trainer = base._replace(evaluate=draws)
    result = sweep.run_sweep(trainer, toy_data(), SETTINGS, seeds=[0, 1, 2])
    again = sweep.evaluate_sweep(trainer, toy_data(), SETTINGS, [0, 1, 2], sweep.storable_leaves(result.state))
    for name in ("error", "draw"):
        np.testing.assert_array_equal(np.asarray(again[name])[:, 0], np.asarray(result.evaluations[name])[:, -1])
    with pytest.raises(ValueError, match="a stored state of 1 arrays"):
        sweep.evaluate_sweep(trainer, toy_data(), SETTINGS, [0, 1, 2], sweep.storable_leaves(result.state)[:1])
