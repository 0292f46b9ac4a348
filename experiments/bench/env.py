"""Benchmark: the pure AOD environment and vectorised GMES against plain-Python versions.

Every plain-Python reference runs in one process per core at once (experiments.bench.parallel), each on its
share of the work: the machine's cores are the reference's too. Ratios are per wall second for the same
total work and per CPU second (process CPU time of both sides), medians of rounds of the reference pool and
the JAX calls timed back to back.
(a) env steps per second: jit(vmap(auto_reset)) over 1024 parallel envs with random moves drawn in JAX,
    in the TAM agents' configuration (aodjax.agents.dqn.Config.env)
    (a lax.scan of STEPS_PER_CALL steps per call; the moves and per-env keys of a call drawn up front in
    two batched calls; each step's observation and reward consumed), on one and on two XLA CPU devices
    (each in its own subprocess, JAX_NUM_CPU_DEVICES=1 / 2; with two, the env batch is split over a
    Mesh), against a plain Python walk over the annotations dictionary (dict of dicts keyed by image
    name, as the public AVD loaders step) with moves drawn by `random`, doing the same work per step
    (move, TAM reward, end-state check, box and move mask of the new view, reset at the end of an
    episode). Compile time excluded, reported as first_call_s. Target >= 30x, on two devices (the
    project's default: the Makefile exports JAX_NUM_CPU_DEVICES=2) in the entry's headline. Also reported: one device
    with XLA's CPU parallel task assigner switched off (NO_PARALLEL_TASKS), which otherwise splits each
    lookup into a large table over two threads.
(b) GMES for all (start view, target) pairs (aodjax.gmes.box_gmes: view scores included, computed at
    the pairs where the target is visible, the only ones a walk reaches; results copied to host numpy)
    against a plain-Python GMES over the same annotations dictionary, in pairs per second; compile time
    excluded, reported as first_call_s. Target >= 60x.
(c) the gymnasium adapter at 1 and 64 envs against the same jitted step without it (bench/gym_adapter.py).
The graph: data/bundles/synthetic-avd/graph.npz if present, else random_graph() at its default size.
"""

from __future__ import annotations

import argparse
import functools
import json
import os
import statistics
import subprocess
import sys
import time

import numpy as np

from aodjax.defaults import AVD_BUNDLE
from aodjax.graph import ViewGraph
from aodjax.synthetic_graphs import random_graph
from experiments.bench.parallel import ReferencePool, Round, cores, serve
from experiments.bench.python_env import MAX_STEPS, annotations_dict, python_gmes, python_walk
from experiments.bench.timing import median_times

BUNDLE = AVD_BUNDLE / "graph.npz"
NUM_ENVS = 1024
STEPS_PER_CALL = 128
CALLS_PER_ROUND = 5        # JAX calls timed per round of env_step (their median)


def benchmark_graph() -> ViewGraph:
    return ViewGraph.load(BUNDLE) if BUNDLE.is_file() else random_graph()




# ------------------------------------------------------------------ JAX measurements
def walk_tables(graph: ViewGraph, params) -> tuple[dict, list, dict, dict]:
    """python_walk's inputs from the graph and the env's own tables (a_max, GMES end views, tasks):
    (annotations, tasks, a_max by (image, target), end image by task)."""
    names = graph.image_names
    a_max, end_view = np.asarray(params.a_max), np.asarray(params.end_view)
    tasks = [(names[v], int(k)) for v, k in zip(np.asarray(params.task_view), np.asarray(params.task_target))]
    a_max_of = {(names[v], k): int(a_max[v, k]) for v, k in zip(*np.nonzero(graph.visible))}
    end_of = {(names[v], k): names[end_view[v, k]] for v, k in zip(*np.nonzero(end_view >= 0))}
    return annotations_dict(graph), tasks, a_max_of, {task: end_of[task] for task in tasks}


