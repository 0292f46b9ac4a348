""""What reproduces": one verdict per claim of the three papers, computed from the results rows by rule.

A claim is one or more comparisons, each "method A minus method B on one metric, in the paper's
direction", read from a results file's rows (results/<experiment>.json, docs/results.md). Each
comparison is a paired difference over the seeds (seed i of A against seed i of B; a deterministic
method with one value is a constant), with the mean and half-width of its 95% Student-t interval
(aodjax.results.paired_difference). The verdict (docs/decisions.md D6):

- "reproduced": every comparison's interval excludes 0 on the paper's side;
- "not reproduced": some comparison's interval includes 0, or excludes it on the other side;
- "not testable on this data": the claim needs what this data does not have (the reason is the claim's
  own), or a results file or row is missing, or a comparison has fewer than 2 paired seeds.

Everything here is a pure function of the rows; the report (experiments/report.py) prints the table.
"""

from __future__ import annotations

import dataclasses
import math
from typing import Mapping, Sequence

import numpy as np

from aodjax.results import paired_difference

REPRODUCED, NOT_REPRODUCED, NOT_TESTABLE = "reproduced", "not reproduced", "not testable on this data"
VERDICTS = (REPRODUCED, NOT_REPRODUCED, NOT_TESTABLE)
ROW_STATISTICS = ("mean", "ci95", "n", "per_seed")


@dataclasses.dataclass(frozen=True)
class Comparison:
    """A - B on `metric` in results/<experiment>.json; the paper says it is > 0 (direction +1) or < 0 (-1).

    a, b: (method, {key: value}) selecting exactly one row each with `where` (keys common to both).
    missing_as: the value of a seed whose statistic is not a number (e.g. steps_to_accuracy of a seed that
    never reaches the level: the horizon + 1, a censored count); None drops the pair."""
    experiment: str
    metric: str
    a: tuple[str, Mapping]
    b: tuple[str, Mapping]
    direction: int
    where: Mapping = dataclasses.field(default_factory=dict)
    missing_as: float | None = None

    def label(self) -> str:
        def side(method, extra):
            return method + "".join(f" {k}={v}" for k, v in extra.items())
        where = ", ".join(f"{k}={v}" for k, v in self.where.items())
        return (f"{side(*self.a)} {'>' if self.direction > 0 else '<'} {side(*self.b)} ({self.metric}"
                f"{', ' + where if where else ''}; {self.experiment})")


@dataclasses.dataclass(frozen=True)
class Claim:
    key: str
    paper: str            # "TAM" | "history" | "GERMS"
    source: str           # where the paper says it ("Table 3", "Sec. 4.2, conclusion 3", ...)
    statement: str        # the paper's statement, shortened
    comparisons: tuple[Comparison, ...] = ()
    untestable: str | None = None    # why this data cannot carry the claim (then no comparisons)


@dataclasses.dataclass(frozen=True)
class Evidence:
    comparison: Comparison
    mean: float           # mean of the paired differences A - B
    half: float           # half-width of its 95% interval
    pairs: int

    @property
    def low(self) -> float:
        return self.mean - self.half

    @property
    def high(self) -> float:
        return self.mean + self.half

    def holds(self) -> bool:           # the interval excludes 0 on the paper's side
        return self.low > 0 if self.comparison.direction > 0 else self.high < 0

    def opposite(self) -> bool:        # the interval excludes 0 on the other side
        return self.high < 0 if self.comparison.direction > 0 else self.low > 0

    def text(self) -> str:
        return f"{self.comparison.label()}: A - B = {self.mean:+.3g} ± {self.half:.2g} ({self.pairs} seeds)"


@dataclasses.dataclass(frozen=True)
class Verdict:
    claim: Claim
    verdict: str
    reason: str
    evidence: tuple[Evidence, ...] = ()
    departures: tuple[str, ...] = ()   # labels of the settings of the files read that are not the paper's


class MissingRow(LookupError):
    """A results file or row a comparison needs is not there (the claim is then not testable)."""


def select_row(rows: Sequence[dict], method: str, metric: str, where: Mapping) -> dict:
    """The one row of `method` and `metric` whose keys equal `where`; among several matches the one with
    the fewest other keys (e.g. a scan's row over its per-step rows). MissingRow if none; ValueError if
    still ambiguous (the claim must name more keys)."""
    matches = [r for r in rows if r.get("method") == method and r.get("metric") == metric
               and all(r.get(k) == v for k, v in where.items())]
    if not matches:
        raise MissingRow(f"no row {method} {metric} {dict(where)}")
    fewest = min(len(r) for r in matches)
    matches = [r for r in matches if len(r) == fewest]
    if len(matches) > 1:
        extra = sorted({k for r in matches for k in r if k not in where and k not in ROW_STATISTICS
                        and k not in ("method", "metric")})
        raise ValueError(f"{len(matches)} rows {method} {metric} {dict(where)}: name one of {extra}")
    return matches[0]


def per_seed(row: dict, missing_as: float | None) -> np.ndarray:
    values = np.asarray([math.nan if v is None else v for v in row.get("per_seed", [])], np.float64)
    if missing_as is not None:
        values = np.where(np.isfinite(values), values, missing_as)
    return values


