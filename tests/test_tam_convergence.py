"""Table 3 at k x the learning steps: the content-keyed evaluation cache (a shorter run is a prefix of a
longer one) and the paired differences TAM - baseline in the results and the report."""

import types

import numpy as np
import pytest

from aodjax.agents import dqn
from aodjax.config import ConfigError, RunSettings, load_config
from aodjax.results import row
from experiments.context import RunContext
from experiments.tam.report import paired_difference_lines
from experiments.tam.cache import cached_sweep
from experiments.tam.runners import paired_difference_rows
from experiments.tam.settings import DataSettings, read_settings
from test_dqn import probe

CONFIG = dict(memory_size=60, batch_size=8, random_steps=10, learning_starts=20, target_sync=20, hidden=8,
              chunk_steps=30, num_test_groups=1, budgets=(5, 10))


def sweep(tmp_path, num_chunks, evaluate_every):
    data, _, _ = probe("chain")
    settings = [dqn.hparams_for(m) for m in ("DQN", "TAM")]
    bundle = types.SimpleNamespace(meta={"files": {"graph.npz": {"sha256": "abc"}}})
    run = RunContext(RunSettings(seeds=2), tmp_path, "probe")
    return cached_sweep(run, dqn.Config(num_chunks=num_chunks, **CONFIG), data, settings, "probe", evaluate_every,
                        DataSettings(), bundle)


def test_a_shorter_run_reads_the_cached_prefix_of_a_longer_one(tmp_path):
    long = sweep(tmp_path / "a", 4, 2)
    short = sweep(tmp_path / "a", 2, 2)
    fresh = sweep(tmp_path / "b", 2, 2)         # another cache: trained now
    assert not long.reused and short.reused and not fresh.reused
    assert long.chunks == [2, 4] and short.chunks == fresh.chunks == [2]
    for name in ("SR", "AS", "optimal_AS"):
        np.testing.assert_array_equal(short.evaluations[name], long.evaluations[name][:, :1])
        np.testing.assert_array_equal(short.evaluations[name], fresh.evaluations[name])
    assert [(r.setting, r.seed) for r in short.runs] == [(0, 0), (0, 1), (1, 0), (1, 1)]
    # the reused run trained nothing now; the training it reads is named with its own length and time
    assert short.seconds == 0.0 and short.cached_training == {"chunks": 4, "seconds": long.seconds}
    assert long.cached_training is None and long.seconds > 0
    again = sweep(tmp_path / "b", 3, 1)         # chunks 1 and 3 are not cached: trained, merged into the cache
    assert not again.reused and sweep(tmp_path / "b", 4, 2).reused is False
    assert sweep(tmp_path / "b", 3, 1).reused


def test_paired_difference_rows_and_their_report_table():
    rows = [row("TAM", "SR", [0.5, 0.4, 0.6], scan="average", budget=100),
            row("DQN", "SR", [0.4, 0.4, 0.3], scan="average", budget=100),
            row("TAM", "SR", [0.5, 0.5, 0.5], scan="average", budget=100, step=930),
            row("DQN", "SR", [0.5, 0.4, 0.3], scan="average", budget=100, step=930),
            row("TAM", "SR", [1.0, 1.0, 1.0], scan="average", budget=25)]      # another budget: not paired
    paired = paired_difference_rows(rows, "TAM", ["DQN"], 100)
    assert [p.get("step") for p in paired] == [None, 930]
    final = paired[0]
    assert final["baseline"] == "DQN" and final["metric"] == "SR_difference" and final["n"] == 3
    assert final["per_seed"] == pytest.approx([0.1, 0.0, 0.3])
    assert final["mean"] == pytest.approx(0.4 / 3)
    assert paired[1]["per_seed"] == pytest.approx([0.0, 0.1, 0.2])
    doc = {"paired_differences": paired, "dataset": {"scans_test": []}, "budget": 100}
    line = paired_difference_lines(doc)[-1]
    assert line.startswith("| DQN | +0.133 ± ") and line.endswith("| 3 |")


