"""The verdict rules of experiments/verdicts.py on hand-made results rows, one case per verdict and reason."""

import numpy as np
import pytest
from scipy import stats

from experiments.claims import CLAIMS
from experiments.verdicts import (INCONCLUSIVE, NOT_TESTABLE, OPPOSITE, REPRODUCED, Claim, Comparison, Reading,
                                  counts, judge, judge_all, judge_variants, markdown_table, select_row)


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


def test_an_interval_that_includes_0_is_inconclusive():
    verdict = judge(claim(A_OVER_B), docs(row("A", [0.5, 0.4, 0.6], scan="average"),
                                          row("B", [0.45, 0.5, 0.55], scan="average")))
    assert verdict.verdict == INCONCLUSIVE and verdict.reason.startswith("the interval includes the paper's bound")


def test_an_interval_wholly_on_the_other_side_is_the_opposite():
    lower = Comparison("exp", "AS", ("A", {}), ("B", {}), -1, {"scan": "average"})   # the paper: A < B
    verdict = judge(claim(lower), docs(row("A", [9.0, 10.0, 11.0], "AS", scan="average"),
                                       row("B", [5.0, 6.0, 6.5], "AS", scan="average")))
    assert verdict.verdict == OPPOSITE and verdict.reason.startswith("the interval lies on the other side")


def test_margins_read_not_worse_than_and_little_difference():
    """+1 with a margin m: A - B above -m (not worse by m or more); 0: |A - B| < m, and the opposite is a
    difference of m or more either way. Hand-made differences 0.01, 0.02, 0.03 (mean 0.02, half-width
    t(0.975, 2) * 0.01 / sqrt(3) = 0.0248): the interval is about (-0.005, 0.045)."""
    rows = docs(row("A", [0.51, 0.52, 0.53], scan="average"), row("B", [0.5, 0.5, 0.5], scan="average"))
    def verdict(direction, margin):
        return judge(claim(Comparison("exp", "SR", ("A", {}), ("B", {}), direction, {"scan": "average"},
                                      margin=margin)), rows).verdict
    assert verdict(+1, 0.0) == INCONCLUSIVE and verdict(+1, 0.01) == REPRODUCED
    assert verdict(-1, 0.0) == INCONCLUSIVE and verdict(-1, 0.05) == REPRODUCED
    assert verdict(0, 0.05) == REPRODUCED and verdict(0, 0.03) == INCONCLUSIVE
    far = docs(row("A", [0.61, 0.62, 0.63], scan="average"), row("B", [0.5, 0.5, 0.5], scan="average"))
    assert judge(claim(Comparison("exp", "SR", ("A", {}), ("B", {}), 0, {"scan": "average"}, margin=0.05)),
                 far).verdict == OPPOSITE
    with pytest.raises(ValueError, match="margin"):
        Comparison("exp", "SR", ("A", {}), ("B", {}), 0)


def test_every_comparison_must_hold():
    second = Comparison("exp", "SR", ("A", {}), ("C", {}), +1, {"scan": "average"})
    rows = docs(row("A", [0.6, 0.62, 0.61], scan="average"), row("B", [0.4, 0.41, 0.42], scan="average"),
                row("C", [0.6, 0.63, 0.6], scan="average"))
    verdict = judge(claim(A_OVER_B, second), rows)
    assert verdict.verdict == INCONCLUSIVE and "C" in verdict.reason and len(verdict.evidence) == 2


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
    assert len(CLAIMS) >= 20 and len({c.key for c in CLAIMS}) == len(CLAIMS)
    papers = [c.paper for c in CLAIMS]
    assert {p: papers.count(p) >= 4 for p in ("TAM", "history", "GERMS")} == {"TAM": True, "history": True,
                                                                             "GERMS": True}
    for c in CLAIMS:   # a claim is either judged from rows or says why this data cannot carry it
        assert bool(c.comparisons) != bool(c.untestable), c.key
        assert all(comparison.direction in (-1, 0, 1) for comparison in c.comparisons)