def paired_evidence(comparison: Comparison, docs: Mapping[str, dict]) -> Evidence | str:
    """The paired difference of one comparison, or the reason it cannot be computed."""
    doc = docs.get(comparison.experiment)
    if doc is None:
        raise MissingRow(f"results/{comparison.experiment}.json is missing")
    (method_a, where_a), (method_b, where_b) = comparison.a, comparison.b
    rows = doc.get("rows", [])
    a = per_seed(select_row(rows, method_a, comparison.metric, {**comparison.where, **where_a}), comparison.missing_as)
    b = per_seed(select_row(rows, method_b, comparison.metric, {**comparison.where, **where_b}), comparison.missing_as)
    if a.size == 1 and b.size == 1:               # both deterministic: an exact difference
        difference = float(a[0] - b[0])
        return Evidence(comparison, difference, 0.0, 1) if math.isfinite(difference) else "no value"
    if a.size != b.size and 1 not in (a.size, b.size):
        return f"{a.size} seeds against {b.size}: not paired"
    a, b = np.broadcast_arrays(a, b)              # a constant side stands against each of the other's seeds
    mean, half, pairs = paired_difference(a, b)
    if pairs < 2:
        return f"{pairs} paired seed(s)"
    return Evidence(comparison, mean, half, pairs)


def judge(claim: Claim, docs: Mapping[str, dict]) -> Verdict:
    """The verdict of one claim from the results documents {experiment: doc} (module docstring)."""
    if claim.untestable:
        return Verdict(claim, NOT_TESTABLE, claim.untestable)
    evidence = []
    for comparison in claim.comparisons:
        try:
            found = paired_evidence(comparison, docs)
        except MissingRow as e:
            return Verdict(claim, NOT_TESTABLE, str(e), tuple(evidence))
        if isinstance(found, str):
            return Verdict(claim, NOT_TESTABLE, f"{comparison.label()}: {found}", tuple(evidence))
        evidence.append(found)
    evidence = tuple(evidence)
    departures = tuple(dict.fromkeys(label for e in evidence for label in
                                     (docs[e.comparison.experiment].get("departures") or {}).values()))
    failing = [e for e in evidence if not e.holds()]
    if not failing:
        return Verdict(claim, REPRODUCED, "every interval excludes 0 in the paper's direction", evidence, departures)
    worst = next((e for e in failing if e.opposite()), failing[0])
    why = "the opposite holds" if worst.opposite() else "the interval includes 0"
    return Verdict(claim, NOT_REPRODUCED, f"{why}: {worst.comparison.label()}", evidence, departures)


def judge_all(claims: Sequence[Claim], docs: Mapping[str, dict]) -> list[Verdict]:
    return [judge(claim, docs) for claim in claims]


def on_variant(claim: Claim, variants: Mapping[str, str],
               matched_floors: Mapping[str, Mapping[str, str]] | None = None) -> Claim | None:
    """The claim with every comparison read from the variant of its experiment (variants: paper-protocol
    experiment -> the experiment of its named variant); None where one has no variant. A comparison against
    a floor that the variant matches to its test rule (matched_floors: variant -> {floor: matched floor})
    is followed by the same comparison against the matched floor."""
    if claim.untestable or not all(c.experiment in variants for c in claim.comparisons):
        return None
    comparisons = []
    for c in claim.comparisons:
        moved = dataclasses.replace(c, experiment=variants[c.experiment])
        comparisons.append(moved)
        matched = (matched_floors or {}).get(moved.experiment, {}).get(c.b[0])
        if matched:
            comparisons.append(dataclasses.replace(moved, b=(matched, c.b[1])))
    return dataclasses.replace(claim, comparisons=tuple(comparisons))


def judge_variants(claims: Sequence[Claim], docs: Mapping[str, dict], variants: Mapping[str, str],
                   matched_floors: Mapping[str, Mapping[str, str]] | None = None) -> list[Verdict | None]:
    """Each claim judged by the same rule on the variants' results (on_variant; None: no variant, or its
    results are missing)."""
    out = []
    for claim in claims:
        moved = on_variant(claim, variants, matched_floors)
        verdict = None if moved is None else judge(moved, docs)
        out.append(None if verdict is None or (verdict.verdict == NOT_TESTABLE and not verdict.evidence)
                   else verdict)
    return out


def _verdict_cell(v: Verdict) -> str:
    return f"**{v.verdict}**" + ("" if v.verdict == REPRODUCED else f": {v.reason}")


def markdown_table(verdicts: Sequence[Verdict], variant_verdicts: Sequence[Verdict | None] | None = None) -> str:
    """One row per claim: paper, where it says so, the statement, our evidence, the verdict and its reason;
    with variant_verdicts, a last column with the same rule on the named variants (not in the paper)."""
    header = "| paper | claim (where) | our evidence: paired difference A - B, 95% interval | verdict |"
    lines = [header + (" under the variant (not in the paper): evidence and verdict |" if variant_verdicts else ""),
             "|---|---|---|---|" + ("---|" if variant_verdicts else "")]
    for i, v in enumerate(verdicts):
        evidence = "<br>".join(e.text() for e in v.evidence) or "-"
        if v.departures:
            evidence += "<br>(run with settings not in the paper: " + "; ".join(v.departures) + ")"
        line = f"| {v.claim.paper} | {v.claim.statement} ({v.claim.source}) | {evidence} | {_verdict_cell(v)} |"
        if variant_verdicts:
            w = variant_verdicts[i]
            line += " - |" if w is None else \
                " " + "<br>".join([e.text() for e in w.evidence] + [_verdict_cell(w)]) + " |"
        lines.append(line)
    return "\n".join(lines)
