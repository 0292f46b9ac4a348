"""Seeds x hyperparameters under one `jit(vmap(...))`, sharded over every XLA device, checkpointed.

A sweep is a flat list of runs, one (hyperparameter setting, seed) pair each. Every run's key is
`fold_in(key(base_seed), seed)`, so a run draws the same random numbers whether it trains alone, beside
others, on one device or on many, or in a seed slice (`--slice i/n`) of a job spread over machines. Its
float results agree up to the reassociation of batched matmuls, which depends on the batch around it
and which long training can amplify: compare such runs as samples, not bit for bit.

The host loop calls `Trainer.chunk` (a compiled `lax.scan` over agent steps) once per chunk and
keeps the reduced metrics of each chunk; between chunks it can checkpoint with orbax (aodjax.checkpoints)
and, with `resume=True`, continue a killed run from the last checkpoint with identical results.
Where the runs go (devices, processes): aodjax.placement.
"""

from __future__ import annotations

import dataclasses
import time
from pathlib import Path
from typing import Any, Callable, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from aodjax import checkpoints
from aodjax.checkpoints import CheckpointMismatch
from aodjax.placement import Run, data_sharding, place_runs, put, to_host

# The trainer's init runs once per sweep, so its compile time counts and its run time hardly does: LLVM's
# lighter optimisation compiles it in less time into the same bits (tests/test_sweep.py).
INIT_COMPILER_OPTIONS = {"xla_backend_optimization_level": 1}


def compiled_init(trainer, per_run):
    """jit(vmap(trainer.init)) over (key, hparams) with the data shared, its state placed per run."""
    return jax.jit(jax.vmap(trainer.init, in_axes=(0, 0, None)), out_shardings=per_run,
                   compiler_options=INIT_COMPILER_OPTIONS)


class TrainingDiverged(RuntimeError):
    """A loss became NaN; the message names the run (seed, hyperparameters) and the step."""


def seeds_of_slice(num_seeds: int, slice_: tuple[int, int] | None) -> list[int]:
    """Contiguous blocks of seeds, so that merged slices list seeds in order."""
    seeds = np.arange(num_seeds)
    if slice_ is not None:
        seeds = np.array_split(seeds, slice_[1])[slice_[0]]
    return [int(s) for s in seeds]


def run_keys(base_seed: int, seeds: list[int]) -> jax.Array:
    """The key of each seed's run: fold_in(key(base_seed), seed). Every draw of a seed starts here."""
    base = jax.random.key(base_seed)
    return jax.vmap(lambda s: jax.random.fold_in(base, s))(jnp.asarray(seeds))


@dataclasses.dataclass
class SweepResult:
    runs: list[Run]
    state: Any              # final TrainState, leaves [R, ...]
    metrics: Any            # per-chunk metrics, leaves [R, num_chunks, ...]
    evaluations: Any        # Trainer.evaluate after every `evaluate_every` chunks, leaves [R, E, ...]
    evaluation_chunks: list[int]  # chunk count after which each evaluation was taken
    kept_states: dict = dataclasses.field(default_factory=dict)   # chunks -> KeptState (run_sweep keep_states)
    final_tests: dict = dataclasses.field(default_factory=dict)   # name -> Trainer.evaluate of the final state
                                                                  # on run_sweep's test_sets[name], leaves [R, ...]


class KeptState(NamedTuple):
    leaves: list[np.ndarray]    # the state after that many chunks, as storable_leaves gives it
    seconds: float              # wall time of the sweep until then (compiling included)


