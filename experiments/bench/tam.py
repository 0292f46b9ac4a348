"""Benchmark: TAM / DQN training throughput and the achieved FLOP/s of its update.

(a) Training throughput in agent steps per second (one agent step = one environment step + one
    minibatch-64 update, Trainer.chunk), for 1, 8, 32 and 128 seeds trained together under
    jit(vmap(...)), on one XLA CPU device and sharded over two (each in its own subprocess with
    JAX_NUM_CPU_DEVICES=1 / 2; with two, the seed axis is sharded over a Mesh with AxisType.Auto),
    against straightforward reference DQN loops, PyTorch (when importable: the reference of the target)
    and NumPy (always run, the fallback reference), with the same network
    (concat(feature, box) -> 64 ReLU -> 6), the same replay memory of view indices, minibatch 64,
    RMSProp, the same environment tables, one seed per process. The reference gets the machine: one
    process with each thread count 1..N and N one-thread processes at once (experiments.bench.parallel),
    the faster in aggregate agent steps per second is the entry's reference, every way recorded. Ratios
    per wall second (the same total work) and per CPU second (process CPU time of both sides). The method
    is TAM (Table 2 settings, not double-Q). The target sync (every target_sync = 2000 steps, beyond the
    timed chunks) is timed alone and added pro rata. Targets: >= 10x the reference at 32 seeds (512-d
    features, two XLA devices); at 1 seed (one device) no slower than one reference process at its best
    thread count (one_seed).
(b) The achieved FLOP/s of the update alone (jit(vmap(learn)) over many seeds, FLOPs counted
    analytically as dqn.learn computes them, update_flops; XLA's cost analysis is recorded beside it but
    adds both sides of the lax.conds, so it is no check) against a dense float32 matmul on the same machine.
    A diagnostic, no target. Beside it, timed in alternate rounds, the update's two
    matmuls alone (dots_alone: the forward's [64, D] x [D, 64] and the gradient's [64, 64] x [64, D] per
    seed, the same seeds and devices, nothing else): the FLOP/s ceiling of any update of this network
    with XLA's CPU matmuls at these shapes.
Data: the bundle's graph (data/bundles/synthetic-avd) if present, else aodjax.synthetic_graphs.random_graph;
the features are the bundle's when they are 512-d, else seeded random 512-d features (the throughput
depends on their width, not their values).
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys

import numpy as np

from experiments.bench.parallel import ONE_THREAD, ReferencePool, cores, serve
from experiments.bench.tam_reference import (BATCH, FEATURE_DIM, HIDDEN, bench_inputs, numpy_reference,
                                             torch_reference)
from experiments.bench.timing import median_times

SEED_COUNTS = (1, 8, 32, 128)


def _median_time(fn, repeats: int) -> float:
    return median_times((fn,), repeats)[0][0]


# ------------------------------------------------------------------------------------- ours (worker)
def worker(quick: bool) -> dict:
    """Runs in a subprocess whose JAX_NUM_CPU_DEVICES is set: throughput per seed count, update FLOP/s,
    matmul FLOP/s."""
    import jax
    import jax.numpy as jnp
    from jax.sharding import NamedSharding, PartitionSpec

    from aodjax.agents import dqn, dqn_data
    from aodjax.placement import RUN_AXIS, run_mesh
    from aodjax.sweep import compiled_init

    graph, features, _ = bench_inputs()
    tam_data, _ = dqn_data.make_data(graph, {"rgb": features}, "rgb+box", graph.scan_names, graph.scan_names[:1],
                                normalisation="none")
    chunk_steps = 50 if quick else 200
    config = dqn.Config(chunk_steps=chunk_steps, learning_starts=BATCH, random_steps=BATCH, num_test_groups=1)
    trainer = dqn.make_train(config)
    mesh = run_mesh()
    devices = mesh.devices.size
    per_run = NamedSharding(mesh, PartitionSpec(RUN_AXIS))
    data = jax.device_put(tam_data, NamedSharding(mesh, PartitionSpec()))
    repeats = 2 if quick else 5
    out = {"devices": devices, "chunk_steps": chunk_steps, "target_sync": config.target_sync, "throughput": {},
           "throughput_per_cpu_s": {}}

    def sharded_run(seeds):
        keys = jax.random.split(jax.random.key(0), seeds)
        hparams = jax.tree.map(lambda x: jnp.broadcast_to(x, (seeds,) + np.shape(x)), dqn.hparams_for("TAM"))
        sharding = per_run if seeds % devices == 0 else NamedSharding(mesh, PartitionSpec())
        keys, hparams = jax.device_put((keys, hparams), sharding)
        init = compiled_init(trainer, sharding)
        return init(keys, hparams, data), hparams

    chunk = jax.jit(jax.vmap(trainer.chunk, in_axes=(0, 0, None)), donate_argnums=0)
    # The target sync (Algorithm 1 lines 39-41: theta_t <- theta_e and the target embedding of every view)
    # runs once per target_sync steps, beyond the timed chunks: timed alone, added pro rata.
    sync = jax.jit(jax.vmap(lambda s, d: dqn.sync_target(s, jnp.asarray(True), d), in_axes=(0, None)),
                   donate_argnums=0)
    out["sync_seconds"] = {}
    for seeds in SEED_COUNTS:
        if seeds % devices:
            out["throughput"][str(seeds)] = out["throughput_per_cpu_s"][str(seeds)] = None   # one seed, two devices
            continue
        state, hparams = sharded_run(seeds)
        holder = {"state": state}

        def run():
            holder["state"], metrics = chunk(holder["state"], hparams, data)
            jax.block_until_ready(metrics)

        def run_sync():
            holder["state"] = sync(holder["state"], data)
            jax.block_until_ready(holder["state"].target_embedded)
        chunk_times, sync_times = median_times((run,), repeats)[0], median_times((run_sync,), repeats)[0]
        out["sync_seconds"][str(seeds)] = sync_times[0]
        for clock, key in ((0, "throughput"), (1, "throughput_per_cpu_s")):
            out[key][str(seeds)] = seeds * chunk_steps / (chunk_times[clock]
                                                          + sync_times[clock] * chunk_steps / config.target_sync)

    out["profile"] = profile(config, sharded_run, data, repeats)

    # (b) the update alone: learn steps over many seeds, replay filled by init
    updates = 20 if quick else 50

    def updates_only(state, hparams, data):
        return jax.lax.scan(lambda s, _: dqn.learn(s, hparams, data, config), state, None, updates)[0]
    update = jax.jit(jax.vmap(updates_only, in_axes=(0, 0, None)), donate_argnums=0)
    one_update = jax.jit(jax.vmap(lambda s, h, d: dqn.learn(s, h, d, config)[0], in_axes=(0, 0, None)))
    dots = jax.jit(jax.vmap(lambda kernel, rows: _dots_alone(kernel, rows, updates)), donate_argnums=0)
    flops = update_flops(features.shape[1], double=False)     # the benchmarked method, TAM, is not double-Q
    dot_flops = 2 * (2 * BATCH * features.shape[1] * HIDDEN)
    out["update"] = []
    for seeds in (32, 128):
        state, hparams = sharded_run(seeds)
        cost = one_update.lower(state, hparams, data).compile().cost_analysis()
        cost = cost[0] if isinstance(cost, (list, tuple)) else cost
        holder = {"state": jax.tree.map(lambda x: x.copy(), state),
                  "kernel": state.params["hidden"]["feature_kernel"].copy()}
        rows = jax.device_put(data.features[state.replay.data.view[:, :BATCH]], per_run)

        def run_updates():
            holder["state"] = update(holder["state"], hparams, data)
            jax.block_until_ready(holder["state"].params)

        def run_dots():
            holder["kernel"] = dots(holder["kernel"], rows)
            jax.block_until_ready(holder["kernel"])
        (seconds, _), (dot_seconds, _) = median_times((run_updates, run_dots), repeats)
        out["update"].append({"seeds": seeds, "devices": devices, "updates": updates, "seconds": seconds,
                              "flops_per_update_analytic": flops,
                              # a sharded program's cost analysis counts one device's share; it adds
                              # both sides of the lax.conds (the skipped forward on s', the sync)
                              "flops_per_update_xla": float(cost["flops"]) * devices / seeds if cost else None,
                              "flop_per_s": seeds * updates * flops / seconds,
                              "dots_alone_seconds": dot_seconds,
                              "dots_alone_flop_per_s": seeds * updates * dot_flops / dot_seconds})

    n = 1024 if quick else 2048
    a = jax.device_put(jnp.asarray(np.random.default_rng(1).normal(size=(n, n)), jnp.float32))
    matmul = jax.jit(lambda x: x @ x)
    out["matmul"] = {"n": n, "flop_per_s": 2 * n ** 3 / _median_time(lambda: matmul(a).block_until_ready(),
                                                                      repeats + 3)}
    return out


def profile(config, sharded_run, data, repeats: int) -> dict:
    """Where an agent step's time goes, per seed: the whole step (dqn.train_steps, Trainer.chunk's steps with
    the target syncs), its environment half alone (dqn.interact: action selection, env step, replay write,
    action memory) and its update half alone (dqn.learn: minibatch, targets, gradient, RMSProp), each
    chunk_steps steps under jit(vmap), timed in turn in every round, at 1 seed and at 32 (on this worker's
    devices; 1 seed only on one). Microseconds per seed per step."""
    import jax

    from aodjax.agents import dqn

    def scanned(step):
        body = lambda s, h, d: jax.lax.scan(lambda s, _: (step(s, h, d), None), s, None, config.chunk_steps)[0]  # noqa: E731
        return jax.jit(jax.vmap(body, in_axes=(0, 0, None)), donate_argnums=0)
    halves = {"step": jax.jit(jax.vmap(lambda s, h, d: dqn.train_steps(s, h, d, config, config.chunk_steps)[0],
                                       in_axes=(0, 0, None)), donate_argnums=0),     # Trainer.chunk's steps
              "interact": scanned(lambda s, h, d: dqn.interact(s, h, d, config)),
              "learn": scanned(lambda s, h, d: dqn.learn(s, h, d, config)[0])}
    out = {}
    devices = len(jax.devices())
    for seeds in (1, 32):
        if seeds % devices:
            continue
        calls = []
        for name, compiled in halves.items():
            state, hparams = sharded_run(seeds)
            holder = [state]

            def call(holder=holder, compiled=compiled, hparams=hparams):
                holder[0] = compiled(holder[0], hparams, data)
                jax.block_until_ready(holder[0].params)
            calls.append(call)
        times = median_times(calls, repeats)
        out[str(seeds)] = {name: {"us_per_seed_step": 1e6 * wall / (seeds * config.chunk_steps),
                                  "cpu_us_per_seed_step": 1e6 * cpu / (seeds * config.chunk_steps)}
                           for name, (wall, cpu) in zip(halves, times)}
    return out


def _dots_alone(kernel, rows, updates: int):
    """The update's two matmuls, `updates` times in sequence, nothing else: kernel [hidden, D] (as
    dqn_network.init_network stores it), rows [BATCH, D]; each round's kernel depends on the last, so none is
    skipped."""
    import jax

    def round_(kernel, _):
        hidden = rows @ kernel.T                          # the forward's feature layer
        return kernel - 1e-6 * (hidden.T @ rows), None   # the gradient's shape, d_hidden^T @ rows
    return jax.lax.scan(round_, kernel, None, updates)[0]


def update_flops(feature_dim: int, double: bool, batch: int = BATCH, hidden: int = HIDDEN, moves: int = 6) -> float:
    """Multiply-adds x 2 of one minibatch update as dqn.learn computes it between target syncs: forward on
    s with the evaluation net, on s' with the evaluation net only for double-Q, the target net's on s' from
    its per-view embedding (box part and heads only), backward (dW1 = X^T dH, dW2 = H^T dQ, dH = dQ W2^T)."""
    inputs, outputs = feature_dim + 4, moves + 1                 # box appended; advantage + value heads
    forward = 2 * batch * (inputs * hidden + hidden * outputs)
    target_forward = 2 * batch * (4 * hidden + hidden * outputs)
    backward = 2 * batch * (inputs * hidden + 2 * hidden * outputs)
    return (2 if double else 1) * forward + target_forward + backward


# -------------------------------------------------------------------------------------- reference
REFERENCE_STEPS = 1500       # agent steps of a reference process per round (300 with quick)


def reference_rates(quick: bool, repeats: int) -> dict:
    """Agent steps per second of the straightforward loops (module docstring), each as a user with N
    cores would run them: one process with the best of 1..N torch / BLAS threads (each measured), and N
    one-thread processes at once, one seed each (experiments.bench.parallel). Per loop ("pytorch" only
    when torch imports, "numpy" always): {"threads": {k: rates}, "processes": rates, "best": the faster
    of the two ways in aggregate agent steps per wall second}, rates = {"per_s", "per_cpu_s",
    "processes", "threads"} medians over `repeats` rounds after a warm-up round."""
    steps = 300 if quick else REFERENCE_STEPS
    n = cores()
    loops = ["numpy"]
    try:
        import torch  # noqa: F401
        loops.insert(0, "pytorch")
    except ImportError:
        pass
    out = {}
    for loop in loops:
        ways = {"threads": {str(k): _pool_rates(loop, steps, 1, k, repeats) for k in range(1, n + 1)},
                "processes": _pool_rates(loop, steps, n, 1, repeats)}
        ways["best"] = max([*ways["threads"].values(), ways["processes"]], key=lambda r: r["per_s"])
        out[loop] = ways
    return out


def _pool_rates(loop: str, steps: int, processes: int, threads: int, repeats: int) -> dict:
    threads_env = {k: str(threads) for k in ONE_THREAD}
    with ReferencePool("experiments.bench.tam", loop, processes, (steps,), threads_env) as pool:
        pool.round()                                   # warm-up: the first steps of each process
        rounds = [pool.round() for _ in range(repeats)]
    return {"per_s": statistics.median(r.per_s for r in rounds),
            "per_cpu_s": statistics.median(r.per_cpu_s for r in rounds), "processes": processes,
            "threads": threads}


def serve_reference(loop: str, args: list[str]) -> None:
    """One process of a ReferencePool: `pytorch|numpy STEPS INDEX`, STEPS agent steps of that loop (seed
    INDEX) per round, the loop's state carried from round to round."""
    steps, index = int(args[0]), int(args[1])
    make = {"numpy": numpy_reference, "pytorch": torch_reference}[loop]
    if loop == "pytorch":
        import torch
        torch.set_num_threads(int(os.environ.get("OMP_NUM_THREADS", "1")))
    run = make(index)
    serve(lambda: run(steps))