def test_markdown_table_has_one_row_per_claim_with_its_verdict():
    rows = docs(row("A", [0.75, 0.5], scan="average"), row("B", [0.25, 0.0], scan="average"))
    verdicts = [judge(claim(A_OVER_B), rows),
                judge(claim(untestable="other data"), {})]
    lines = markdown_table(verdicts).splitlines()
    assert len(lines) == 4 and "**reproduced**" in lines[2] and "**not testable on this data**: other data" in lines[3]
    assert "A - B = +0.5 ± 0 (2 seeds)" in lines[2]


def test_a_verdict_names_the_settings_of_its_files_that_are_not_the_papers():
    rows = docs(row("A", [0.75, 0.5], scan="average"), row("B", [0.25, 0.0], scan="average"))
    rows["exp"]["paper"] = "TAM"
    rows["exp"]["departures"] = {"hparams.epsilon": "epsilon 0.1"}           # one of TAM's protocol exceptions
    verdict = judge(claim(A_OVER_B), rows)
    assert verdict.departures == "run under the paper's protocol, except the departures its table's title lists"
    rows["exp"]["departures"]["agent.test_policy"] = "test rule argmax_no_undo"
    verdict = judge(claim(A_OVER_B), rows)
    assert "(run with settings not in the paper: test rule argmax_no_undo, and its table title's other" \
        in markdown_table([verdict])


def test_a_claim_on_a_reading_not_printed_says_so():
    """Four hand-made cases of a claim judged under its own reading (A) and the printed one (A_printed):
    both hold (reproduced), only the unprinted one (reproduced under D9 only), only the printed one
    (reproduced, saying which), neither (the claim's own verdict)."""
    def case(a, printed):
        rows = docs(row("A", a, scan="average"), row("A_printed", printed, scan="average"),
                    row("B", [0.5, 0.5, 0.5], scan="average"))
        printed_comparison = Comparison("exp", "SR", ("A_printed", {}), ("B", {}), +1, {"scan": "average"})
        c = Claim("c", "TAM", "Fig. 9", "A beats B", (A_OVER_B,),
                  reading=Reading("D9", "A read our way", "as printed", (printed_comparison,), printed=True))
        return judge(c, rows)
    high, level = [0.7, 0.72, 0.71], [0.45, 0.55, 0.5]
    both, only_ours, only_printed, neither = case(high, high), case(high, level), case(level, high), case(level, level)
    assert both.verdict == REPRODUCED and both.only_under is None and both.cell() == "**reproduced**"
    assert only_ours.verdict == REPRODUCED and only_ours.only_under == "D9"
    assert only_ours.cell().startswith("**reproduced under D9 only**: D9: it holds with A read our way, not as printed")
    assert only_printed.verdict == REPRODUCED and only_printed.only_under is None
    assert "it holds as printed (as printed), not with A read our way" in only_printed.reason
    assert neither.verdict == INCONCLUSIVE and neither.other.verdict == INCONCLUSIVE
    assert "under the other reading of D9 (as printed): A_printed > B" in markdown_table([only_ours])
    assert counts([both, only_ours, neither]) == ("3 claims: 2 reproduced (1 of them under a reading not printed in "
                                                  "the paper only), 1 inconclusive, 0 the opposite holds, 0 not "
                                                  "testable on this data")


def test_the_best_over_steps_a_gain_and_another_results_file():
    """best_up_to: per seed, the best value over the steps up to the bound; minus: per seed, the value at
    `where` less the value at `where` updated by `minus`; b_experiment: B read from another file, paired by
    seed."""
    curve = lambda method, values, **where: [row(method, [v], "acc", step=k, **where)  # noqa: E731
                                             for k, v in enumerate(values)]
    rows = docs(*curve("A", [0.1, 0.5, 0.3, 0.9]), *curve("B", [0.2, 0.4, 0.45, 0.2]))
    best = Comparison("exp", "acc", ("A", {}), ("B", {}), +1, best_up_to=2)         # 0.5 against 0.45
    assert judge(claim(best), rows).evidence[0].mean == pytest.approx(0.05)
    gain = Comparison("exp", "acc", ("A", {}), ("B", {}), +1, {"step": 3}, minus={"step": 0})   # 0.8 against 0.0
    assert judge(claim(gain), rows).evidence[0].mean == pytest.approx(0.8)
    two = {**docs(row("A", [0.5, 0.6, 0.7], scan="average")),
           **docs(row("A", [0.4, 0.6, 0.5], scan="average"), name="other")}
    across = Comparison("exp", "SR", ("A", {}), ("A", {}), 0, {"scan": "average"}, margin=0.5, b_experiment="other")
    verdict = judge(claim(across), two)
    assert verdict.verdict == REPRODUCED and verdict.evidence[0].mean == pytest.approx(0.1)
    assert "exp vs other" in across.label() and "within 0.5 of" in across.label()
    assert judge(claim(across), {"exp": two["exp"]}).reason == "results/other.json is missing"
    # files that ran on different data are not paired (a study left from earlier data); meta.json aside
    def on(doc, **files):
        return {**doc, "fingerprint": {"data": {"bundle": {"meta.json": "m", **files}}}}
    same = {"exp": on(two["exp"], **{"graph.npz": "1"}), "other": on(two["other"], **{"graph.npz": "1", "meta.json": "x"})}
    assert judge(claim(across), same).verdict == REPRODUCED
    other = {**same, "other": on(two["other"], **{"graph.npz": "2"})}
    verdict = judge(claim(across), other)
    assert verdict.verdict == NOT_TESTABLE and "exp and other ran on different data: not paired" in verdict.reason


