"""The germs_train bench entry: ratio of two measured rates, no ratio target, the budget on the whole sweep."""

import json

import pytest

from experiments.bench import germs as bench


def test_entry_ratio_target_and_budget(tmp_path):
    measured = {"sweep_seconds": 80.0, "sweep_cpu_seconds": 150.0, "sweep_compile_seconds": 5.0,
                "sweep_total_seconds": 130.0, "sweep_total_cpu_seconds": 240.0, "sweep_chunk_seconds": [20.0] * 7,
                "reference_seconds": 120.0, "reference_cpu_seconds": 125.0, "reference_compile_seconds": 4.0,
                "reference_seed_seconds": [6.0, 6.0, 6.0], "devices": 2, "iterations": 588, "hidden": 64,
                "batch_size": 128, "source": "test"}
    slow_pool = {"processes": 2, "seconds_per_seed": 7.0, "cpu_seconds_per_seed": 6.5, "round_seconds": [14.0]}
    entry = bench.record(measured, slow_pool, quick=False, results_dir=tmp_path)
    assert entry["ours"] == pytest.approx(20 / 80) and entry["reference"] == pytest.approx(20 / 120)
    assert entry["ratio"] == pytest.approx(120 / 80)        # ours / reference, as results.md defines it
    assert entry["reference_processes"] == 1 and entry["ratio_cpu_time"] == pytest.approx(125 / 150)
    fast_pool = {**slow_pool, "seconds_per_seed": 4.0, "cpu_seconds_per_seed": 7.5}
    fair = bench.record(measured, fast_pool, quick=False, results_dir=tmp_path)
    assert fair["reference"] == pytest.approx(1 / 4.0) and fair["reference_processes"] == 2
    assert fair["ratio"] == pytest.approx(80 / 80) and fair["ratio_cpu_time"] == pytest.approx(20 * 7.5 / 150)
    assert entry["target"] is None                           # the target is a time budget, not a ratio
    assert entry["within_budget"] is False                   # 130 s all told > 120 s, though 80 s after compiling
    written = json.loads((tmp_path / "bench.json").read_text())["entries"]
    assert [e["name"] for e in written] == ["germs_train"] and written[0]["sweep_total_seconds"] == 130.0
