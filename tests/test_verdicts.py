"""The verdict rules of experiments/verdicts.py on hand-made results rows, one case per verdict and reason."""

import numpy as np
import pytest
from scipy import stats

from experiments.claims import CLAIMS
from experiments.verdicts import (NOT_REPRODUCED, NOT_TESTABLE, REPRODUCED, Claim, Comparison, judge, judge_all,
                                  judge_variants, markdown_table, select_row)


def row(method, per_seed, metric="SR", **where):
    return {"method": method, **where, "metric": metric, "mean": float(np.mean(per_seed)), "ci95": 0.0,
            "n": len(per_seed), "per_seed": list(per_seed)}


def claim(*comparisons, untestable=None):
    return Claim("c", "TAM", "Table 3", "A beats B", tuple(comparisons), untestable)


def docs(*rows, name="exp"):
    return {name: {"experiment": name, "rows": list(rows)}}


A_OVER_B = Comparison("exp", "SR", ("A", {}), ("B", {}), +1, {"scan": "average"})


def test_reproduced_needs_the_paired_interval_to_exclude_0_in_the_papers_direction():
    a, b = [0.5, 0.6, 0.55, 0.58], [0.4, 0.52, 0.47, 0.5]     # A - B = 0.1, 0.08, 0.08, 0.08
    verdict = judge(claim(A_OVER_B), docs(row("A", a, scan="average"), row("B", b, scan="average")))
    assert verdict.verdict == REPRODUCED
    (evidence,) = verdict.evidence
    difference = np.subtract(a, b)
    half = stats.t.ppf(0.975, 3) * difference.std(ddof=1) / 2            # hand computation, n = 4
    assert evidence.mean == pytest.approx(difference.mean()) and evidence.half == pytest.approx(half)
    assert evidence.pairs == 4 and evidence.low > 0


def test_paired_not_pooled():
    # the seeds differ a lot between them but A beats B on every seed by 0.01: paired, the interval
    # excludes 0 (two independent intervals would overlap)
    b = np.array([0.1, 0.5, 0.9, 0.3, 0.7])
    verdict = judge(claim(A_OVER_B), docs(row("A", b + 0.01 + [0, 1e-3, 0, 2e-3, 1e-3], scan="average"),
                                          row("B", b, scan="average")))
    assert verdict.verdict == REPRODUCED


def test_an_interval_that_includes_0_is_not_reproduced():
    verdict = judge(claim(A_OVER_B), docs(row("A", [0.5, 0.4, 0.6], scan="average"),
                                          row("B", [0.45, 0.5, 0.55], scan="average")))
    assert verdict.verdict == NOT_REPRODUCED and verdict.reason.startswith("the interval includes 0")


def test_the_opposite_direction_is_not_reproduced_and_said():
    lower = Comparison("exp", "AS", ("A", {}), ("B", {}), -1, {"scan": "average"})   # the paper: A < B
    verdict = judge(claim(lower), docs(row("A", [9.0, 10.0, 11.0], "AS", scan="average"),
                                       row("B", [5.0, 6.0, 6.5], "AS", scan="average")))
    assert verdict.verdict == NOT_REPRODUCED and verdict.reason.startswith("the opposite holds")


def test_every_comparison_must_hold():
    second = Comparison("exp", "SR", ("A", {}), ("C", {}), +1, {"scan": "average"})
    rows = docs(row("A", [0.6, 0.62, 0.61], scan="average"), row("B", [0.4, 0.41, 0.42], scan="average"),
                row("C", [0.6, 0.63, 0.6], scan="average"))
    verdict = judge(claim(A_OVER_B, second), rows)
    assert verdict.verdict == NOT_REPRODUCED and "C" in verdict.reason and len(verdict.evidence) == 2


def test_untestable_claims_missing_files_rows_and_single_seeds_are_not_testable():
    assert judge(claim(untestable="other data"), {}).reason == "other data"
    assert judge(claim(untestable="other data"), {}).verdict == NOT_TESTABLE
    missing_file = judge(claim(A_OVER_B), {})
    assert missing_file.verdict == NOT_TESTABLE and "results/exp.json is missing" in missing_file.reason
    missing_row = judge(claim(A_OVER_B), docs(row("A", [0.5, 0.6], scan="average")))
    assert missing_row.verdict == NOT_TESTABLE and "no row B SR" in missing_row.reason
    one_seed = judge(claim(A_OVER_B), docs(row("A", [0.5, np.nan], scan="average"),
                                           row("B", [0.4, 0.3], scan="average")))
    assert one_seed.verdict == NOT_TESTABLE and "1 paired seed" in one_seed.reason
    unpaired = judge(claim(A_OVER_B), docs(row("A", [0.5, 0.6, 0.7], scan="average"),
                                           row("B", [0.4, 0.3], scan="average")))
    assert unpaired.verdict == NOT_TESTABLE and "not paired" in unpaired.reason


