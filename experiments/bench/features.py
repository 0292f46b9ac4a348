"""Benchmark: backbone feature extraction in images per second.

ResNet-18 and ResNet-50 embeddings at their configured input sizes (precompute.pipeline's defaults:
112 for the synthetic default ResNet-18, 224 for ResNet-50) on a seeded batch, on one XLA CPU device and sharded over two (each in its own subprocess with
JAX_NUM_CPU_DEVICES=1 / 2), against PyTorch's CPU forward of the same network on the same batch where torch
is importable (`make setup-bench` installs it; or the interpreter named by AODJAX_TORCH_PYTHON, e.g. a
separate venv with torch and torchvision): torchvision's model where torchvision imports, else the same
layers built from torch.nn (`torch_resnet`); otherwise the reference is None. Target: at least as fast
as torchvision (ratio >= 1).
The time of rendering and precompute is measured by `aodjax train-all`, stage by stage, into the
train_all entry of results/bench.json.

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

import numpy as np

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


def torch_resnet(name: str):
    """torchvision's ResNet-18 / ResNet-50 up to the global pool, built from torch.nn layer by layer (same
    layers, shapes and FLOPs as torchvision.models.<name>): torchvision cannot be installed beside the CPU
    build of torch that `make setup-bench` installs, and the forward's speed is torch's convolutions."""
    from torch import nn

    def conv_bn(cin, cout, kernel, stride=1):
        return [nn.Conv2d(cin, cout, kernel, stride, kernel // 2, bias=False), nn.BatchNorm2d(cout)]

    class Block(nn.Module):
        def __init__(self, cin, width, stride, bottleneck):
            super().__init__()
            cout = width * (4 if bottleneck else 1)
            if bottleneck:
                layers = [*conv_bn(cin, width, 1), nn.ReLU(), *conv_bn(width, width, 3, stride), nn.ReLU(),
                          *conv_bn(width, cout, 1)]
            else:
                layers = [*conv_bn(cin, width, 3, stride), nn.ReLU(), *conv_bn(width, width, 3)]
            self.body = nn.Sequential(*layers)
            self.shortcut = (nn.Sequential(*conv_bn(cin, cout, 1, stride)) if stride != 1 or cin != cout
                             else nn.Identity())

        def forward(self, x):
            return (self.body(x) + self.shortcut(x)).relu()

    blocks, bottleneck = {"resnet18": ((2, 2, 2, 2), False), "resnet50": ((3, 4, 6, 3), True)}[name]
    layers = [*conv_bn(3, 64, 7, 2), nn.ReLU(), nn.MaxPool2d(3, 2, 1)]
    cin = 64
    for stage, count in enumerate(blocks):
        width = 64 * 2 ** stage
        for i in range(count):
            layers.append(Block(cin, width, 2 if stage and not i else 1, bottleneck))
            cin = width * (4 if bottleneck else 1)
    return nn.Sequential(*layers, nn.AdaptiveAvgPool2d(1), nn.Flatten()).eval()


def torch_rate(name: str, size: int, batch: int, repeats: int) -> dict:
    """PyTorch's images per second at its best thread count of 1..cores (each measured, all recorded)."""
    import torch
    try:
        import torchvision
        model, built_by = getattr(torchvision.models, name)(weights=None).eval(), f"torchvision {torchvision.__version__}"
    except ImportError:
        model, built_by = torch_resnet(name), "torch.nn, torchvision's layers"
    images = torch.from_numpy(seeded_batch(size, batch).transpose(0, 3, 1, 2).copy())

    def forward():
        with torch.inference_mode():
            model(images)

    by_threads = {}
    for threads in range(1, len(os.sched_getaffinity(0)) + 1):
        torch.set_num_threads(threads)
        by_threads[threads] = _median_rate(forward, batch, repeats)
    best = max(by_threads, key=by_threads.get)
    return {"torch": torch.__version__, "model": built_by, "threads": best, "images_per_s": by_threads[best],
            "images_per_s_by_threads": by_threads}


def _in_subprocess(python: str, flag: str, name: str, size: int, repeats: int, env: dict) -> dict:
    out = subprocess.run([python, "-m", "experiments.bench.features", flag, name, str(size), str(repeats)],
                         env={**os.environ, **env}, capture_output=True, text=True, check=True)
    return json.loads(out.stdout.strip().splitlines()[-1])


def torch_reference(name: str, size: int, repeats: int) -> dict | None:
    try:
        import torch  # noqa: F401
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
              f"{ours[2]:.1f} on 2; PyTorch "
              + (f"{reference_rate:.1f} img/s ({reference['threads']} threads)" if reference else "not installed"))
        entry = record_bench(f"features_{name}", ours[2], reference_rate, "images / s",
                             f"PyTorch {reference['torch']} CPU forward ({reference['model']}), same batch" if reference else
                             "PyTorch CPU forward (torch not installed, `make setup-bench` installs it: no reference)", 1.0,
                             devices=2, reference_processes=1 if reference else None,
                             reference_threads=reference["threads"] if reference else None,
                             reference_by_threads=reference["images_per_s_by_threads"] if reference else None,
                             image_size=size, batch=BATCH, one_device=ours[1], two_devices=ours[2],
                             median_of=repeats)
        ratios[name] = entry["ratio"]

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
