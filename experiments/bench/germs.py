"""Benchmark: 20-seed DQL training on one GERMS arm (issue 7; budget < 2 minutes on 2 cores).

Ours: the experiment's path, aodjax.sweep.run_sweep over 20 seeds (one jit(vmap(...)), the seed axis
sharded over the XLA devices), wall time including compilation. Reference: the same jitted
single-seed `Trainer.train` run seed by seed in a Python loop, its 20-seed time = one compile + 20 x the
median time of the seeds run (3, or 2 with quick). Both train the settings of
experiments/configs/germs_fig7.toml on the right arm's beliefs (data/germs-beliefs/synthetic-germs when
present, else seeded random beliefs of the same shape: the time depends on shapes, not values).
Recorded as `germs_train` in results/bench.json, as rates (seed-trainings per second).
"""

from __future__ import annotations

import statistics
import time
import tomllib
from pathlib import Path

import jax
import numpy as np

CONFIG = Path(__file__).resolve().parents[1] / "configs" / "germs_fig7.toml"
BELIEFS = Path("data/germs-beliefs/synthetic-germs")
SEEDS = 20
BUDGET_SECONDS = 120.0


def bench_tracks():
    from aodjax.envs import germs
    if (BELIEFS / "meta.json").is_file():
        from precompute.germs_io import read_germs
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
    return random_set(144), random_set(96), "seeded random beliefs (24 objects, 144 + 96 tracks x 48 frames)"


def main(quick: bool = False) -> dict:
    from aodjax.agents import dql
    from aodjax.config import dataclass_from_table
    from aodjax.envs import germs
    from aodjax.results import record_bench
    from aodjax.sweep import run_sweep

    cfg = tomllib.loads(CONFIG.read_text())
    config = dataclass_from_table(dql.Config, cfg["dql"], f"{CONFIG}: [dql]")
    hparams = dataclass_from_table(dql.HParams, cfg["hparams"], f"{CONFIG}: [hparams]")
    if quick:
        config = dql.Config(**{**config.__dict__, "iterations": 350})
    train_set, test_set, source = bench_tracks()
    data = dql.GermsData(train=germs.make_env_params(train_set), test=germs.make_env_params(test_set))
    trainer = dql.make_train(config)

    start = time.perf_counter()
    result = run_sweep(trainer, data, [hparams], list(range(SEEDS)))
    jax.block_until_ready(result.state.params)
    ours_seconds = time.perf_counter() - start

    single = jax.jit(trainer.train)
    start = time.perf_counter()
    jax.block_until_ready(single.lower(jax.random.key(0), hparams, data).compile())
    compile_seconds = time.perf_counter() - start
    per_seed = []
    for seed in range(2 if quick else 3):
        start = time.perf_counter()
        jax.block_until_ready(single(jax.random.key(seed), hparams, data))
        per_seed.append(time.perf_counter() - start)
    reference_seconds = compile_seconds + SEEDS * statistics.median(per_seed)

    entry = record_bench(
        "germs_train", ours=SEEDS / ours_seconds, reference=SEEDS / reference_seconds, unit="seed-trainings/s",
        reference_is=f"the same jitted single-seed train run seed by seed (compile + {SEEDS} x median of "
                     f"{len(per_seed)} seeds)",
        target=None, seconds_20_seeds=round(ours_seconds, 2), reference_seconds_20_seeds=round(reference_seconds, 2),
        budget_seconds=BUDGET_SECONDS, within_budget=ours_seconds < BUDGET_SECONDS, devices=jax.device_count(),
        iterations=config.iterations, hidden=config.hidden, batch_size=config.batch_size, data=source,
        quick=quick)
    print(f"germs_train: {SEEDS} seeds in {ours_seconds:.1f} s (sweep) vs {reference_seconds:.1f} s seed by seed "
          f"(x{entry['ratio']:.2f}); budget {BUDGET_SECONDS:.0f} s")
    return entry


if __name__ == "__main__":
    import argparse
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--quick", action="store_true")
    main(parser.parse_args().quick)