def run_sweep(trainer, data, settings: list[Any], seeds: list[int], *, base_seed: int = 0,
              devices=None, checkpoint_dir: str | Path | None = None, resume: bool = False,
              checkpoint_every: int = 1, evaluate_every: int | None = None,
              on_chunk: Callable[[int, int], None] | None = None,
              loss_keys: tuple[str, ...] = ("loss",), keep_states: tuple[int, ...] = (),
              evaluate_only: bool = False, test_sets: dict[str, Any] | None = None) -> SweepResult:
    """Train every (setting, seed) run of the sweep together; see the module docstring.

    evaluate_every=None evaluates once at the end; k evaluates after every k chunks (and at the end).
    on_chunk(done, total) is called after each chunk (progress display). keep_states: chunk counts after
    which the state is copied to the host into SweepResult.kept_states (those this call trains).
    evaluate_only (`aodjax eval`): test the finished checkpoint of checkpoint_dir, never train (a
    CheckpointMismatch without one). test_sets: {name: data}, other data of the same structure and shapes as
    `data` (other evaluation tasks) that the final state is evaluated on too, by the same compiled evaluate
    (SweepResult.final_tests)."""
    start = time.perf_counter()
    runs, padded_runs, per_run, hparams, data = place_runs(settings, seeds, data, devices)
    padded = len(padded_runs)
    keys = put(run_keys(base_seed, [r.seed for r in padded_runs]), per_run)

    # out_shardings: without it the state comes back replicated and every device runs every run
    init = compiled_init(trainer, per_run)
    chunk = jax.jit(jax.vmap(trainer.chunk, in_axes=(0, 0, None)), donate_argnums=0)
    evaluate = jax.jit(jax.vmap(trainer.evaluate, in_axes=(0, 0, None)))

    state = init(keys, hparams, data)
    num_chunks = trainer.num_chunks
    eval_points = evaluation_points(num_chunks, evaluate_every)
    metric_shapes = jax.eval_shape(chunk, state, hparams, data)[1]
    eval_shapes = jax.eval_shape(evaluate, state, hparams, data)
    # Preallocated on the host: a checkpoint holds a fixed structure whatever the progress.
    metrics = jax.tree.map(lambda s: np.zeros((s.shape[0], num_chunks) + s.shape[1:], s.dtype), metric_shapes)
    evaluations = jax.tree.map(lambda s: np.zeros((s.shape[0], len(eval_points)) + s.shape[1:], s.dtype),
                               eval_shapes)
    done = 0
    kept_states = {}

    keep = slice(0, len(runs))
    trim = lambda tree: jax.tree.map(lambda x: x[keep], tree)  # noqa: E731

    if checkpoint_dir is not None and not resume:
        checkpoints.clear_stale(checkpoint_dir)
    manager = checkpoints.checkpoint_manager(checkpoint_dir) if checkpoint_dir is not None else None
    if manager is not None and resume and manager.latest_step() is not None:
        # Checkpoints hold the runs without the padding, so another device count resumes them too.
        done, stored_state, stored_metrics, stored_evaluations = checkpoints.restore(manager, trim(state), trim(metrics))
        pad = lambda tree: jax.tree.map(  # noqa: E731
            lambda x: np.concatenate([x, np.repeat(x[-1:], padded - len(runs), axis=0)]), tree)
        state = jax.device_put(checkpoints.from_storable(pad(stored_state), state), per_run)
        metrics = pad(stored_metrics)
        if done == num_chunks:   # finished: test the final state again, under this run's test settings
            evaluations = checkpoints.retest(manager.directory, stored_evaluations, evaluations, eval_points,
                                  jax.device_get(evaluate(state, hparams, data)), len(runs))
        else:
            checkpoints.check_like(manager.directory, stored_evaluations, trim(evaluations), "evaluations", done)
            evaluations = pad(stored_evaluations)
    if evaluate_only and done < num_chunks:
        raise CheckpointMismatch(f"{checkpoint_dir}: no finished checkpoint to evaluate (chunk {done} of "
                                 f"{num_chunks}); `aodjax train --resume` finishes the run")
    if on_chunk is not None:
        on_chunk(done, num_chunks)

    while done < num_chunks:
        state, chunk_metrics = chunk(state, hparams, data)
        chunk_metrics = to_host(chunk_metrics)
        jax.tree.map(lambda buf, m: buf.__setitem__((slice(None), done), m), metrics, chunk_metrics)
        _check_finite(chunk_metrics, padded_runs, done, loss_keys)
        done += 1
        if done in eval_points:
            jax.tree.map(lambda buf, e: buf.__setitem__((slice(None), eval_points.index(done)), e),
                         evaluations, to_host(evaluate(state, hparams, data)))
        if done in keep_states:
            kept_states[done] = KeptState(storable_leaves(trim(state)), time.perf_counter() - start)
        if manager is not None and (done % checkpoint_every == 0 or done == num_chunks):
            checkpoints.save(manager, done, jax.device_get(checkpoints.to_storable(trim(state))), trim(metrics),
                             trim(evaluations))
        if on_chunk is not None:
            on_chunk(done, num_chunks)
    if manager is not None:
        manager.wait_until_finished()
        manager.close()
    final_tests = {name: trim(to_host(evaluate(state, hparams, put(other, data_sharding(per_run)))))
                   for name, other in (test_sets or {}).items()}
    return SweepResult(runs, trim(state), trim(metrics), trim(evaluations), eval_points, kept_states, final_tests)


