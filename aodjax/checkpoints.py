"""A sweep's orbax checkpoints: the state, the per-chunk metrics and the evaluations after each chunk, written
between chunks and read back by `--resume` (aodjax.sweep.run_sweep), with typed PRNG keys stored as their
raw data; a checkpoint that does not fit the live run is a CheckpointMismatch naming the folder."""

from __future__ import annotations

import shutil
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np


class CheckpointMismatch(ValueError):
    """A checkpoint that does not fit the run's training state (another code version or config)."""


def clear_stale(directory) -> None:
    """A fresh run starts from an empty folder: earlier checkpoints there are of another run."""
    if Path(directory).exists():
        shutil.rmtree(directory)


def checkpoint_manager(directory):
    import orbax.checkpoint as ocp
    options = ocp.CheckpointManagerOptions(
        preservation_policy=ocp.checkpoint_managers.LatestN(2),
        enable_async_checkpointing=False)
    return ocp.CheckpointManager(Path(directory).absolute(), options=options)


def to_storable(tree):
    # Typed PRNG keys are stored as their raw uint32 data.
    return jax.tree.map(lambda x: jax.random.key_data(x) if is_key(x) else x, tree)


def is_key(x) -> bool:
    """A typed PRNG key: an array of keys, or the ShapeDtypeStruct of one (jax.eval_shape's)."""
    return isinstance(x, (jax.Array, jax.ShapeDtypeStruct)) and jnp.issubdtype(x.dtype, jax.dtypes.prng_key)


def save(manager, done, state, metrics, evaluations) -> None:
    import orbax.checkpoint as ocp
    item = {"state": state, "metrics": metrics, "evaluations": evaluations}
    manager.save(done, args=ocp.args.StandardSave(item))


def restore(manager, state, metrics):
    """(chunks done, state, metrics, evaluations) of the latest checkpoint, as host arrays; the state and
    metrics must fit the live run's (CheckpointMismatch), the evaluations come as they were stored."""
    import orbax.checkpoint as ocp
    step = manager.latest_step()
    host = lambda tree: jax.tree.map(lambda x: np.zeros(x.shape, x.dtype), tree)  # noqa: E731
    try:
        stored = ocp.StandardCheckpointer().metadata(Path(manager.directory) / str(step) / "default").item_metadata
        template = {"state": host(jax.eval_shape(to_storable, state)), "metrics": host(metrics),
                    "evaluations": host(dict(stored)["evaluations"])}
        restored = manager.restore(step, args=ocp.args.StandardRestore(template))
    except (ValueError, KeyError, TypeError) as e:
        reason = (str(e).strip().splitlines() or [type(e).__name__])[0]
        raise CheckpointMismatch(
            f"{manager.directory}: checkpoint of chunk {step} does not fit this run's training state, written by "
            f"another version of the code or another config ({reason}); rerun without --resume") from None
    as_host = lambda tree: jax.tree.map(np.asarray, tree)  # noqa: E731
    restored = as_host(restored)
    for part in ("state", "metrics"):
        check_like(manager.directory, restored[part], template[part], f"training {part}", step)
    return step, restored["state"], restored["metrics"], restored["evaluations"]


def from_storable(stored, live, impl=None):
    """Raw key data back as typed keys where the live state (arrays, or their ShapeDtypeStructs) has keys,
    of impl (default: those keys' own; a ShapeDtypeStruct does not name it)."""
    return jax.tree.map(lambda x, s: jax.random.wrap_key_data(s, impl=impl or jax.random.key_impl(x))
                        if is_key(x) else s, live, stored)


def check_like(directory, stored, live, what: str, step: int) -> None:
    if jax.tree.structure(stored) != jax.tree.structure(live):
        reason = "another structure"
    else:
        shapes = [(a.shape, b.shape) for a, b in zip(jax.tree.leaves(stored), jax.tree.leaves(live)) if a.shape != b.shape]
        if not shapes:
            return
        reason = f"shape {shapes[0][0]}, this run's {shapes[0][1]}"
    raise CheckpointMismatch(
        f"{directory}: checkpoint of chunk {step} does not fit this run's {what}, written by another version "
        f"of the code or another config ({reason}); rerun without --resume")


def retest(directory, stored, buffers, eval_points: list[int], fresh, num_runs: int):
    """The evaluations of a finished run resumed: the final one made again now, with this run's evaluate
    (its test settings); the earlier ones, taken during training, cannot be redone from the last state,
    so they are kept only when the final test agrees with the stored one, and refused otherwise."""
    last = jax.tree.map(lambda s: s[:, -1], stored)
    agrees = jax.tree.structure(last) == jax.tree.structure(fresh) and all(
        a.shape == b[:num_runs].shape and np.array_equal(a, b[:num_runs])
        for a, b in zip(jax.tree.leaves(last), jax.tree.leaves(fresh)))
    if not agrees and len(eval_points) > 1:
        raise CheckpointMismatch(
            f"{directory}: testing the finished run again gives other results than at the end of its training "
            f"(another test setting), and its {len(eval_points) - 1} evaluations during training cannot be "
            f"redone from the checkpoint; rerun `aodjax train` without --resume")
    jax.tree.map(lambda buf, e: buf.__setitem__((slice(None), -1), e), buffers, fresh)
    if agrees:
        jax.tree.map(lambda buf, s: buf.__setitem__((slice(0, num_runs), slice(0, -1)), s[:, :-1]), buffers, stored)
    return buffers
