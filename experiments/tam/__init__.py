"""The TAM paper's experiments (Liu et al. 2023) on an AVD bundle: Tables 3, 5, 6, 7, Figs. 7, 8, and the two
readings of the action memory beside the Random and Forward floors.

settings: the config tables and the paper's numbers; runners: one function per experiment (the runner
named in [experiment] runner); report: the figures and the section of results/report.md.

Every experiment trains its methods x seeds in one sweep (aodjax.sweep: one `jit(vmap(...))` over runs,
sharded over the XLA devices), tests them from every test task with the configured test policy
(aodjax.agents.dqn.TEST_POLICIES, test network and detector accuracy) and writes results/<name>.json
(docs/results.md) with the paper's numbers beside ours in `published`. The paper's numbers come from the
real AVD; on the synthetic bundle they are a reference only, and every title says which data ours come from.

The same setting and seed in two experiments (TAM in Table 3 and in Table 7, say) agree as samples, not
digit for digit (aodjax.sweep).
"""
