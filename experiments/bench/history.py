"""Benchmark `history_train`: training episodes per second of the history AOD agent (Ours3).

Ours: `jit(vmap(Trainer.chunk))` over 1 and over 8 seeds. Reference, measured in the same run, in turn
with ours in every round (experiments.bench.timing): the same policy and chunk, jitted for one seed,
called once per seed in a Python loop (how seeds are run without vmap), both in this process and in one
process per core at once, each on its share of the seeds (experiments.bench.parallel); the faster is the
entry's reference. Ratios per wall second and per CPU second (process CPU time, every process summed). Both on the synthetic bundle's
pooled maps when it exists, else on a random graph of the same feature shape. Also Table I's updates
(3 splits x 4 learned methods x 5 seeds) timed at the measured Ours3 8-seed rate: not Table I's training
time, since each method trains at its own rate (RM has no LSTM, Ours2 encodes its fictional views again
in the gradient pass) and compilation and test episodes come on top; the budget (20 minutes on
2 cores) is beside it.
"""

from __future__ import annotations

import statistics
import tomllib
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np

from aodjax.defaults import AVD_BUNDLE
from aodjax.agents import history, history_data
from aodjax.envs import aod
from aodjax.graph import ViewGraph
from aodjax.results import record_bench
from aodjax.placement import place_runs
from aodjax.sweep import compiled_init
from experiments.bench.parallel import ReferencePool, cores, serve
from experiments.bench.timing import median_times

BUNDLE = AVD_BUNDLE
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
    tasks = history_data.aod_tasks(graph, scores, scans)
    env = aod.make_env_params(graph, scores, tasks=tasks)
    return history_data.make_data(env, history_data.pool_feature_maps(maps, pooled), (tasks[0][:8], tasks[1][:8]))


def setup(quick: bool):
    """(config, trainer, data, hparams) of the benchmark: Ours3 with Table I's agent settings."""
    agent, pooled, _ = table1_settings()
    config = history.Config(**{**agent, "method": "Ours3", "updates_per_chunk": 2 if quick else 10})
    return config, history.make_train(config), bench_data(pooled), history.HParams()


def serve_reference(args: list[str]) -> None:
    """One process of the seed-loop pool: `QUICK SEEDS PROCESSES INDEX`, the jitted single-seed chunk
    called in turn for this process's share of the SEEDS seeds (every PROCESSES-th from INDEX) per round."""
    quick, seeds, processes, index = map(int, args)
    config, trainer, data, hparams = setup(bool(quick))
    chunk = jax.jit(trainer.chunk)
    share = jax.random.split(jax.random.key(0), seeds)[index::processes]
    states = [trainer.init(k, hparams, data) for k in share]

    def loop() -> int:
        jax.block_until_ready([chunk(s, hparams, data) for s in states])
        return len(states) * config.updates_per_chunk * config.batch_episodes
    serve(loop)


def main(quick: bool = False) -> dict:
    repeats = 3 if quick else 7
    _, _, table1_updates = table1_settings()
    config, trainer, data, hparams = setup(quick)
    episodes_per_chunk = config.updates_per_chunk * config.batch_episodes
    seeds, processes = 8, cores()

    def vmapped(seeds: int):
        """The seeds' chunk as the experiments run it: the runs sharded over every XLA device (as
        aodjax.sweep places them) when they divide evenly, else on one device."""
        keys = jax.random.split(jax.random.key(0), seeds)
        batched, placed, per_run = jax.tree.map(lambda x: jnp.full((seeds,), x), hparams), data, None
        if seeds % jax.device_count() == 0:
            runs = place_runs([hparams], list(range(seeds)), data)
            batched, placed, per_run = runs.hparams, runs.data, runs.per_run
            keys = jax.device_put(keys, per_run)
        state = compiled_init(trainer, per_run)(keys, batched, placed)
        chunk = jax.jit(jax.vmap(trainer.chunk, (0, 0, None)))
        return lambda: jax.block_until_ready(chunk(state, batched, placed))

    # References: one seed at a time, the same jitted chunk, a Python loop over the 8 seeds, in this process
    # and over one process per core at once (each its share of the seeds, one XLA device each).
    chunk = jax.jit(trainer.chunk)
    states = [trainer.init(k, hparams, data) for k in jax.random.split(jax.random.key(0), seeds)]
    with ReferencePool("experiments.bench.history", "loop", processes, (int(quick), seeds, processes),
                       {"JAX_PLATFORMS": "cpu", "JAX_NUM_CPU_DEVICES": "1"}) as pool:
        pool_rounds = []
        (seconds_1, _), (seconds_8, cpu_8), (loop_seconds, loop_cpu), _ = median_times(
            (vmapped(1), vmapped(8), lambda: jax.block_until_ready([chunk(s, hparams, data) for s in states]),
             lambda: pool_rounds.append(pool.round())), repeats)
    pool_rounds = pool_rounds[1:]                          # the first was the warm-up (compilation)
    pool_rate = statistics.median(r.per_s for r in pool_rounds)
    pool_cpu_rate = statistics.median(r.per_cpu_s for r in pool_rounds)
    rate_1, rate_8 = episodes_per_chunk / seconds_1, seeds * episodes_per_chunk / seconds_8
    loop_rate, loop_cpu_rate = seeds * episodes_per_chunk / loop_seconds, seeds * episodes_per_chunk / loop_cpu
    fair = max(loop_rate, pool_rate)
    reference_processes = processes if pool_rate >= loop_rate else 1

    table1_at_ours3_rate_s = 3 * 4 * 5 * table1_updates * config.batch_episodes / rate_8
    entry = record_bench("history_train", rate_8, fair, "episodes/s",
                         f"the same jitted single-seed training chunk called once per seed in a Python loop "
                         f"({seeds} seeds, same run), the faster of one process (on every XLA device) and "
                         f"{processes} processes at once (one XLA device each, each its share of the seeds)",
                         None, devices=jax.device_count(), reference_processes=reference_processes,
                         ratio_cpu_time=(seeds * episodes_per_chunk / cpu_8)
                         / (pool_cpu_rate if reference_processes > 1 else loop_cpu_rate),
                         seeds_1=rate_1, seeds_8=rate_8, loop_one_process=loop_rate,
                         loop_processes={"processes": processes, "per_s": pool_rate, "per_cpu_s": pool_cpu_rate},
                         table1_updates_at_ours3_rate_s=table1_at_ours3_rate_s, table1_budget_s=1200.0,
                         data="synthetic-avd bundle" if (BUNDLE / "meta.json").is_file() else "random graph")
    print(f"history_train: 1 seed {rate_1:.0f} episodes/s, 8 seeds vmapped {rate_8:.0f} episodes/s on "
          f"{jax.device_count()} device(s); 8 seeds in a Python loop {loop_rate:.0f} episodes/s in one process, "
          f"{pool_rate:.0f} over {processes} processes (ratio {entry['ratio']:.2f}, per CPU-second "
          f"{entry['ratio_cpu_time']:.2f}); Table I's updates at Ours3's rate {table1_at_ours3_rate_s:.0f} s "
          f"(budget 1200 s)")
    return entry


if __name__ == "__main__":
    import sys
    if sys.argv[1:2] == ["--serve-reference"]:
        serve_reference(sys.argv[3:])
    else:
        main(quick="--quick" in sys.argv)
