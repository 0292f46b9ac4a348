"""The TAM methods tables' cache of trained sweeps (<out_dir>/cache/, `make clean-results` removes it).

A sweep's test evaluations are kept under a hash of everything that decides the training but its length
(data, agent settings but num_chunks, methods, seeds, the bundle's files, the source of RESULT_SOURCES):
training does not depend on the number of chunks, so the first 40 chunks of a 160-chunk run are the 4x
run, and a config whose evaluation points a cached run holds reads them instead of training. Beside them
the cache keeps each finished sweep's final state, under the same hash without the test settings
(dqn.TEST_SETTINGS) and with num_chunks: a config that differs only in how it tests (Table 3 under plain
argmax) tests that state instead of training it again. A longer run keeps, under the same hash, its
states after the chunk counts of [sweep] keep_states."""

from __future__ import annotations

import dataclasses
import functools
from pathlib import Path

import jax
import numpy as np

import aodjax.sweep
import aodjax.trainer
from aodjax import evaluation, jax_helpers
from aodjax.agents import baselines, dqn, dqn_data, dqn_network
from aodjax.atomic import save_npz_atomic
from aodjax.envs import aod
from aodjax.placement import plan_runs
from aodjax.sweep import KeptState
from experiments.cache_key import cache_key
from experiments.context import RunContext
from experiments.tam import common
from experiments.tam.settings import DataSettings


# The code whose source decides a sweep's cached test evaluations (the agent, its data preparation and
# network, the environment, the rollout, the sweep's seeding and chunk loop, this file): a change to any is a
# new cache key.
RESULT_SOURCES = tuple(Path(module.__file__) for module in (dqn, dqn_data, dqn_network, jax_helpers, aod, evaluation,
                                                             baselines, aodjax.sweep, aodjax.trainer,
                                                             common)
                       ) + (Path(__file__),)




def _cache_key(data: DataSettings, agent: dqn.Config, settings: list[dqn.HParams], seeds, base_seed: int,
               bundle, ignored: tuple[str, ...] = ("num_chunks",)) -> str:
    files = bundle.meta.get("files", {})
    bundle_hashes = sorted((name, record.get("sha256")) for name, record in files.items())
    agent_settings = {k: v for k, v in dataclasses.asdict(agent).items() if k not in ignored}
    return cache_key([dataclasses.asdict(data), agent_settings, [jax.tree.map(np.asarray, h) for h in settings],
                      list(seeds), base_seed, bundle_hashes], RESULT_SOURCES)


@dataclasses.dataclass
class Evaluations:
    """Test evaluations of a sweep: leaves [R, E, ...] after each of `chunks` (E) chunks."""
    runs: list
    evaluations: dict
    chunks: list[int]
    seconds: float          # the training time of this run (0 when read from the cache)
    reused: bool            # read from the cache, not trained now
    cached_training: dict | None = None   # on reuse: {"chunks", "seconds"} of the training that made them;
    # "tested_now": its trained state after that many chunks was read from the cache and tested now


def cached_sweep(run: RunContext, agent: dqn.Config, tam_data, settings, label: str, evaluate_every: int, data,
                 bundle, keep_states: tuple[int, ...] = ()) -> Evaluations:
    """The sweep's evaluations after every `evaluate_every` chunks and the last, from the cache when a run
    with the same key (module docstring) holds them all; else, when only the last is wanted and a run that
    differs only in dqn.TEST_SETTINGS left its trained state after this many chunks, that state tested now;
    else trained, its evaluations merged into the cache and its final state, and those after the chunk
    counts of keep_states, kept there."""
    runs = plan_runs(len(settings), run.seeds)
    key = functools.partial(_cache_key, data, agent, settings, run.seeds, run.settings.base_seed, bundle)
    path = run.out_dir / "cache" / f"tam-sweep-{key()}.npz"
    state_path = functools.partial(trained_state_file, run, agent, settings, data, bundle)
    wanted = aodjax.sweep.evaluation_points(agent.num_chunks, evaluate_every or None)
    cached, seconds = {}, 0.0
    if path.is_file():
        with np.load(path) as z:
            names = [k.removeprefix("eval/") for k in z.files if k.startswith("eval/")]
            cached = {int(c): {n: z[f"eval/{n}"][:, e] for n in names} for e, c in enumerate(z["chunks"])}
            seconds = float(z["seconds"])
    if all(c in cached for c in wanted):
        print(f"{label}: evaluations after chunks {wanted[0]}..{wanted[-1]} from {path}", flush=True)
        return Evaluations(runs, _stacked(cached, wanted), wanted, 0.0, True,
                           {"chunks": max(cached), "seconds": seconds})
    final_state = state_path(agent.num_chunks)
    if wanted == [agent.num_chunks] and final_state.is_file():
        leaves, trained_seconds = read_trained_state(final_state)
        print(f"{label}: the trained state of {final_state} tested under this config's test settings", flush=True)
        new = aodjax.sweep.evaluate_sweep(dqn.make_train(agent), tam_data, settings, run.seeds, leaves)
        _merge_into_cache(path, cached, new, wanted, trained_seconds)
        return Evaluations(runs, new, wanted, 0.0, True,
                           {"chunks": agent.num_chunks, "seconds": trained_seconds, "tested_now": True})
    result, seconds = common.train_sweep(run, agent, tam_data, settings, label, evaluate_every or None, keep_states)
    new = jax.tree.map(np.asarray, result.evaluations)
    _merge_into_cache(path, cached, new, list(result.evaluation_chunks), seconds)
    kept = {**result.kept_states, agent.num_chunks: KeptState(aodjax.sweep.storable_leaves(result.state), seconds)}
    for num_chunks, state in kept.items():
        save_npz_atomic(state_path(num_chunks), seconds=np.float64(max(state.seconds, 0.0)),
                        **{f"leaf/{i}": x for i, x in enumerate(state.leaves)})
    return Evaluations(runs, new, list(result.evaluation_chunks), seconds, False)


def trained_state_file(run: RunContext, agent: dqn.Config, settings, data: DataSettings, bundle,
                       num_chunks: int) -> Path:
    """Where the cache keeps the sweep's trained state after num_chunks chunks (module docstring)."""
    trained = dataclasses.replace(agent, num_chunks=num_chunks)
    state_key = _cache_key(data, trained, settings, run.seeds, run.settings.base_seed, bundle, dqn.TEST_SETTINGS)
    return run.out_dir / "cache" / f"tam-state-{state_key}.npz"


def read_trained_state(path: Path) -> tuple[list[np.ndarray], float]:
    """(the state's leaves as aodjax.sweep.storable_leaves gives them, the training's seconds) of a state file."""
    with np.load(path) as z:
        return [z[f"leaf/{i}"] for i in range(len(z.files) - 1)], float(z["seconds"])


def _merge_into_cache(path: Path, cached: dict, new: dict, chunks: list[int], seconds: float) -> None:
    """The cache file of a sweep's evaluations: those held before and the new ones (leaves [R, E, ...])."""
    merged = {**cached, **{c: {n: v[:, e] for n, v in new.items()} for e, c in enumerate(chunks)}}
    order = sorted(merged)
    save_npz_atomic(path, chunks=np.asarray(order), seconds=np.float64(max(seconds, 0.0)),
                    **{f"eval/{n}": v for n, v in _stacked(merged, order).items()})


def _stacked(by_chunk: dict, chunks: list[int]) -> dict:
    return {n: np.stack([by_chunk[c][n] for c in chunks], axis=1) for n in by_chunk[chunks[0]]}


