"""The public code's DQL variant under vmap (soft selection, alpha-blended target, momentum, wrap, margin)."""

from test_germs_dql_seeds import check_vmap_equals_single_runs

from aodjax.agents import dql


def test_public_variant_vmap_over_seeds_equals_single_runs():
    check_vmap_equals_single_runs(
        dql.public_code_config(hidden=16, batch_size=8, iterations=10, num_chunks=2, eval_steps=3),
        dql.public_code_hparams())