# ------------------------------------------------------------------------------------------- main
def _run_worker(devices: int, quick: bool) -> dict:
    env = {**os.environ, "JAX_PLATFORMS": "cpu", "JAX_NUM_CPU_DEVICES": str(devices)}
    cmd = [sys.executable, "-m", "experiments.bench.tam", "--worker"] + (["--quick"] if quick else [])
    done = subprocess.run(cmd, env=env, capture_output=True, text=True, check=False)
    if done.returncode != 0:
        raise RuntimeError(f"bench worker ({devices} devices) failed:\n{done.stderr[-2000:]}")
    return json.loads(done.stdout.strip().splitlines()[-1])


def main(quick: bool = False) -> dict:
    from aodjax.results import record_bench
    _, _, source = bench_inputs()
    results = {devices: _run_worker(devices, quick) for devices in (1, 2)}
    references = reference_rates(quick, repeats=3 if quick else 5)
    loop = "pytorch" if "pytorch" in references else "numpy"
    fair, one_process = references[loop]["best"], max(references[loop]["threads"].values(), key=lambda r: r["per_s"])
    reference_is = ("PyTorch DQN loop" if loop == "pytorch" else "NumPy DQN loop (fallback: PyTorch is not installed)")
    reference_is += (f" (same net, replay of view indices, minibatch 64, RMSProp), one seed per process; the best "
                     f"of {cores()} one-thread processes at once and one process of 1..{cores()} threads: "
                     f"{fair['processes']} process(es) x {fair['threads']} thread(s)")
    print(f"data: {source}")
    for name, ways in references.items():
        threads = ", ".join(f"{k} thread(s) {r['per_s']:,.0f}" for k, r in ways["threads"].items())
        print(f"reference {name} loop: one process with {threads}; {ways['processes']['processes']} one-thread "
              f"processes {ways['processes']['per_s']:,.0f} agent steps/s in all")
    for devices, r in results.items():
        rates = ", ".join(f"{s} seeds {v:,.0f}" if v else f"{s} seeds n/a" for s, v in r["throughput"].items())
        print(f"ours, {devices} XLA device(s): {rates} agent steps/s")
    best, best_cpu = results[2]["throughput"]["32"], results[2]["throughput_per_cpu_s"]["32"]
    one_seed, one_seed_cpu = results[1]["throughput"]["1"], results[1]["throughput_per_cpu_s"]["1"]
    print(f"32 seeds (2 devices) vs the fair {loop} reference: {best / fair['per_s']:.2f}x wall, "
          f"{best_cpu / fair['per_cpu_s']:.2f}x per CPU-second; 1 seed (1 device) vs one {loop} process: "
          f"{one_seed / one_process['per_s']:.2f}x wall, {one_seed_cpu / one_process['per_cpu_s']:.2f}x per CPU-second")
    update = max((u for r in results.values() for u in r["update"]), key=lambda u: u["flop_per_s"])
    matmul = max(r["matmul"]["flop_per_s"] for r in results.values())
    ceiling = update["dots_alone_flop_per_s"]
    print(f"update: {update['flop_per_s'] / 1e9:.2f} GFLOP/s ({update['seeds']} seeds), dense matmul "
          f"{matmul / 1e9:.2f} GFLOP/s; the update's two matmuls alone {ceiling / 1e9:.2f} GFLOP/s = "
          f"{ceiling / matmul:.2f} of the dense matmul, the ceiling; the update reaches {update['flop_per_s'] / ceiling:.2f} of it")
    for devices, r in results.items():
        for seeds, parts in r["profile"].items():
            print(f"profile, {devices} device(s), {seeds} seed(s): " + ", ".join(
                f"{name} {t['us_per_seed_step']:.0f} us ({t['cpu_us_per_seed_step']:.0f} CPU-us)"
                for name, t in parts.items()) + " per seed per step")
    sync = results[2]["sync_seconds"].get("32")
    print(f"target sync alone (32 seeds, 2 devices; added pro rata, once per {results[2]['target_sync']} steps): "
          f"{sync:.3f} s")
    throughput = {f"{d}_devices": r["throughput"] for d, r in results.items()}
    record_bench("tam_train_32_seeds", best, fair["per_s"], "agent steps/s", reference_is, 10,
                 devices=2, reference_processes=fair["processes"], reference_threads=fair["threads"],
                 ratio_cpu_time=best_cpu / fair["per_cpu_s"], ours_per_cpu_s=best_cpu,
                 reference_per_cpu_s=fair["per_cpu_s"],
                 one_seed={"ours": one_seed, "reference": one_process["per_s"], "devices": 1,
                           "reference_threads": one_process["threads"], "ratio": one_seed / one_process["per_s"],
                           "ratio_cpu_time": one_seed_cpu / one_process["per_cpu_s"], "target": 1.0},
                 throughput=throughput,
                 throughput_per_cpu_s={f"{d}_devices": r["throughput_per_cpu_s"] for d, r in results.items()},
                 references=references, data=source, feature_dim=FEATURE_DIM,
                 sync_seconds={f"{d}_devices": r["sync_seconds"] for d, r in results.items()},
                 target_sync=results[2]["target_sync"],
                 profile={f"{d}_devices": r["profile"] for d, r in results.items()}, quick=quick)
    # A diagnostic, no target: its own matmuls alone reach only ceiling_ratio of the dense matmul.
    record_bench("tam_update_flops", update["flop_per_s"], matmul, "FLOP/s",
                 f"dense float32 matmul ({results[1]['matmul']['n']}^2), best of 1 and 2 XLA devices; a diagnostic "
                 f"(no target): the ceiling is the update's matmuls alone", None,
                 devices=update["devices"], update=update, matmul={d: r["matmul"] for d, r in results.items()},
                 ceiling_ratio=update["dots_alone_flop_per_s"] / matmul, quick=quick)
    return results


if __name__ == "__main__":
    parser = argparse.ArgumentParser()
    parser.add_argument("--worker", action="store_true")
    parser.add_argument("--serve-reference", nargs=3, metavar=("LOOP", "STEPS", "INDEX"),
                        help="internal: a reference process")
    parser.add_argument("--quick", action="store_true")
    args = parser.parse_args()
    if args.worker:
        print(json.dumps(worker(args.quick)))
    elif args.serve_reference:
        serve_reference(args.serve_reference[0], args.serve_reference[1:])
    else:
        main(quick=args.quick)
