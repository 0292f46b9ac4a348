"""The Trainer every agent returns from make_train (docs/interfaces.md), run by aodjax/sweep.py."""

from __future__ import annotations

from typing import Any, Callable, NamedTuple

import jax


class Trainer(NamedTuple):
    init: Callable[[jax.Array, Any, Any], Any]             # (key, hparams, data) -> TrainState
    chunk: Callable[[Any, Any, Any], tuple[Any, Any]]      # (state, hparams, data) -> (state, metrics)
    evaluate: Callable[[Any, Any, Any], dict]              # (state, hparams, data) -> greedy test metrics
    num_chunks: int
    # (state, hparams, data) -> the test episodes `evaluate` scores, drawn by `aodjax episodes`; None: none
    episodes: Callable[[Any, Any, Any], Any] | None = None

    def train(self, key: jax.Array, hparams, data):
        """One run: init, then every chunk in one scan; metrics leaves [num_chunks, ...]."""
        state = self.init(key, hparams, data)
        return jax.lax.scan(lambda s, _: self.chunk(s, hparams, data), state, None, self.num_chunks)