def serve_env_timings(graph: ViewGraph) -> None:
    """The JAX side of env_step, in a subprocess with its own XLA device count: compiles the rollout,
    prints {"first_call_s"} and then, for each line "time" read from stdin, the wall and CPU seconds of
    one JAX call in its steady state (the median of CALLS_PER_ROUND back-to-back calls after one untimed
    call), one JSON line each. Each call scans STEPS_PER_CALL steps of NUM_ENVS envs; the random moves and
    the per-env step keys of the whole call are drawn up front in two batched calls (as an agent would
    draw its own), and each step consumes its observation (visible target and a possible move, as
    python_walk counts) and its reward, so that XLA cannot drop the work of observing. With several
    devices the env batch is split over them."""
    import jax

    rollout, params, carry = env_rollout(graph, NUM_ENVS, STEPS_PER_CALL)

    def call():
        carry[0], carry[1], total = rollout(carry[0], carry[1], params)
        total.block_until_ready()

    start = time.perf_counter()
    call()
    compile_seconds = time.perf_counter() - start
    print(json.dumps({"first_call_s": compile_seconds, "devices": jax.device_count()}), flush=True)
    for _ in sys.stdin:
        (seconds, cpu_seconds), = median_times((call,), CALLS_PER_ROUND)
        print(json.dumps({"seconds": seconds, "cpu_seconds": cpu_seconds}), flush=True)


def env_rollout(graph: ViewGraph, num_envs: int, steps_per_call: int):
    """(rollout, params, carry) of serve_env_timings: rollout(key, states, params) -> (key, states, total)
    scans steps_per_call steps of num_envs envs split over the XLA devices; carry = [key, states]."""
    import jax
    import jax.numpy as jnp
    from jax.sharding import AxisType, NamedSharding, PartitionSpec

    from aodjax.agents.dqn import Config
    config = Config().env           # the TAM agents' env (reward "tam", no revisit ring)
    from aodjax.envs.aod import auto_reset, make_env_params, reset

    params = make_env_params(graph, max_steps=MAX_STEPS)
    devices = jax.devices()
    mesh = jax.make_mesh((len(devices),), ("env",), axis_types=(AxisType.Auto,))
    by_env = NamedSharding(mesh, PartitionSpec("env"))
    by_env_per_step = NamedSharding(mesh, PartitionSpec(None, "env"))
    params = jax.device_put(params, NamedSharding(mesh, PartitionSpec()))
    reset_keys = jax.device_put(jax.random.split(jax.random.key(0), num_envs), by_env)
    _, states = jax.jit(jax.vmap(reset, in_axes=(0, None, None)), static_argnums=2)(reset_keys, params, config)
    env_step = jax.vmap(auto_reset, in_axes=(0, 0, 0, None, None))

    @functools.partial(jax.jit, donate_argnums=1)
    def rollout(key, states, params):
        key, action_key, env_key = jax.random.split(key, 3)
        split_over_envs = functools.partial(jax.lax.with_sharding_constraint, shardings=by_env_per_step)
        actions = split_over_envs(jax.random.randint(action_key, (steps_per_call, num_envs), 0, 6))
        env_keys = split_over_envs(jax.random.split(env_key, (steps_per_call, num_envs)))

        def one_step(carry, keys_and_actions):
            states, per_env_total = carry
            keys, actions = keys_and_actions
            obs, states, reward, *_ = env_step(keys, states, actions, params, config)
            visible = (obs.box[:, 2] > 0) & obs.mask.any(-1)
            return (states, per_env_total + reward + visible), None
        # totals stay per env until the end: a per-step sum over envs would synchronise the devices each step
        (states, per_env_total), _ = jax.lax.scan(one_step, (states, jnp.zeros(num_envs)), (env_keys, actions))
        return key, states, per_env_total.sum()

    return rollout, params, [jax.random.key(1), states]


