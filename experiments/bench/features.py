"""Benchmark: backbone feature extraction in images per second (issue 4).

ResNet-18 and ResNet-50 embeddings at their configured input sizes (precompute.pipeline's defaults:
112 for the synthetic default ResNet-18, 224 for ResNet-50) on a seeded batch, on one XLA CPU device and sharded over two (each in its own subprocess with
JAX_NUM_CPU_DEVICES=1 / 2), against torchvision's CPU forward of the same batch where torch is
importable (here, or in the interpreter named by AODJAX_TORCH_PYTHON, e.g. a separate venv with torch;
otherwise the reference is None). Target: at least as fast as torchvision (ratio >= 1).
Also records precompute_total_s from the last pipeline run's meta.json (data/bundles/synthetic-avd).

This module imports neither jax nor torch at the top, so the torch side runs in a torch-only venv:
    python -m experiments.bench.features --torch-rate resnet18 112 32
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

BUNDLE_META = Path("data/bundles/synthetic-avd/meta.json")
BATCH = 32


def seeded_batch(size: int, batch: int) -> np.ndarray:
    return np.random.default_rng(0).uniform(0, 1, (batch, size, size, 3)).astype(np.float32)


def _median_rate(call, batch: int, repeats: int) -> float:
    call()  # compile / warm up
    times = []
    for _ in range(repeats):
        start = time.perf_counter()
        call()
        times.append(time.perf_counter() - start)
    return batch / statistics.median(times)


def jax_rate(name: str, size: int, batch: int, repeats: int) -> dict:
    from precompute.backbones import load_backbone
    backbone = load_backbone(name)
    images = seeded_batch(size, batch)
    return {"devices": backbone.num_devices, "images_per_s": _median_rate(lambda: backbone.embed(images), batch, repeats)}


def torch_rate(name: str, size: int, batch: int, repeats: int) -> dict:
    import torch
    import torchvision
    torch.set_num_threads(os.cpu_count())
    model = getattr(torchvision.models, name)(weights=None).eval()
    images = torch.from_numpy(seeded_batch(size, batch).transpose(0, 3, 1, 2).copy())

    def forward():
        with torch.inference_mode():
            model(images)

    return {"torch": torch.__version__, "threads": torch.get_num_threads(),
            "images_per_s": _median_rate(forward, batch, repeats)}


def _in_subprocess(python: str, flag: str, name: str, size: int, repeats: int, env: dict) -> dict:
    out = subprocess.run([python, "-m", "experiments.bench.features", flag, name, str(size), str(repeats)],
                         env={**os.environ, **env}, capture_output=True, text=True, check=True)
    return json.loads(out.stdout.strip().splitlines()[-1])


def torch_reference(name: str, size: int, repeats: int) -> dict | None:
    try:
        import torch  # noqa: F401
        import torchvision  # noqa: F401
        return torch_rate(name, size, BATCH, repeats)
    except ImportError:
        pass
    python = os.environ.get("AODJAX_TORCH_PYTHON")
    return _in_subprocess(python, "--torch-rate", name, size, repeats, {}) if python else None


def main(quick: bool = False) -> dict:
    from aodjax.results import record_bench
    from precompute.pipeline import DEFAULT_IMAGE_SIZE

    repeats = 3 if quick else 7
    ratios = {}
    for name in ("resnet18", "resnet50"):
        size = DEFAULT_IMAGE_SIZE[name]
        ours = {n: _in_subprocess(sys.executable, "--jax-rate", name, size, repeats,
                                  {"JAX_PLATFORMS": "cpu", "JAX_NUM_CPU_DEVICES": str(n)})["images_per_s"]
                for n in (1, 2)}
        reference = torch_reference(name, size, repeats)
        reference_rate = reference["images_per_s"] if reference else None
        print(f"features_{name} at {size}x{size}, batch {BATCH}: jax {ours[1]:.1f} img/s on 1 device, "
              f"{ours[2]:.1f} on 2; torchvision "
              + (f"{reference_rate:.1f} img/s ({reference['threads']} threads)" if reference else "not installed"))
        entry = record_bench(f"features_{name}", ours[2], reference_rate, "images / s",
                             f"torchvision {reference['torch']} CPU forward, same batch" if reference else
                             "torchvision CPU forward (torch not installed: no reference)", 1.0,
                             image_size=size, batch=BATCH, one_device=ours[1], two_devices=ours[2],
                             median_of=repeats)
        ratios[name] = entry["ratio"]

    if BUNDLE_META.is_file():
        meta = json.loads(BUNDLE_META.read_text())
        total = meta["timings"]["total_s"]
        print(f"precompute_total_s: {total:.0f} s ({meta['backbone']['name']} at {meta['image_size']}, "
              f"{meta['dataset']['views']} views)")
        record_bench("precompute_total_s", total, None, "s", "none (the budget: rendering + precompute <= 600 s "
                     "on a fresh 2-core machine)", None, backbone=meta["backbone"]["name"],
                     image_size=meta["image_size"], views=meta["dataset"]["views"],
                     timings=meta["timings"])
    else:
        print(f"precompute_total_s: no {BUNDLE_META} (run `make precompute` first)")
    return ratios


if __name__ == "__main__":
    parser = argparse.ArgumentParser()
    parser.add_argument("--quick", action="store_true")
    parser.add_argument("--jax-rate", nargs=3, metavar=("NAME", "SIZE", "REPEATS"), help="internal: time JAX here")
    parser.add_argument("--torch-rate", nargs=3, metavar=("NAME", "SIZE", "REPEATS"), help="time torchvision here")
    args = parser.parse_args()
    if args.jax_rate or args.torch_rate:
        name, size, repeats = (args.jax_rate or args.torch_rate)
        measure = jax_rate if args.jax_rate else torch_rate
        print(json.dumps(measure(name, int(size), BATCH, int(repeats))))
    else:
        main(quick=args.quick)
