"""The history AOD paper's experiments (Ye, Wang and Li) on an AVD bundle: Table I, Table II, Fig. 3.

One training serves the three: for every official split and learned method (RM, Ours1-3) the seeds train
together in one sweep (aodjax.sweep: `jit(vmap(...))` over seeds, sharded over the XLA devices); the
trained policies then run greedy test episodes of T = 16 moves from the split's test tasks (unknown
scenes) and from its training tasks (known scenes). Table I reads SR at 16 moves per test scan, Table II
APL and final score at 10 moves, Fig. 3 SR after each number of moves. Random and Forward
(aodjax.agents.baselines) run the same episodes. The per-task results of a (split, method) are cached in
<out_dir>/cache/ under a hash of everything that produced them (the settings, the sha256 of the bundle's
scores, graph and spatial map, and the source of runners.RESULT_SOURCES), so the second and third
experiment reuse the first one's training; `make clean-results` removes the cache. Beyond the paper: the
oracle's fewest moves to a good view (aodjax.oracle, BFS) and SPL.

The paper's numbers are from the real AVD; on the synthetic bundle they are a reference only, and every
title says which data ours come from.

settings: the config tables, the splits and the paper's numbers; runners: the data of a split, the cached
runs and one function per experiment; report: Fig. 3's plot and the section of results/report.md.
"""