def paired_rates(rounds: list[tuple[Round, Round]]) -> dict:
    """Medians over rounds of (reference, ours) timed back to back: items per second of each side, per wall
    and per CPU second, and of the per-round ratios (wall: the same total work; CPU: process CPU time of
    both sides)."""
    median = lambda values: float(statistics.median(values))  # noqa: E731
    out = {}
    for clock, ratio in (("per_s", "ratio"), ("per_cpu_s", "ratio_cpu_time")):
        rate = lambda r: getattr(r, clock)  # noqa: E731
        out[f"ours_{clock}"] = median([rate(ours) for _, ours in rounds])
        out[f"reference_{clock}"] = median([rate(ref) for ref, _ in rounds])
        out[ratio] = median([rate(ours) / rate(ref) for ref, ours in rounds])
    return out


def paired_env_rates(num_devices: int, walkers: ReferencePool, python_steps: int, repeats: int,
                     xla_flags: str = "") -> dict:
    """Env steps per second of the JAX env (serve_env_timings in a subprocess on num_devices XLA
    devices) and of the python_walk pool (one process per core), timed in `repeats` rounds of one pool
    round and then one JAX timing, so that both see the same machine (a shared machine's speed drifts
    within seconds); each side waits on its stdin while the other runs. Medians of the rates and of the
    per-round ratios."""
    env = {**os.environ, "JAX_PLATFORMS": "cpu", "JAX_NUM_CPU_DEVICES": str(num_devices),
           "XLA_FLAGS": f"{os.environ.get('XLA_FLAGS', '')} {xla_flags}".strip()}
    server = subprocess.Popen([sys.executable, "-m", "experiments.bench.env", "--serve-env-timings"], env=env,
                              stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True)
    try:
        first_call_s = json.loads(server.stdout.readline())["first_call_s"]
        rounds = []
        for _ in range(repeats):
            time.sleep(0.2)   # the JAX process's threads spin a while after a call: let them stop first
            python = walkers.round()
            server.stdin.write("time\n")
            server.stdin.flush()
            ours = json.loads(server.stdout.readline())
            rounds.append((python, Round(ours["seconds"], ours["cpu_seconds"], NUM_ENVS * STEPS_PER_CALL)))
    finally:
        server.stdin.close()
        if server.wait(timeout=60) != 0:
            raise RuntimeError(f"experiments.bench.env: the JAX env process on {num_devices} device(s) failed")
    return {"devices": num_devices, "first_call_s": first_call_s, "rounds": repeats, **paired_rates(rounds)}


# XLA's CPU compiler splits each lookup into a large table (box, score, a_max, end_view) over
# two threads; for the 1024 lookups of a step the hand-over can cost more than it saves. The entry's
# one_device_no_parallel_tasks field measures one device with the pass that does the splitting switched
# off; the entry's own numbers keep XLA's defaults, as the agents run.
NO_PARALLEL_TASKS = "--xla_disable_hlo_passes=cpu-parallel-task-assigner"


# ------------------------------------------------------------------ references, one process per core
def serve_reference(name: str, args: list[str]) -> None:
    """One process of a ReferencePool (experiments.bench.parallel): `walk STEPS INDEX` walks STEPS steps
    of python_walk (seed INDEX) per round; `gmes QUICK PROCESSES INDEX` runs python_gmes from every
    PROCESSES-th labelled start from the INDEX-th on (the first 2000 starts when QUICK is 1)."""
    from aodjax.envs.aod import make_env_params
    graph = benchmark_graph()
    width, height = graph.image_size
    if name == "walk":
        steps, index = int(args[0]), int(args[1])
        inputs = walk_tables(graph, make_env_params(graph, max_steps=MAX_STEPS))

        def walk() -> int:
            python_walk(*inputs, steps, width, height, seed=index)
            return steps
        serve(walk)
    elif name == "gmes":
        quick, processes, index = map(int, args)
        annotations, names = annotations_dict(graph), graph.image_names
        share = python_gmes_starts(graph, quick)[index::processes]
        serve(lambda: len([python_gmes(annotations, names[v], int(k), width, height) for v, k in share]))
    else:
        raise ValueError(f"experiments.bench.env: no reference {name!r}")