def evaluate_sweep(trainer, data, settings: list[Any], seeds: list[int], stored_leaves: list, *, devices=None,
                   function: Callable | None = None):
    """Trainer.evaluate of the final state of a sweep over the same settings and seeds (stored_leaves: the
    leaves of SweepResult.state, [R, ...] each, as `storable_leaves` gives them), placed as run_sweep places
    it; leaves [R, 1, ...] like SweepResult.evaluations. A trained sweep tested again under other test
    settings of `trainer` gives what training it anew would. function: another (state, hparams, data)
    function of the trainer in evaluate's place (Trainer.episodes: the test episodes evaluate scores)."""
    runs, padded_runs, per_run, hparams, data = place_runs(settings, seeds, data, devices)
    keys = put(run_keys(0, [r.seed for r in padded_runs]), per_run)
    live = jax.eval_shape(compiled_init(trainer, per_run), keys, hparams, data)   # the structure, not run
    structure = jax.tree.structure(live)             # to_storable keeps the structure: a key leaf stays one leaf
    if structure.num_leaves != len(stored_leaves):
        raise ValueError(f"a stored state of {len(stored_leaves)} arrays for a state of {structure.num_leaves}")
    pad = len(padded_runs) - len(runs)
    padded = [np.concatenate([x, np.repeat(x[-1:], pad, axis=0)]) for x in stored_leaves]
    state = put(checkpoints.from_storable(jax.tree.unflatten(structure, padded), live, jax.random.key_impl(keys)),
                per_run)
    function = trainer.evaluate if function is None else function
    evaluations = to_host(jax.jit(jax.vmap(function, in_axes=(0, 0, None)))(state, hparams, data))
    return jax.tree.map(lambda x: x[:len(runs), None], evaluations)


def storable_leaves(state) -> list[np.ndarray]:
    """The leaves of SweepResult.state as host arrays that np.savez can hold (typed PRNG keys as their raw
    data), in the order evaluate_sweep reads them."""
    return jax.tree.leaves(to_host(checkpoints.to_storable(state)))


def evaluation_points(num_chunks: int, every: int | None) -> list[int]:
    points = list(range(every, num_chunks + 1, every)) if every else []
    return points if points and points[-1] == num_chunks else points + [num_chunks]


def _check_finite(chunk_metrics, runs: list[Run], chunk_index: int, loss_keys) -> None:
    if not isinstance(chunk_metrics, dict):
        return
    for name in loss_keys:
        if name not in chunk_metrics:
            continue
        loss = np.asarray(chunk_metrics[name]).reshape(len(runs), -1)
        bad = ~np.isfinite(loss)
        if bad.any():
            run_index, step = map(int, np.argwhere(bad)[0])
            run = runs[run_index]
            raise TrainingDiverged(
                f"NaN {name} in run {run_index} (seed {run.seed}, setting {run.setting}) at chunk "
                f"{chunk_index}, step {step} of the chunk")
