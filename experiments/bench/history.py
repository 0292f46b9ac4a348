"""Benchmark `history_train`: training episodes per second of the history AOD agent (Ours3).

Ours: `jit(vmap(Trainer.chunk))` over 1 and over 8 seeds. Reference, measured in the same run, in turn
with ours in every round (experiments.bench.timing): the same policy and chunk, jitted for one seed,
called once per seed in a Python loop (how seeds are run without vmap). Both on the synthetic bundle's
pooled maps when it exists, else on a random graph of the same feature shape. Also Table I's updates
(3 splits x 4 learned methods x 5 seeds) timed at the measured Ours3 8-seed rate: not Table I's training
time, since each method trains at its own rate (RM has no LSTM, Ours2 encodes its fictional views again
in the gradient pass) and compilation and test episodes come on top; the issue's budget (20 minutes on
2 cores) is beside it.
"""

from __future__ import annotations

import tomllib
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np

from aodjax.agents import history
from aodjax.envs import aod
from aodjax.graph import ViewGraph
from aodjax.results import record_bench
from experiments.bench.timing import median_times

BUNDLE = Path("data/bundles/synthetic-avd")
TABLE1_CONFIG = Path("experiments/configs/history_table1.toml")     # the agent, map size and updates of Table I


def table1_settings() -> tuple[dict, tuple[int, int], int]:
    """([agent] of Table I's config, its pooled map size, its number of updates per run)."""
    cfg = tomllib.loads(TABLE1_CONFIG.read_text())
    agent = {k: tuple(v) if isinstance(v, list) else v for k, v in cfg["agent"].items()}
    return agent, tuple(cfg["data"]["pooled_size"]), agent["num_chunks"] * agent["updates_per_chunk"]


def bench_data(pooled: tuple[int, int], views: int = 600):
    if (BUNDLE / "meta.json").is_file():
        from aodjax.bundle import load_avd_bundle
        bundle = load_avd_bundle(BUNDLE)
        graph, scores, maps = bundle.graph, bundle.scores, bundle.spatial
        scans = list(graph.scan_names[:11])
    else:
        rng = np.random.default_rng(0)
        next_view = rng.integers(0, views, (views, 6)).astype(np.int32)
        next_view[rng.random((views, 6)) < 0.3] = -1
        visible = rng.random((views, 8)) < 0.5
        visible[:, 0] = False
        boxes = np.tile(np.asarray([100, 50, 200, 150], np.float32), (views, 8, 1))
        graph = ViewGraph(next_view, boxes, visible, np.where(visible, 2, 0).astype(np.int8), (384, 216),
                          np.zeros(views, np.int32), ("Home_001_1",), tuple(f"{i}.jpg" for i in range(views)),
                          tuple(f"i{k}" for k in range(8)), np.zeros((views, 3), np.float32),
                          np.zeros((views, 3), np.float32), np.arange(views, dtype=np.int32))
        scores = np.where(visible, rng.random(visible.shape), 0).astype(np.float32)
        maps = rng.standard_normal((views, 14, 14, 128)).astype(np.float16)
        scans = ["Home_001_1"]
    tasks = history.aod_tasks(graph, scores, scans)
    env = aod.make_env_params(graph, scores, tasks=tasks)
    return history.make_data(env, history.pool_feature_maps(maps, pooled), (tasks[0][:8], tasks[1][:8]))


def main(quick: bool = False) -> dict:
    updates = 2 if quick else 10
    repeats = 3 if quick else 7
    agent, pooled, table1_updates = table1_settings()
    config = history.Config(**{**agent, "method": "Ours3", "updates_per_chunk": updates})
    trainer = history.make_train(config)
    data = bench_data(pooled)
    hparams = history.HParams()
    episodes_per_chunk = updates * config.batch_episodes

    def vmapped(seeds: int):
        keys = jax.random.split(jax.random.key(0), seeds)
        batched = jax.tree.map(lambda x: jnp.full((seeds,), x), hparams)
        state = jax.jit(jax.vmap(trainer.init, (0, 0, None)))(keys, batched, data)
        chunk = jax.jit(jax.vmap(trainer.chunk, (0, 0, None)))
        return lambda: jax.block_until_ready(chunk(state, batched, data))

    # Reference: one seed at a time, the same jitted chunk, a Python loop over the 8 seeds.
    chunk = jax.jit(trainer.chunk)
    states = [trainer.init(k, hparams, data) for k in jax.random.split(jax.random.key(0), 8)]
    seconds_1, seconds_8, loop_seconds = median_times(
        (vmapped(1), vmapped(8), lambda: jax.block_until_ready([chunk(s, hparams, data) for s in states])),
        repeats)
    rate_1, rate_8 = episodes_per_chunk / seconds_1, 8 * episodes_per_chunk / seconds_8
    loop_rate = 8 * episodes_per_chunk / loop_seconds

    table1_at_ours3_rate_s = 3 * 4 * 5 * table1_updates * config.batch_episodes / rate_8
    entry = record_bench("history_train", rate_8, loop_rate, "episodes/s",
                         "the same jitted single-seed training chunk called once per seed in a Python loop "
                         "(8 seeds, same run)", None, seeds_1=rate_1, seeds_8=rate_8,
                         table1_updates_at_ours3_rate_s=table1_at_ours3_rate_s, table1_budget_s=1200.0,
                         data="synthetic-avd bundle" if (BUNDLE / "meta.json").is_file() else "random graph")
    print(f"history_train: 1 seed {rate_1:.0f} episodes/s, 8 seeds vmapped {rate_8:.0f} episodes/s, "
          f"8 seeds in a Python loop {loop_rate:.0f} episodes/s (ratio {entry['ratio']:.2f}); "
          f"Table I's updates at Ours3's rate {table1_at_ours3_rate_s:.0f} s (budget 1200 s)")
    return entry


if __name__ == "__main__":
    import sys
    main(quick="--quick" in sys.argv)
