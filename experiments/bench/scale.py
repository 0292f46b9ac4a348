"""Benchmark `scale`: how the cost of env_step, GMES and the TAM agent step grows with the graph.

Graphs of each view count in SIZES (the second of real AVD's order: the history paper counts 20,000+
images; aodjax.synthetic_graphs.scans_graph: disconnected scans of POSITIONS_PER_SCAN grid positions x 12
headings, 34 instances, generated directly as arrays, no rendering): more data is more homes, each of a real scan's size. A GMES walk's visited set spans its start's
connected component, so one component of all the views would make each walk cost O(views). Each size in its own
subprocess on the project's two XLA CPU devices. Per size and stage: the rate (median of REPEATS timed calls
after a compiling one) and the process's peak resident memory while the stage was built and run (Linux
VmHWM, reset before each stage through /proc/self/clear_refs; the graph itself is resident throughout):
- env_step: experiments.bench.env's rollout, 1024 envs x 128 steps per call, env steps / s;
- gmes: aodjax.gmes.box_gmes from every labelled start, results on the host, start pairs / s;
- tam_step: TAM's Trainer.chunk for 8 seeds under jit(vmap), 512-d random features per view, agent steps / s.
Beside each rate: the bytes of the stage's per-view tables, to set against the machine's caches (read from
/sys). The report plots rates and peak memory against views (results/bench_scale.png) and names, per stage,
the step between sizes where the rate falls most. A size whose peak, extrapolated linearly from the two
sizes before it, exceeds the memory available is skipped and recorded as such (`skipped`).
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

from experiments.bench.timing import median_times

SIZES = (5_000, 20_000, 100_000, 1_000_000)
QUICK_SIZES = (5_000, 20_000)
HEADINGS = 12
POSITIONS_PER_SCAN = 150
REPEATS = 3
TAM_SEEDS = 8
TAM_CHUNK_STEPS = 100
FEATURE_DIM = 512
PLOT = "bench_scale.png"


def reset_peak_memory() -> None:
    """Start a new peak (VmHWM) at the current resident size (Linux: /proc/self/clear_refs, "5")."""
    Path("/proc/self/clear_refs").write_text("5")


def memory_mb() -> dict:
    """Resident and peak resident memory of this process, MB (Linux /proc/self/status)."""
    fields = dict(line.split(":", 1) for line in Path("/proc/self/status").read_text().splitlines() if ":" in line)
    return {"rss_mb": int(fields["VmRSS"].split()[0]) / 1024, "peak_mb": int(fields["VmHWM"].split()[0]) / 1024}


def tree_mb(tree) -> float:
    import jax
    return sum(x.nbytes for x in jax.tree.leaves(tree) if hasattr(x, "nbytes")) / 2 ** 20


def measure_size(views: int) -> dict:
    """Every stage on one graph of about `views` views, in this process (see the module docstring)."""
    import jax
    import jax.numpy as jnp

    from aodjax.agents import dqn, dqn_data
    from aodjax.gmes import box_gmes
    from aodjax.synthetic_graphs import scans_graph
    from experiments.bench.env import env_rollout

    start = time.perf_counter()
    graph = scans_graph(views, POSITIONS_PER_SCAN, HEADINGS)
    out = {"views": graph.num_views, "scans": len(graph.scan_names), "instances": len(graph.instance_names),
           "devices": jax.device_count(),
           "generate_s": time.perf_counter() - start, "graph_mb": tree_mb([graph.next, graph.boxes, graph.visible,
                                                                           graph.difficulty]),
           "graph_resident": memory_mb(), "stages": {}}

    def stage(name: str, build, items_per_call: int):
        reset_peak_memory()
        start = time.perf_counter()
        call, tables = build()
        (seconds, cpu_seconds), = median_times((call,), REPEATS)
        out["stages"][name] = {"per_s": items_per_call / seconds, "per_cpu_s": items_per_call / cpu_seconds,
                               "seconds_per_call": seconds, "build_and_compile_s": time.perf_counter() - start
                               - (REPEATS + 1) * seconds, "tables_mb": tree_mb(tables), **memory_mb()}

    def env_step():
        rollout, params, carry = env_rollout(graph, 1024, 128)

        def call():
            carry[0], carry[1], total = rollout(carry[0], carry[1], params)
            total.block_until_ready()
        return call, params
    stage("env_step", env_step, 1024 * 128)

    labelled = graph.labelled()

    def gmes():
        arrays = [jnp.asarray(x) for x in (graph.next, graph.boxes, graph.visible)]
        return (lambda: jax.tree.map(np.asarray, box_gmes(*arrays, graph.image_size, labelled))), arrays
    stage("gmes", gmes, int(labelled.sum()))

    def tam_step():
        from aodjax.placement import place_runs
        from aodjax.sweep import compiled_init
        features = np.random.default_rng(0).normal(size=(graph.num_views, FEATURE_DIM)).astype(np.float32)
        data, _ = dqn_data.make_data(graph, {"rgb": features}, "rgb+box", graph.scan_names, graph.scan_names[:1],
                                normalisation="none")
        del features
        config = dqn.Config(chunk_steps=TAM_CHUNK_STEPS, learning_starts=64, random_steps=64, num_test_groups=1)
        trainer = dqn.make_train(config)
        runs = place_runs([dqn.hparams_for("TAM")], list(range(TAM_SEEDS)), data)
        data, hparams, per_run = runs.data, runs.hparams, runs.per_run
        keys = jax.device_put(jax.random.split(jax.random.key(0), TAM_SEEDS), per_run)
        state = compiled_init(trainer, per_run)(keys, hparams, data)
        chunk = jax.jit(jax.vmap(trainer.chunk, in_axes=(0, 0, None)), donate_argnums=0)
        holder = [state]

        def call():
            holder[0], metrics = chunk(holder[0], hparams, data)
            jax.block_until_ready(metrics)
        return call, data
    stage("tam_step", tam_step, TAM_SEEDS * TAM_CHUNK_STEPS)
    return out


def predicted_peak_mb(sizes: list[dict], views: int) -> float:
    """The peak resident memory a graph of `views` views would need, extrapolated linearly in views through
    the largest stage peaks of the last two measured sizes."""
    a, b = sizes[-2], sizes[-1]
    peak_a, peak_b = (max(r["peak_mb"] for r in s["stages"].values()) for s in (a, b))
    return peak_b + (peak_b - peak_a) / (b["views"] - a["views"]) * (views - b["views"])


def available_mb() -> float:
    """Memory the kernel can give a new process now, MB (Linux /proc/meminfo MemAvailable)."""
    fields = dict(line.split(":", 1) for line in Path("/proc/meminfo").read_text().splitlines() if ":" in line)
    return int(fields["MemAvailable"].split()[0]) / 1024


def caches() -> dict:
    """The CPU's cache sizes by level, KB (Linux /sys; the largest of each level's caches)."""
    out = {}
    for index in sorted(Path("/sys/devices/system/cpu/cpu0/cache").glob("index*")):
        try:
            level, kind = (index / "level").read_text().strip(), (index / "type").read_text().strip()
            size = (index / "size").read_text().strip()
        except OSError:
            continue
        if kind == "Instruction":
            continue
        kb = int(size[:-1]) * (1024 if size.endswith("M") else 1) if size[-1] in "KM" else int(size) // 1024
        out[f"L{level}"] = max(out.get(f"L{level}", 0), kb)
    return out


def steepest_fall(sizes: list[dict], stage: str, caches_kb: dict) -> dict:
    """The step between consecutive sizes where `stage`'s rate falls by the largest factor, and the caches
    its tables outgrow on that step (none: the fall is not the tables leaving a cache)."""
    steps = [(a["stages"][stage]["per_s"] / b["stages"][stage]["per_s"], a, b) for a, b in zip(sizes, sizes[1:])]
    factor, a, b = max(steps, key=lambda s: s[0])
    tables = [a["stages"][stage]["tables_mb"], b["stages"][stage]["tables_mb"]]
    outgrown = [level for level, kb in caches_kb.items() if tables[0] <= kb / 1024 < tables[1]]
    return {"from_views": a["views"], "to_views": b["views"], "rate_falls_by": factor, "tables_mb": tables,
            "caches_outgrown": outgrown}


def plot(doc: dict, path: Path) -> Path:
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from aodjax.results import save_figure
    sizes = doc["sizes"]
    views = [s["views"] for s in sizes]
    figure, (rates, memory) = plt.subplots(1, 2, figsize=(10, 4))
    for stage in ("env_step", "gmes", "tam_step"):
        per_s = [s["stages"][stage]["per_s"] for s in sizes]
        rates.plot(views, np.asarray(per_s) / per_s[0], "o-", label=f"{stage} ({per_s[0]:,.0f}/s at {views[0]:,})")
        memory.plot(views, [s["stages"][stage]["peak_mb"] for s in sizes], "o-", label=stage)
    memory.plot(views, [s["graph_resident"]["rss_mb"] for s in sizes], "k--", label="graph resident")
    for axis, title, label in ((rates, "rate relative to the smallest graph", "rate / rate at the smallest graph"),
                               (memory, "peak resident memory", "MB")):
        axis.set_xscale("log")
        axis.set_yscale("log")
        axis.set_xlabel("views in the graph")
        axis.set_ylabel(label)
        axis.set_title(title)
        axis.legend(fontsize=7)
    figure.suptitle(f"Cost growth on synthetic graphs ({doc['devices']} XLA CPU devices)")
    figure.tight_layout()
    return save_figure(figure, path, dpi=110)


def main(quick: bool = False) -> dict:
    from aodjax.results import RESULTS_DIR, record_bench
    env = {**os.environ, "JAX_PLATFORMS": "cpu", "JAX_NUM_CPU_DEVICES": "2"}
    sizes, skipped = [], []
    for views in QUICK_SIZES if quick else SIZES:
        need, have = (predicted_peak_mb(sizes, views), available_mb()) if len(sizes) >= 2 else (0.0, 1.0)
        if need > have:
            skipped.append({"views": views, "predicted_peak_mb": round(need), "available_mb": round(have)})
            print(f"scale {views:>9,} views: skipped, a predicted peak of {skipped[-1]['predicted_peak_mb']:,} MB "
                  f"exceeds the {skipped[-1]['available_mb']:,} MB available", flush=True)
            continue
        done = subprocess.run([sys.executable, "-m", "experiments.bench.scale", "--size", str(views)], env=env,
                              capture_output=True, text=True, check=False)
        if done.returncode != 0:
            raise RuntimeError(f"bench scale at {views} views failed:\n{done.stderr[-2000:]}")
        sizes.append(json.loads(done.stdout.strip().splitlines()[-1]))
        s = sizes[-1]
        print(f"scale {s['views']:>9,} views: " + "; ".join(
            f"{name} {r['per_s']:,.0f}/s, peak {r['peak_mb']:,.0f} MB (tables {r['tables_mb']:,.0f} MB)"
            for name, r in s["stages"].items()), flush=True)
    doc = {"devices": sizes[0]["devices"], "sizes": sizes, "caches_kb": caches()}
    falls = {stage: steepest_fall(sizes, stage, doc["caches_kb"]) for stage in ("env_step", "gmes", "tam_step")}
    for stage, f in falls.items():
        print(f"scale {stage}: steepest fall x{f['rate_falls_by']:.2f} from {f['from_views']:,} to "
              f"{f['to_views']:,} views (tables {f['tables_mb'][0]:,.0f} -> {f['tables_mb'][1]:,.0f} MB; "
              f"caches outgrown: {', '.join(f['caches_outgrown']) or 'none'}; caches {doc['caches_kb']} KB)")
    figure = plot(doc, Path(RESULTS_DIR) / PLOT)
    largest = sizes[-1]["stages"]["tam_step"]
    return record_bench("scale", largest["per_s"], sizes[0]["stages"]["tam_step"]["per_s"], "agent steps / s",
                        f"the TAM agent step on the smallest graph ({sizes[0]['views']:,} views); ratio: the "
                        f"largest graph's rate over it (all stages in `sizes`)", None, devices=doc["devices"],
                        sizes=sizes, skipped=skipped, steepest_fall=falls, caches_kb=doc["caches_kb"],
                        positions_per_scan=POSITIONS_PER_SCAN, headings=HEADINGS,
                        plot=figure.name, quick=quick)


if __name__ == "__main__":
    import argparse
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--quick", action="store_true")
    parser.add_argument("--size", type=int, help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args.size:
        print(json.dumps(measure_size(args.size)))
    else:
        main(args.quick)