def test_the_caption_names_a_reused_training_by_its_length_and_time():
    from experiments.tam.report import _training_words
    assert _training_words({"train_seconds": 12.4}) == "trained in 12 s"
    words = _training_words({"train_seconds": 0.0, "learning_steps": 4650,
                             "cached_training": {"chunks": 160, "seconds": 3531.4}})
    assert "run to 160 chunks (3531 s)" in words and "first 4,650 learning steps" in words
    words = _training_words({"train_seconds": 0.0, "learning_steps": 4650,
                             "cached_training": {"chunks": 10, "seconds": 80.2, "tested_now": True}})
    assert words.startswith("its trained state after 10 chunks read from the cache") and "(80 s until then)" in words


def test_a_config_that_only_tests_otherwise_tests_the_cached_trained_state(tmp_path):
    """The same sweep under another test policy: its final state is read from the cache and tested, and the
    evaluations equal those of training it anew under that policy (9 runs: padded on 2 devices)."""
    data, _, _ = probe("chain")
    settings = [dqn.hparams_for(m) for m in ("DQN", "DDQN", "TAM")]
    bundle = types.SimpleNamespace(meta={"files": {"graph.npz": {"sha256": "abc"}}})

    def run(folder, test_policy, num_chunks=2):
        context = RunContext(RunSettings(seeds=3), tmp_path / folder, "probe")
        config = dqn.Config(num_chunks=num_chunks, **{**CONFIG, "test_policy": test_policy})
        return cached_sweep(context, config, data, settings, "probe", None, DataSettings(), bundle)

    trained = run("a", "argmax_no_undo")
    retested = run("a", "argmax")
    fresh = run("b", "argmax")
    assert not trained.reused and retested.reused and not fresh.reused
    assert retested.seconds == 0.0
    assert retested.cached_training == {"chunks": 2, "seconds": trained.seconds, "tested_now": True}
    for name in ("SR", "AS", "SPL", "optimal_AS"):
        np.testing.assert_array_equal(retested.evaluations[name], fresh.evaluations[name])
    assert not run("a", "argmax", num_chunks=3).reused          # another length: trained


def test_a_longer_run_keeps_its_state_after_keep_states_chunks(tmp_path):
    """The 16x run keeps its state after 10 chunks for Table 3 under plain argmax: here a 3-chunk run keeps
    the state after 2, and a 2-chunk config under another test policy tests it instead of training, with
    the evaluations of training 2 chunks anew under that policy."""
    data, _, _ = probe("chain")
    settings = [dqn.hparams_for(m) for m in ("DQN", "TAM")]
    bundle = types.SimpleNamespace(meta={"files": {"graph.npz": {"sha256": "abc"}}})

    def run(folder, test_policy, num_chunks, keep_states=()):
        context = RunContext(RunSettings(seeds=2), tmp_path / folder, "probe")
        config = dqn.Config(num_chunks=num_chunks, **{**CONFIG, "test_policy": test_policy})
        return cached_sweep(context, config, data, settings, "probe", None, DataSettings(), bundle, keep_states)

    longer = run("a", "argmax_no_undo", 3, keep_states=(2,))
    retested = run("a", "argmax", 2)
    fresh = run("b", "argmax", 2)
    assert not longer.reused and retested.reused and not fresh.reused
    assert 0.0 < retested.cached_training["seconds"] <= longer.seconds
    assert retested.cached_training["chunks"] == 2
    for name in ("SR", "AS", "SPL", "optimal_AS"):
        np.testing.assert_array_equal(retested.evaluations[name], fresh.evaluations[name])


def test_keep_states_beyond_the_run_is_a_config_error():
    cfg = load_config("experiments/studies/tam_table3_16x.toml")
    cfg["sweep"]["keep_states"] = [161]
    with pytest.raises(ConfigError, match="keep_states 161 is beyond \\[agent\\] num_chunks = 160"):
        read_settings(cfg)
