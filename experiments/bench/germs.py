"""Benchmark: 20-seed DQL training on one GERMS arm (budget < 2 minutes per arm on 2 cores).

Ours: the experiment's path, aodjax.sweep.run_sweep over 20 seeds (one jit(vmap(...)) of
`Trainer.chunk`, the seed axis sharded over JAX_NUM_CPU_DEVICES=2 XLA devices). Its first chunk
includes compilation; the training time after compilation is num_chunks x the median time of the
other chunks, and compilation = first chunk - that median. Reference: the same `Trainer.chunk`
jitted for one seed and run seed by seed in a Python loop (on one device: one seed cannot be
sharded), compiled once (timed apart), its 20-seed time = 20 x the median time of the seeds run
(3, or 2 with quick). Both run in one worker process, one after the other, with wall and CPU time
(the machine is shared, so CPU time is the steadier number). Both train the settings of
experiments/configs/germs_fig7.toml on the right arm's beliefs (data/germs-beliefs/synthetic-germs
when present, else seeded random beliefs of the same shape: the time depends on shapes, not values).
Recorded as `germs_train` in results/bench.json: ours and reference as rates (seed-trainings per second,
compilation excluded on both sides), ratio = ours / reference as results.md defines it. That ratio has no
target (target = null); its target is a budget, 20 seeds per arm in under 2 minutes, which
`within_budget` checks on the sweep's whole wall time (`sweep_total_seconds`: all of run_sweep, compilation,
every chunk and the evaluation included), the span that `train_seconds_per_arm` of results/germs_*.json
times. Both depend on the machine's load: CPU seconds over wall seconds below the device count mean the
cores were shared.
"""

from __future__ import annotations

import json
import os
import statistics
import subprocess
import sys
import time
import tomllib
from pathlib import Path

import numpy as np

from aodjax.defaults import GERMS_BELIEFS
from experiments.bench.parallel import ReferencePool, cores, serve

CONFIG = Path(__file__).resolve().parents[1] / "configs" / "germs_fig7.toml"
BELIEFS = GERMS_BELIEFS
SEEDS = 20
DEVICES = 2
BUDGET_SECONDS = 120.0


def bench_tracks():
    from aodjax.envs import germs
    if (BELIEFS / "meta.json").is_file():
        from aodjax.germs_io import read_germs
        sets = read_germs(BELIEFS, "right", splits=("train", "test"))
        return sets["train"], sets["test"], f"{BELIEFS} (right arm)"
    rng = np.random.default_rng(0)

    def random_set(tracks, frames=48, classes=24):
        poses = np.sort(rng.integers(1000, 3072, (tracks, frames)), axis=1).astype(np.int32)
        return germs.TrackSet(beliefs=rng.dirichlet(np.ones(classes), (tracks, frames)).astype(np.float32),
                              poses=poses, lengths=np.full(tracks, frames, np.int32),
                              labels=(np.arange(tracks) % classes).astype(np.int32), arms=np.ones(tracks, np.int8),
                              track_ids=np.arange(tracks), rows=np.arange(tracks * frames).reshape(tracks, frames),
                              class_names=tuple(f"object{c}" for c in range(classes)))
    return random_set(72), random_set(96), "seeded random beliefs (24 objects, 72 + 96 tracks x 48 frames)"


class Clock:
    """Wall and CPU (all threads of this process) seconds since the last `lap`."""

    def __init__(self):
        self.wall, self.cpu = time.perf_counter(), time.process_time()

    def lap(self) -> tuple[float, float]:
        wall, cpu = time.perf_counter(), time.process_time()
        elapsed = (wall - self.wall, cpu - self.cpu)
        self.wall, self.cpu = wall, cpu
        return elapsed