def python_gmes_starts(graph: ViewGraph, quick: bool) -> list[tuple[int, int]]:
    starts = list(zip(*np.nonzero(graph.labelled())))
    return starts[: 2000] if quick else starts


# ------------------------------------------------------------------ main
def main(quick: bool = False) -> dict:
    import jax
    import jax.numpy as jnp

    from aodjax.gmes import box_gmes, task_pairs
    from aodjax.results import record_bench
    from experiments.bench import gym_adapter

    graph = benchmark_graph()
    width, height = graph.image_size
    annotations = annotations_dict(graph)
    names = graph.image_names
    repeats = 3 if quick else 7
    processes = cores()
    reference_env = {"JAX_PLATFORMS": "cpu", "JAX_NUM_CPU_DEVICES": "1"}

    # (b) GMES: all pairs under jit (view scores included) vs plain Python over the labelled starts
    arrays = [jnp.asarray(x) for x in (graph.next, graph.boxes, graph.visible)]
    on_host = lambda: jax.tree.map(  # noqa: E731  (results transferred)
        np.asarray, box_gmes(*arrays, (width, height), graph.labelled()))
    start = time.perf_counter()
    on_host()
    first_call = time.perf_counter() - start                         # tracing and compiling included
    result = on_host()
    starts = list(zip(*np.nonzero(graph.labelled())))
    python_starts = python_gmes_starts(graph, quick)
    rounds = []
    with ReferencePool("experiments.bench.env", "gmes", processes, (int(quick), processes),
                       reference_env) as pool:
        for _ in range(repeats):   # one pool round, then JAX calls, back to back: both see the same machine
            time.sleep(0.2)        # XLA's threads spin a while after a call: let them stop first
            python = pool.round()
            (wall, cpu), = median_times((on_host,), CALLS_PER_ROUND)
            rounds.append((python, Round(wall, cpu, len(starts))))
    gmes_rates = paired_rates(rounds)
    end_view = np.asarray(result.end_view)
    checked = python_starts[:: max(1, len(python_starts) // 1000)]      # agreement on a spread of starts
    agree = np.mean([(python_gmes(annotations, names[v], int(k), width, height) or None)
                     == (names[end_view[v, k]] if end_view[v, k] >= 0 else None) for v, k in checked])
    print(f"gmes: {len(starts)} starts, jax {len(starts) / gmes_rates['ours_per_s'] * 1e3:.1f} ms on "
          f"{jax.device_count()} device(s) (first call {first_call:.2f} s), python "
          f"{1e6 / gmes_rates['reference_per_s']:.1f} us/start over {processes} processes; ratio "
          f"{gmes_rates['ratio']:.0f}x wall, {gmes_rates['ratio_cpu_time']:.0f}x per CPU-second (medians of "
          f"{repeats} paired rounds; agreement {agree:.4f} on {len(checked)} starts)")
    record_bench("gmes", gmes_rates["ours_per_s"], gmes_rates["reference_per_s"], "start pairs / s",
                 f"plain-Python GMES over the annotations dict, {processes} processes (one per core) each on "
                 "its share of the labelled starts; ours: aodjax.gmes.box_gmes, the view scores (at the "
                 "visible pairs) and GMES of all labelled starts under jit, results copied to host numpy, "
                 "compile excluded (first_call_s); ratio = median over rounds of a pool round and JAX calls "
                 "timed back to back", 60.0, devices=jax.device_count(), reference_processes=processes,
                 ratio=gmes_rates["ratio"], ratio_cpu_time=gmes_rates["ratio_cpu_time"], rounds=repeats,
                 views=graph.num_views, starts=len(starts), python_starts=len(python_starts),
                 agreement=float(agree), agreement_starts=len(checked), first_call_s=first_call)

    # (a) env steps: the Python walk pool, paired round by round with the JAX env in a subprocess per device count
    python_steps = (20_000 if quick else 100_000) // processes
    with ReferencePool("experiments.bench.env", "walk", processes, (python_steps,), reference_env) as walkers:
        rates = {n: paired_env_rates(n, walkers, python_steps * processes, repeats) for n in (1, 2)}
        no_parallel_tasks = paired_env_rates(1, walkers, python_steps * processes, repeats, NO_PARALLEL_TASKS)
    for label, rate in [("1 device", rates[1]), ("2 devices", rates[2]),
                        (f"1 device, {NO_PARALLEL_TASKS}", no_parallel_tasks)]:
        print(f"env_step: {label}: jax {rate['ours_per_s']:,.0f} steps/s, python {rate['reference_per_s']:,.0f} "
              f"steps/s over {processes} processes; ratio {rate['ratio']:.1f}x wall, {rate['ratio_cpu_time']:.1f}x "
              f"per CPU-second (medians of {rate['rounds']} paired rounds)")
    # The entry's headline is two devices, the project's default (the Makefile exports JAX_NUM_CPU_DEVICES=2).
    record_bench("env_step", rates[2]["ours_per_s"], rates[2]["reference_per_s"], "env steps / s",
                 f"plain Python walk over the annotations dict (moves by random; TAM reward, end state, box and "
                 f"move mask of the new view, a new task at the end of an episode), {processes} processes (one "
                 "per core) walking at once; ours: aodjax.envs.aod.auto_reset under jit(vmap) over num_envs "
                 "envs, the TAM agents' config (aodjax.agents.dqn.Config.env), steps_per_call steps per jitted "
                 "lax.scan with the moves and per-env keys of the call drawn up front, observation and reward "
                 "consumed each step, compile excluded; ours on two XLA CPU devices (one_device: on one); "
                 "ratio = median over rounds of a pool round and JAX calls timed back to back", 30.0,
                 devices=2, reference_processes=processes,
                 ratio=rates[2]["ratio"], ratio_cpu_time=rates[2]["ratio_cpu_time"],
                 first_call_s=rates[2]["first_call_s"], rounds=repeats, python_steps=python_steps * processes,
                 one_device=rates[1]["ours_per_s"], ratio_one_device=rates[1]["ratio"],
                 ratio_cpu_time_one_device=rates[1]["ratio_cpu_time"],
                 one_device_no_parallel_tasks=no_parallel_tasks["ours_per_s"],
                 ratio_no_parallel_tasks=no_parallel_tasks["ratio"], no_parallel_tasks_xla_flags=NO_PARALLEL_TASKS,
                 num_envs=NUM_ENVS, steps_per_call=STEPS_PER_CALL, views=graph.num_views,
                 tasks=len(task_pairs(result)[0]))
    adapter = gym_adapter.record(quick)   # the gymnasium adapter's cost, beside env_step
    return {"gmes": gmes_rates["ratio"], "env_step": rates[2]["ratio"],
            "env_step_one_device": rates[1]["ratio"], "env_step_no_parallel_tasks": no_parallel_tasks["ratio"],
            "env_gym_adapter": adapter["ratio"]}


if __name__ == "__main__":
    parser = argparse.ArgumentParser()
    parser.add_argument("--quick", action="store_true")
    parser.add_argument("--serve-env-timings", action="store_true", help="internal: the JAX env's timings")
    parser.add_argument("--serve-reference", nargs="+", metavar="NAME", help="internal: a reference process")
    args = parser.parse_args()
    if args.serve_env_timings:
        serve_env_timings(benchmark_graph())
    elif args.serve_reference:
        serve_reference(args.serve_reference[0], args.serve_reference[1:])
    else:
        main(quick=args.quick)
