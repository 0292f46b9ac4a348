"""One process of the multi-process sweep test (test_multiprocess.py), also runnable by hand:

    JAX_PLATFORMS=cpu JAX_NUM_CPU_DEVICES=1 python tests/distributed_sweep.py OUT.npz \
        --coordinator 127.0.0.1:PORT --num-processes 2 --process-id I      # once per I in 0, 1

or with no --coordinator, the same sweep in this one process. Writes the runs' final weights, per-chunk
losses and evaluations (process 0 only, when there are several)."""

import argparse
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).parent))

import jax  # noqa: E402
import numpy as np  # noqa: E402

from aodjax import placement, sweep  # noqa: E402
from toy_trainer import make_toy_trainer, toy_data  # noqa: E402

SETTINGS = [{"lr": np.float32(0.05), "scale": np.float32(1.0)},
            {"lr": np.float32(0.2), "scale": np.float32(1.0)}]
SEEDS = [0, 1, 2]


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("out")
    parser.add_argument("--coordinator")
    parser.add_argument("--num-processes", type=int, default=1)
    parser.add_argument("--process-id", type=int, default=0)
    args = parser.parse_args()
    if args.coordinator:
        placement.initialize_distributed(args.coordinator, args.num_processes, args.process_id)
    result = sweep.run_sweep(make_toy_trainer(), toy_data(), SETTINGS, SEEDS, evaluate_every=2)
    host = placement.to_host({"w": result.state["w"], "loss": result.metrics["loss"],
                          "error": result.evaluations["error"]})
    if jax.process_index() == 0:
        np.savez(args.out, devices=jax.device_count(), processes=jax.process_count(),
                 local_devices=jax.local_device_count(), **host)


if __name__ == "__main__":
    main()