def setup(quick: bool):
    """(config, hparams, data, trainer, data source) of germs_fig7's settings on the right arm."""
    from aodjax.agents import dql
    from aodjax.config import dataclass_from_table
    from aodjax.envs import germs

    cfg = tomllib.loads(CONFIG.read_text())
    config = dataclass_from_table(dql.Config, cfg["dql"], f"{CONFIG}: [dql]")
    hparams = dataclass_from_table(dql.HParams, cfg["hparams"], f"{CONFIG}: [hparams]")
    if quick:
        # a fifth of the iterations, still a whole number per chunk
        quick_iterations = max(1, config.iterations // 5 // config.num_chunks) * config.num_chunks
        config = dql.Config(**{**config.__dict__, "iterations": quick_iterations})
    train_set, test_set, source = bench_tracks()
    data = dql.GermsData(train=germs.make_env_params(train_set), test=germs.make_env_params(test_set))
    return config, hparams, data, dql.make_train(config), source


def serve_reference(args: list[str]) -> None:
    """One process of the seed-loop pool: `QUICK INDEX`, one whole seed (init and every chunk of the
    single-seed jitted Trainer.chunk) per round, seeds INDEX, INDEX + 100, ..."""
    import jax
    quick, index = map(int, args)
    _, hparams, data, trainer, _ = setup(bool(quick))
    chunk, init, seeds = jax.jit(trainer.chunk), jax.jit(trainer.init), [index]

    def one_seed() -> int:
        state = init(jax.random.key(seeds[0]), hparams, data)
        for _ in range(trainer.num_chunks):
            state, _ = chunk(state, hparams, data)
        jax.block_until_ready(state.params)
        seeds[0] += 100
        return 1
    serve(one_seed)


def pool_seed_seconds(quick: bool, processes: int) -> dict:
    """Seconds per seed of the seed loop run one process per core at once (one XLA device each): the
    median round after a compiling one, its wall span over the seeds the processes trained together."""
    with ReferencePool("experiments.bench.germs", "loop", processes, (int(quick),),
                       {"JAX_PLATFORMS": "cpu", "JAX_NUM_CPU_DEVICES": "1"}) as pool:
        pool.round()
        rounds = [pool.round() for _ in range(2 if quick else 3)]
    return {"processes": processes, "seconds_per_seed": statistics.median(r.wall / r.items for r in rounds),
            "cpu_seconds_per_seed": statistics.median(r.cpu / r.items for r in rounds),
            "round_seconds": [round(r.wall, 3) for r in rounds]}


def worker(quick: bool) -> dict:
    """Both measurements, in this process (started with JAX_NUM_CPU_DEVICES set)."""
    import jax

    from aodjax.sweep import run_sweep

    config, hparams, data, trainer, source = setup(quick)

    # ours: the sweep, one lap per chunk (the first includes compilation, the last the evaluation)
    laps = []
    whole, clock = Clock(), Clock()
    result = run_sweep(trainer, data, [hparams], list(range(SEEDS)),
                       on_chunk=lambda done, total: laps.append(clock.lap()) if done else clock.lap())
    jax.block_until_ready(result.state.params)
    sweep_total = whole.lap()              # the span experiments/germs/runners.py times: all of run_sweep
    steady = laps[1:-1] or laps[-1:]
    sweep_wall = statistics.median(w for w, _ in steady)
    sweep_cpu = statistics.median(c for _, c in steady)

    # reference: the same chunk for one seed, seed by seed in a Python loop
    single_chunk = jax.jit(trainer.chunk)
    init = jax.jit(trainer.init)
    clock = Clock()
    state = init(jax.random.key(0), hparams, data)
    single_chunk = single_chunk.lower(state, hparams, data).compile()
    reference_compile = clock.lap()
    per_seed = []
    for seed in range(2 if quick else 3):
        clock.lap()
        state = init(jax.random.key(seed), hparams, data)
        for _ in range(trainer.num_chunks):
            state, _ = single_chunk(state, hparams, data)
        jax.block_until_ready(state.params)
        per_seed.append(clock.lap())
    return {
        "source": source, "devices": jax.device_count(), "iterations": config.iterations,
        "sweep_total_seconds": sweep_total[0], "sweep_total_cpu_seconds": sweep_total[1],
        "hidden": config.hidden, "batch_size": config.batch_size, "num_chunks": trainer.num_chunks,
        "sweep_seconds": trainer.num_chunks * sweep_wall, "sweep_cpu_seconds": trainer.num_chunks * sweep_cpu,
        "sweep_compile_seconds": laps[0][0] - sweep_wall, "sweep_chunk_seconds": [round(w, 3) for w, _ in laps],
        "reference_seconds": SEEDS * statistics.median(w for w, _ in per_seed),
        "reference_cpu_seconds": SEEDS * statistics.median(c for _, c in per_seed),
        "reference_compile_seconds": reference_compile[0],
        "reference_seed_seconds": [round(w, 3) for w, _ in per_seed]}


def record(r: dict, pool: dict, quick: bool, results_dir=None) -> dict:
    """The germs_train entry of bench.json from the worker's measurements `r` and the seed-loop pool's
    (module docstring): the reference is the faster of the loop in one process and in the pool."""
    from aodjax.results import record_bench
    seconds = r["sweep_seconds"]
    pool_seconds = SEEDS * pool["seconds_per_seed"]
    in_pool = pool_seconds < r["reference_seconds"]
    reference_seconds = pool_seconds if in_pool else r["reference_seconds"]
    reference_cpu = SEEDS * pool["cpu_seconds_per_seed"] if in_pool else r["reference_cpu_seconds"]
    return record_bench(
        "germs_train", ours=SEEDS / seconds, reference=SEEDS / reference_seconds, unit="seed-trainings/s",
        reference_is=f"the same jitted single-seed Trainer.chunk run seed by seed in a Python loop, the faster "
                     f"of one process ({SEEDS} x median of {len(r['reference_seed_seconds'])} seeds) and "
                     f"{pool['processes']} processes at once (one seed each per round, one XLA device each); "
                     f"compilation excluded",
        target=None, results_dir=results_dir, devices=r["devices"],
        reference_processes=pool["processes"] if in_pool else 1,
        ratio_cpu_time=reference_cpu / r["sweep_cpu_seconds"], seed_loop_processes=pool,
        seconds_20_seeds=round(seconds, 2),
        cpu_seconds_20_seeds=round(r["sweep_cpu_seconds"], 2),
        compile_seconds=round(r["sweep_compile_seconds"], 2),
        reference_seconds_20_seeds=round(r["reference_seconds"], 2),
        reference_cpu_seconds_20_seeds=round(r["reference_cpu_seconds"], 2),
        reference_compile_seconds=round(r["reference_compile_seconds"], 2),
        sweep_chunk_seconds=r["sweep_chunk_seconds"], reference_seed_seconds=r["reference_seed_seconds"],
        sweep_total_seconds=round(r["sweep_total_seconds"], 2),
        sweep_total_cpu_seconds=round(r["sweep_total_cpu_seconds"], 2), budget_seconds=BUDGET_SECONDS,
        within_budget=r["sweep_total_seconds"] < BUDGET_SECONDS,
        iterations=r["iterations"], hidden=r["hidden"], batch_size=r["batch_size"], data=r["source"],
        quick=quick)


def main(quick: bool = False) -> dict:
    env = {**os.environ, "JAX_PLATFORMS": "cpu", "JAX_NUM_CPU_DEVICES": str(DEVICES)}
    cmd = [sys.executable, "-m", "experiments.bench.germs", "--worker"] + (["--quick"] if quick else [])
    done = subprocess.run(cmd, env=env, capture_output=True, text=True, check=False)
    if done.returncode != 0:
        raise RuntimeError(f"germs_train bench worker failed:\n{done.stderr[-2000:]}")
    r = json.loads(done.stdout.strip().splitlines()[-1])
    pool = pool_seed_seconds(quick, cores())
    entry = record(r, pool, quick)
    seconds = r["sweep_seconds"]
    print(f"germs_train: {SEEDS} seeds in {r['sweep_total_seconds']:.1f} s wall all told; "
          f"{seconds:.1f} s wall / {r['sweep_cpu_seconds']:.1f} s CPU after "
          f"{r['sweep_compile_seconds']:.1f} s compilation (sweep, {r['devices']} devices) vs "
          f"{r['reference_seconds']:.1f} s wall / {r['reference_cpu_seconds']:.1f} s CPU seed by seed, "
          f"{SEEDS * pool['seconds_per_seed']:.1f} s wall over {pool['processes']} processes (x{entry['ratio']:.2f}, "
          f"per CPU-second x{entry['ratio_cpu_time']:.2f}); budget {BUDGET_SECONDS:.0f} s")
    return entry


if __name__ == "__main__":
    import argparse
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--quick", action="store_true")
    parser.add_argument("--worker", action="store_true", help=argparse.SUPPRESS)
    parser.add_argument("--serve-reference", nargs=3, help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args.serve_reference:
        serve_reference(args.serve_reference[1:])
    elif args.worker:
        print(json.dumps(worker(args.quick)))
    else:
        main(args.quick)