def test_a_claim_is_judged_again_on_the_variant_of_its_experiment():
    """The same rule on the variant's rows: a claim that fails under the paper's protocol can hold under the
    variant (and the table says which is which); no variant file, or no variant named, gives no verdict."""
    paper = docs(row("A", [0.5, 0.5, 0.5], scan="average"), row("B", [0.5, 0.6, 0.4], scan="average"))
    variant = docs(row("A", [0.8, 0.7, 0.9], scan="average"), row("B", [0.2, 0.3, 0.1], scan="average"))
    both = {"exp": paper["exp"], "exp_variant": variant["exp"]}
    claims = [claim(A_OVER_B), claim(untestable="other data")]
    verdicts = judge_all(claims, both)
    on_variants = judge_variants(claims, both, {"exp": "exp_variant"})
    assert verdicts[0].verdict == INCONCLUSIVE and on_variants[0].verdict == REPRODUCED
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


def test_a_variant_moves_the_other_reading_and_skips_a_claim_on_a_file_without_variant():
    paper = docs(row("A", [0.5, 0.5, 0.5], scan="average"), row("A_printed", [0.5, 0.5, 0.5], scan="average"),
                 row("B", [0.5, 0.6, 0.4], scan="average"))
    variant = docs(row("A", [0.8, 0.7, 0.9], scan="average"), row("A_printed", [0.8, 0.7, 0.9], scan="average"),
                   row("B", [0.2, 0.3, 0.1], scan="average"))
    both = {"exp": paper["exp"], "exp_variant": variant["exp"], "other": paper["exp"]}
    printed = Comparison("exp", "SR", ("A_printed", {}), ("B", {}), +1, {"scan": "average"})
    with_reading = Claim("c", "TAM", "Fig. 9", "A beats B", (A_OVER_B,),
                         reading=Reading("D9", "ours", "as printed", (printed,), printed=True))
    across = claim(Comparison("exp", "SR", ("A", {}), ("A", {}), 0, {"scan": "average"}, margin=0.1,
                              b_experiment="other"))
    moved, skipped = judge_variants([with_reading, across], both, {"exp": "exp_variant"})
    assert moved.verdict == REPRODUCED and moved.other.evidence[0].comparison.experiment == "exp_variant"
    assert skipped is None                          # "other" has no variant: no verdict under the variant


def test_each_matched_floor_shares_its_variants_move_rule():
    """MATCHED_FLOORS pairs a variant with the floor of its test rule: Random_unvisited with history's
    argmax_unvisited, Random-new with GERMS' masked revisits (the floor draws from the same moves)."""
    from aodjax.config import load_config
    from experiments.claims import MATCHED_FLOORS
    rule = {"Random_unvisited": ("agent", "test_policy", "argmax_unvisited"),
            "Random-new": ("dql", "revisits", "masked")}
    for variant, floors in MATCHED_FLOORS.items():
        cfg = load_config(f"experiments/configs/{variant}.toml")
        for matched in floors.values():
            table, key, value = rule[matched]
            assert cfg[table][key] == value, (variant, matched)
