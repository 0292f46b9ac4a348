"""Benchmark: what the gymnasium adapter (aodjax/gym.py) costs, beside the env_step entry of bench/env.py.

AVD-TAM-v0's training tasks, random moves drawn by NumPy up front, steps per second of
- ours: GymVectorEnv (64 envs) and GymEnv (1 env), driven as a PyTorch loop drives them: one step call per
  step, NumPy actions in, NumPy observations, rewards, flags and info out (GymEnv resets after each episode);
- reference: the same jitted transition called the same way without the adapter: jit(vmap(env.step)) for 64
  envs, jit(env.step) for one (auto-reset), the key split inside the jit as the adapter does, its outputs
  left as JAX arrays (waited for, not converted).
ratio = ours / reference (below 1: the adapter's share of a step); rounds of the four timed back to back,
medians over rounds, per wall-clock and per CPU-second. Compile time excluded (a warm-up call first).
The bundle: data/bundles/synthetic-avd if built, else random_graph() with random 512-d features.
"""

from __future__ import annotations

import dataclasses
import statistics
import time
from pathlib import Path

import numpy as np

VECTOR_ENVS = 64
MAX_STEPS = 100


def benchmark_bundle():
    from aodjax.bundle import AVDBundle, load_avd_bundle
    from aodjax.defaults import AVD_BUNDLE, TAM_TEST_SCANS, TAM_TRAIN_SCANS
    from aodjax.synthetic_graphs import random_graph

    if (AVD_BUNDLE / "meta.json").is_file():
        return load_avd_bundle(AVD_BUNDLE), {}
    graph = random_graph()
    n = graph.num_views
    graph = dataclasses.replace(graph, scan_of_view=(np.arange(n) >= n // 2).astype(np.int32),
                                scan_names=(TAM_TRAIN_SCANS[0], TAM_TEST_SCANS[0]))
    rng = np.random.default_rng(0)
    features = {m: rng.standard_normal((n, 512)).astype(np.float16) for m in ("rgb", "depth")}
    scores = np.where(graph.visible, rng.random(graph.visible.shape), 0).astype(np.float32)
    scans = {"train_scans": graph.scan_names[:1], "test_scans": graph.scan_names[1:]}
    return AVDBundle(Path("random_graph"), graph, features, None, scores, {}), scans


def _timed(fn) -> tuple[float, float]:
    wall, cpu = time.perf_counter(), time.process_time()
    fn()
    return time.perf_counter() - wall, time.process_time() - cpu


def adapter_rates(steps: int, repeats: int) -> dict:
    import jax
    import jax.numpy as jnp

    import aodjax
    from aodjax.gym import GymEnv, GymVectorEnv

    bundle, scans = benchmark_bundle()
    options = dict(bundle=bundle, split="train", max_steps=MAX_STEPS, **scans)
    vector, single = GymVectorEnv("AVD-TAM-v0", VECTOR_ENVS, **options), GymEnv("AVD-TAM-v0", **options)
    env, params = aodjax.make("AVD-TAM-v0", **options)
    actions = np.random.default_rng(0).integers(0, env.num_actions, (steps, VECTOR_ENVS))

    @jax.jit
    def jax_vector_step(keys, state, actions, params):     # GymVectorEnv's key scheme, inside one jit
        pairs = jax.vmap(jax.random.split)(keys)
        return pairs[:, 0], *jax.vmap(env.step, in_axes=(0, 0, 0, None))(pairs[:, 1], state, actions, params)

    @jax.jit
    def jax_step(key, state, action, params):
        key, step_key = jax.random.split(key)
        return key, *env.step(step_key, state, action, params)

    def run_vector():
        for a in actions:
            vector.step(a)

    def run_single():
        for a in actions[:, 0]:
            _, _, terminated, truncated, _ = single.step(int(a))
            if terminated or truncated:
                single.reset()

    def run_jax(step, keys, state, batch):
        def run():
            out = (keys, None, state)
            for a in actions:
                out = step(out[0], out[2], jnp.asarray(a if batch else a[0]), params)
            jax.block_until_ready(out)
        return run

    vector.reset(seed=0)
    single.reset(seed=0)
    keys = jax.random.split(jax.random.key(0), VECTOR_ENVS)
    _, vector_state = jax.vmap(env.reset, in_axes=(0, None))(keys, params)
    _, single_state = env.reset(jax.random.key(0), params)
    sides = {"adapter_64": run_vector, "adapter_1": run_single,
             "jax_64": run_jax(jax_vector_step, keys, vector_state, True),
             "jax_1": run_jax(jax_step, jax.random.key(0), single_state, False)}
    for run in sides.values():          # warm-up: compile
        run()
    rounds = {name: [] for name in sides}
    for _ in range(repeats):
        for name, run in sides.items():
            rounds[name].append(_timed(run))
    items = {"adapter_64": steps * VECTOR_ENVS, "jax_64": steps * VECTOR_ENVS, "adapter_1": steps, "jax_1": steps}
    rate = {name: items[name] / statistics.median(w for w, _ in rounds[name]) for name in sides}
    cpu_rate = {name: items[name] / statistics.median(c for _, c in rounds[name]) for name in sides}
    ratio = lambda a, b, i: statistics.median(rb[i] / ra[i] for ra, rb in zip(rounds[a], rounds[b]))  # noqa: E731
    return {"rate": rate, "cpu_rate": cpu_rate, "views": bundle.graph.num_views,
            "ratio_64": ratio("adapter_64", "jax_64", 0), "ratio_64_cpu": ratio("adapter_64", "jax_64", 1),
            "ratio_1": ratio("adapter_1", "jax_1", 0), "ratio_1_cpu": ratio("adapter_1", "jax_1", 1)}


def record(quick: bool) -> dict:
    import jax

    from aodjax.results import record_bench

    steps, repeats = (200, 3) if quick else (1000, 7)
    r = adapter_rates(steps, repeats)
    rate = r["rate"]
    print(f"gym adapter: {VECTOR_ENVS} envs {rate['adapter_64']:,.0f} steps/s (jax {rate['jax_64']:,.0f}, ratio "
          f"{r['ratio_64']:.2f} wall, {r['ratio_64_cpu']:.2f} CPU); 1 env {rate['adapter_1']:,.0f} steps/s (jax "
          f"{rate['jax_1']:,.0f}, ratio {r['ratio_1']:.2f} wall, {r['ratio_1_cpu']:.2f} CPU); medians of {repeats} rounds")
    return record_bench(
        "env_gym_adapter", rate["adapter_64"], rate["jax_64"], "env steps / s",
        f"the same jitted step without the adapter: jit(vmap(env.step)) of AVD-TAM-v0 over {VECTOR_ENVS} envs called "
        "once per step (key split inside), outputs left as JAX arrays; ours: aodjax.gym.GymVectorEnv, NumPy actions in and NumPy "
        "out; one_env: GymEnv against jit(env.step); ratio = median over rounds timed back to back; compile "
        "excluded", None, devices=jax.device_count(), ratio=r["ratio_64"], ratio_cpu_time=r["ratio_64_cpu"], num_envs=VECTOR_ENVS,
        one_env=rate["adapter_1"], one_env_reference=rate["jax_1"], ratio_one_env=r["ratio_1"],
        ratio_cpu_time_one_env=r["ratio_1_cpu"], ours_per_cpu_s=r["cpu_rate"]["adapter_64"],
        one_env_per_cpu_s=r["cpu_rate"]["adapter_1"], steps_per_round=steps, rounds=repeats, views=r["views"],
        max_steps=MAX_STEPS)
