"""bench/scale's pieces: the steepest fall between sizes and the caches it crosses, peak memory per stage,
and the report's notes below the bench table."""

import mmap

import numpy as np

from experiments.bench import scale
from experiments.report import bench_table


def sizes(rates_mb):
    return [{"views": v, "stages": {"env_step": {"per_s": r, "tables_mb": mb, "peak_mb": 10.0 * mb}},
             "graph_resident": {"rss_mb": 1.0}} for v, (r, mb) in rates_mb]


def test_steepest_fall_names_the_step_and_the_caches_its_tables_outgrow():
    data = sizes([(5_000, (100.0, 2.0)), (20_000, (90.0, 8.0)), (100_000, (30.0, 40.0)), (1_000_000, (25.0, 400.0))])
    fall = scale.steepest_fall(data, "env_step", {"L1": 64, "L2": 1024, "L3": 32 * 1024})
    assert (fall["from_views"], fall["to_views"]) == (20_000, 100_000)
    assert np.isclose(fall["rate_falls_by"], 3.0) and fall["caches_outgrown"] == ["L3"]
    assert scale.steepest_fall(data[:2], "env_step", {"L3": 32 * 1024})["caches_outgrown"] == []


def test_peak_memory_restarts_at_the_current_size():
    scale.reset_peak_memory()
    before = scale.memory_mb()
    block = mmap.mmap(-1, 64 * 2 ** 20)          # fresh pages: a freed heap block could be reused unseen
    block.write(b"\1" * len(block))             # 64 MB touched
    grown = scale.memory_mb()
    block.close()
    scale.reset_peak_memory()
    after = scale.memory_mb()
    assert grown["peak_mb"] >= before["rss_mb"] + 60 and after["peak_mb"] < grown["peak_mb"] - 30


def test_report_notes_the_scale_plot_and_train_all_stages():
    entry = {"name": "scale", "sizes": sizes([(5_000, (100.0, 2.0)), (20_000, (50.0, 40.0))]),
             "caches_kb": {"L3": 32 * 1024}, "plot": "bench_scale.png",
             "steepest_fall": {"env_step": scale.steepest_fall(sizes([(5_000, (100.0, 2.0)), (20_000, (50.0, 40.0))]),
                                                               "env_step", {"L3": 32 * 1024})}}
    stages = {"name": "train_all", "total_seconds": 1500.0, "budget_seconds": 1800.0, "within_budget": True,
              "stages": [{"stage": "render", "seconds": 100.0},
                         {"stage": "precompute", "seconds": 300.0, "parts_seconds": {"integrity check": 12.34}},
                         {"stage": "report", "seconds": 1.0}]}
    table = bench_table({"entries": [entry, stages]})
    assert "![steps/s and peak memory against views](bench_scale.png)" in table
    assert "| 20,000 | 50 | 400 |" in table
    assert "2.00x, from 5,000 to 20,000 views" in table and "outgrow the L3 cache" in table
    assert "budget 1800 s: 1500.0 s (met)" in table and "render 100 s; precompute 300 s, of which integrity check 12.3 s; report 1 s." in table


def test_plot_draws_every_stage(tmp_path):
    data = [{"views": v, "graph_resident": {"rss_mb": 100.0},
             "stages": {s: {"per_s": 1e5 / (i + 1), "peak_mb": 200.0 * (i + 1), "tables_mb": 1.0}
                        for s in ("env_step", "gmes", "tam_step")}} for i, v in enumerate((5_000, 20_000))]
    path = scale.plot({"devices": 2, "sizes": data}, tmp_path / "scale.png")
    assert path.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_a_size_is_predicted_from_the_two_before_it_and_skipped_in_the_report():
    data = sizes([(5_000, (100.0, 2.0)), (20_000, (90.0, 8.0))])          # peaks 20 and 80 MB
    assert np.isclose(scale.predicted_peak_mb(data, 100_000), 80.0 + 60.0 / 15_000 * 80_000)
    assert 0 < scale.available_mb()
    entry = {"name": "scale", "sizes": data, "caches_kb": {"L3": 32 * 1024}, "plot": "bench_scale.png",
             "skipped": [{"views": 1_000_000, "predicted_peak_mb": 78_000, "available_mb": 19_000}],
             "steepest_fall": {"env_step": scale.steepest_fall(data, "env_step", {"L3": 32 * 1024})}}
    assert "| 1,000,000 | skipped: a predicted peak of 78,000 MB exceeds the 19,000 MB available |" in \
        bench_table({"entries": [entry]})


def test_scans_graph_is_disconnected_scans_of_the_given_size():
    from aodjax.synthetic_graphs import scans_graph
    from aodjax.gmes import component_bit_index
    graph = scans_graph(3 * 20 * 12, positions_per_scan=20)
    assert graph.num_views == 3 * 20 * 12 and len(graph.scan_names) == 3
    before, move = np.nonzero(graph.next >= 0)
    assert (graph.scan_of_view[before] == graph.scan_of_view[graph.next[before, move]]).all()
    assert np.array_equal(np.bincount(graph.scan_of_view), [240, 240, 240])
    assert component_bit_index(graph.next)[1] <= 240          # the largest component is at most a scan


def test_report_calls_a_rate_that_holds_no_bend():
    flat = sizes([(5_000, (100.0, 2.0)), (20_000, (97.0, 8.0))])
    entry = {"name": "scale", "sizes": flat, "caches_kb": {"L3": 32 * 1024}, "plot": "bench_scale.png",
             "steepest_fall": {"env_step": scale.steepest_fall(flat, "env_step", {"L3": 32 * 1024})}}
    table = bench_table({"entries": [entry]})
    assert "- env_step: no bend: from one size to the next its rate falls by at most 1.03x" in table
    assert "outgrow" not in table
