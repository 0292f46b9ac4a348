"""Where a sweep's runs go: a flat list of (setting, seed) runs, padded to a multiple of the device count and
sharded along one run axis over every XLA device, the data replicated.

Multi-process (several hosts, or several processes on one): every process calls
`initialize_distributed` (coordinator address, process count, its id) and then runs the same sweep;
`jax.devices()` then spans all processes, the mesh below shards the runs over all of them, and every
process gets every run's metrics and evaluations (gathered over the processes); the final state stays a
global array sharded over the processes. Checkpointing is for one process.
"""

from __future__ import annotations

import dataclasses
import math
from typing import Any, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
from jax.sharding import AxisType, NamedSharding, PartitionSpec

from aodjax import checkpoints

RUN_AXIS = "runs"


@dataclasses.dataclass(frozen=True)
class Run:
    setting: int  # index into the list of hyperparameter settings
    seed: int


def plan_runs(num_settings: int, seeds: list[int]) -> list[Run]:
    return [Run(setting, seed) for setting in range(num_settings) for seed in seeds]


def stack_settings(settings: list[Any], runs: list[Run]):
    """Per-run hyperparameters: the leaves of settings[run.setting], stacked along a leading run axis."""
    return jax.tree.map(lambda *leaves: jnp.stack([jnp.asarray(leaves[r.setting]) for r in runs]), *settings)


def initialize_distributed(coordinator: str, num_processes: int, process_id: int) -> None:
    """jax.distributed.initialize for a multi-process sweep, with gloo collectives for the CPU backend, so
    that the XLA CPU devices of different processes can exchange arrays (other backends bring their own)."""
    jax.config.update("jax_cpu_collectives_implementation", "gloo")
    jax.distributed.initialize(coordinator, num_processes=num_processes, process_id=process_id)


def to_host(tree):
    """numpy copies of a tree's arrays; an array sharded over several processes is gathered from all of
    them (every process must call this)."""
    from jax.experimental import multihost_utils

    def one(x):
        if isinstance(x, jax.Array) and not x.is_fully_addressable:
            return np.asarray(multihost_utils.process_allgather(x, tiled=True))
        return np.asarray(jax.device_get(x))
    return jax.tree.map(one, tree)


def put(tree, sharding):
    """jax.device_put, also onto a sharding over several processes, where it takes each array from the host
    (every process holds the same tree)."""
    if sharding.is_fully_addressable:
        return jax.device_put(tree, sharding)

    def one(x):
        if checkpoints.is_key(x):
            impl = jax.random.key_impl(x)
            wrap = jax.jit(lambda raw: jax.random.wrap_key_data(raw, impl=impl), out_shardings=sharding)
            return wrap(jax.device_put(np.asarray(jax.random.key_data(x)), sharding))
        return jax.device_put(np.asarray(x), sharding)
    return jax.tree.map(one, tree)


def run_mesh(devices=None) -> jax.sharding.Mesh:
    devices = list(devices if devices is not None else jax.devices())
    return jax.make_mesh((len(devices),), (RUN_AXIS,), axis_types=(AxisType.Auto,), devices=devices)


class Placement(NamedTuple):
    runs: list[Run]
    padded_runs: list[Run]    # runs + copies of the last, so every device gets the same number
    per_run: NamedSharding    # the run axis over every device
    hparams: Any              # settings stacked per padded run, placed per run
    data: Any                 # replicated on every device


def place_runs(settings: list[Any], seeds: list[int], data, devices=None) -> Placement:
    """The runs of a sweep over every device, as run_sweep and evaluate_sweep place them (the padding
    copies are dropped from their results)."""
    runs = plan_runs(len(settings), seeds)
    mesh = run_mesh(devices)
    num_devices = mesh.devices.size
    padded = math.ceil(len(runs) / num_devices) * num_devices
    padded_runs = runs + [runs[-1]] * (padded - len(runs))
    per_run = NamedSharding(mesh, PartitionSpec(RUN_AXIS))
    hparams = put(stack_settings(settings, padded_runs), per_run)
    return Placement(runs, padded_runs, per_run, hparams, put(data, data_sharding(per_run)))


def data_sharding(per_run: NamedSharding) -> NamedSharding:
    """The data's placement beside runs placed per_run: replicated on every device of the mesh."""
    return NamedSharding(per_run.mesh, PartitionSpec())