def test_a_deterministic_method_is_a_constant_and_censored_steps_count_as_the_horizon_plus_one():
    # DQL reaches the level in 2-3 steps on every seed; Sequential (one value) and Random (no seed) never do
    fewer = lambda other: Comparison("exp", "steps", ("DQL", {}), (other, {}), -1, {"arm": "left"},  # noqa: E731
                                     missing_as=31)
    rows = docs(row("DQL", [2.0, 3.0, 2.0], "steps", arm="left"), row("Sequential", [np.nan], "steps", arm="left"),
                row("Random", [np.nan] * 3, "steps", arm="left"))
    verdict = judge(claim(fewer("Sequential"), fewer("Random")), rows)
    assert verdict.verdict == REPRODUCED
    assert [e.pairs for e in verdict.evidence] == [3, 3]
    assert verdict.evidence[0].mean == pytest.approx(2.333333 - 31)
    # without the censoring rule the never-reached side has no value: not testable
    plain = Comparison("exp", "steps", ("DQL", {}), ("Random", {}), -1, {"arm": "left"})
    assert judge(claim(plain), rows).verdict == NOT_TESTABLE
    # two deterministic methods: the exact difference, interval of width 0
    exact = Comparison("exp", "SR", ("F", {}), ("G", {}), +1, {})
    verdict = judge(claim(exact), docs(row("F", [0.3]), row("G", [0.2])))
    assert verdict.verdict == REPRODUCED and verdict.evidence[0].half == 0.0


def test_row_selection_prefers_the_summary_row_and_refuses_ambiguity():
    rows = [row("A", [1.0], scan="average"), row("A", [2.0], scan="average", step=3),
            row("A", [3.0], scan="average", budget=25), row("A", [4.0], scan="average", budget=100)]
    assert select_row(rows[:2], "A", "SR", {"scan": "average"})["per_seed"] == [1.0]
    assert select_row(rows, "A", "SR", {"scan": "average", "budget": 100})["per_seed"] == [4.0]
    with pytest.raises(ValueError, match="name one of"):
        select_row(rows[1:], "A", "SR", {"scan": "average"})


def test_the_claims_cover_the_three_papers():
    assert len(CLAIMS) >= 12 and len({c.key for c in CLAIMS}) == len(CLAIMS)
    papers = [c.paper for c in CLAIMS]
    assert {p: papers.count(p) >= 4 for p in ("TAM", "history", "GERMS")} == {"TAM": True, "history": True,
                                                                             "GERMS": True}
    for c in CLAIMS:   # a claim is either judged from rows or says why this data cannot carry it
        assert bool(c.comparisons) != bool(c.untestable), c.key
        assert all(comparison.direction in (-1, 1) for comparison in c.comparisons)


def test_markdown_table_has_one_row_per_claim_with_its_verdict():
    rows = docs(row("A", [0.75, 0.5], scan="average"), row("B", [0.25, 0.0], scan="average"))
    verdicts = [judge(claim(A_OVER_B), rows),
                judge(claim(untestable="other data"), {})]
    lines = markdown_table(verdicts).splitlines()
    assert len(lines) == 4 and "**reproduced**" in lines[2] and "**not testable on this data**: other data" in lines[3]
    assert "A - B = +0.5 ± 0 (2 seeds)" in lines[2]


def test_a_verdict_names_the_settings_of_its_files_that_are_not_the_papers():
    rows = docs(row("A", [0.75, 0.5], scan="average"), row("B", [0.25, 0.0], scan="average"))
    rows["exp"]["departures"] = {"dql.hidden": "hidden width 64"}
    verdict = judge(claim(A_OVER_B), rows)
    assert verdict.departures == ("hidden width 64",)
    assert "(run with settings not in the paper: hidden width 64)" in markdown_table([verdict])


def test_a_claim_is_judged_again_on_the_variant_of_its_experiment():
    """The same rule on the variant's rows: a claim that fails under the paper's protocol can hold under the
    variant (and the table says which is which); no variant file, or no variant named, gives no verdict."""
    paper = docs(row("A", [0.5, 0.5, 0.5], scan="average"), row("B", [0.5, 0.6, 0.4], scan="average"))
    variant = docs(row("A", [0.8, 0.7, 0.9], scan="average"), row("B", [0.2, 0.3, 0.1], scan="average"))
    both = {"exp": paper["exp"], "exp_variant": variant["exp"]}
    claims = [claim(A_OVER_B), claim(untestable="other data")]
    verdicts = judge_all(claims, both)
    on_variants = judge_variants(claims, both, {"exp": "exp_variant"})
    assert verdicts[0].verdict == NOT_REPRODUCED and on_variants[0].verdict == REPRODUCED
    assert on_variants[0].evidence[0].comparison.experiment == "exp_variant" and on_variants[1] is None
    assert judge_variants(claims, {"exp": paper["exp"]}, {"exp": "exp_variant"})[0] is None   # not run
    assert judge_variants(claims, both, {})[0] is None                                        # none named
    variant["exp"]["rows"].append(row("B_matched", [0.1, 0.2, 0.3], scan="average"))
    matched = judge_variants(claims, both, {"exp": "exp_variant"}, {"exp_variant": {"B": "B_matched"}})[0]
    assert [e.comparison.b[0] for e in matched.evidence] == ["B", "B_matched"] and matched.verdict == REPRODUCED
    lines = markdown_table(verdicts, on_variants).splitlines()
    assert "under the variant (not in the paper)" in lines[0] and lines[1].count("---") == 5
    assert lines[2].endswith("exp_variant): A - B = +0.6 ± 0.5 (3 seeds)<br>**reproduced** |")
    assert lines[3].endswith("| - |")


def test_every_named_variant_is_a_shipped_config_of_the_same_paper():
    from experiments.claims import VARIANTS
    from aodjax.config import load_config
    for paper_protocol, variant in VARIANTS.items():
        a = load_config(f"experiments/configs/{paper_protocol}.toml")["experiment"]
        b = load_config(f"experiments/configs/{variant}.toml")["experiment"]
        assert (a["paper"], a["runner"]) == (b["paper"], b["runner"]), variant
