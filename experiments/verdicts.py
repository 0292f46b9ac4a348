""""What reproduces": one verdict per claim of the three papers, computed from the results rows by rule.

A claim is one or more comparisons, each "method A minus method B on one metric, in the paper's
direction", read from a results file's rows (results/<experiment>.json, docs/results.md). Each
comparison is a paired difference over the seeds (seed i of A against seed i of B; a deterministic
method with one value is a constant), with the mean and half-width of its 95% Student-t interval
(aodjax.results.paired_difference). The paper's direction is A > B (+1), A < B (-1), or little difference
(0); a margin m > 0 reads +1 as "A not below B by m or more", -1 as "A not above B by m or more" and 0 as
"|A - B| < m". The verdict (docs/decisions.md D6):

- "reproduced": every comparison's interval lies on the paper's side (+1: above -m; -1: below m; 0:
  inside (-m, m));
- "the opposite holds": some comparison's interval lies wholly on the other side (+1: below -m; -1:
  above m; 0: outside (-m, m));
- "inconclusive": otherwise (some interval straddles the paper's bound);
- "not testable on this data": the claim needs what this data does not have (the reason is the claim's
  own), or a results file or row is missing, or a comparison has fewer than 2 paired seeds, or its two
  files ran on different data (a study left from earlier data).

A claim whose comparisons rest on a reading of a passage the paper leaves open (Reading,
docs/decisions.md) is judged again under the other reading; one that holds only under the reading not
printed in the paper is "reproduced under D3.5 only", say.

Everything here is a pure function of the rows; the report (experiments/report.py) prints the table.
"""

from __future__ import annotations

import dataclasses
import math
from typing import Mapping, Sequence

import numpy as np

from aodjax.results import paired_difference
from experiments.cache_key import read_other_data
from experiments.departures import PROTOCOL_EXCEPTIONS, doc_labels

REPRODUCED, INCONCLUSIVE, OPPOSITE, NOT_TESTABLE = ("reproduced", "inconclusive", "the opposite holds",
                                                    "not testable on this data")
VERDICTS = (REPRODUCED, INCONCLUSIVE, OPPOSITE, NOT_TESTABLE)
ROW_STATISTICS = ("mean", "ci95", "n", "per_seed")
HOLDS = "every interval lies on the paper's side"


@dataclasses.dataclass(frozen=True)
class Comparison:
    """A - B on `metric` in results/<experiment>.json; the paper says it is > 0 (direction +1), < 0 (-1) or
    near 0 (0), within `margin` (module docstring).

    a, b: (method, {key: value}) selecting exactly one row each with `where` (keys common to both);
    b_experiment: B's results file where it is another one (its seeds paired with A's by position).
    missing_as: the value of a seed whose statistic is not a number (e.g. steps_to_accuracy of a seed that
    never reaches the level: the horizon + 1, a censored count); None drops the pair.
    best_up_to: each side is, per seed, its best value over the rows of every `step` up to this one.
    minus: each side is, per seed, its row at `where` minus its row at `where` updated by `minus` (a gain)."""
    experiment: str
    metric: str
    a: tuple[str, Mapping]
    b: tuple[str, Mapping]
    direction: int
    where: Mapping = dataclasses.field(default_factory=dict)
    missing_as: float | None = None
    margin: float = 0.0
    b_experiment: str | None = None
    best_up_to: int | None = None
    minus: Mapping | None = None

    def __post_init__(self):
        if self.direction not in (-1, 0, 1) or self.margin < 0 or (self.direction == 0 and self.margin == 0):
            raise ValueError(f"direction {self.direction} with margin {self.margin}: direction is -1, 0 or +1, "
                             "the margin >= 0, and > 0 for 0 (little difference)")

    def label(self) -> str:
        def side(method, extra):
            return method + "".join(f" {k}={v}" for k, v in extra.items())
        where = ", ".join([f"{k}={v}" for k, v in self.where.items()]
                          + ([f"best over step <= {self.best_up_to}"] if self.best_up_to is not None else [])
                          + ([f"minus at {', '.join(f'{k}={v}' for k, v in self.minus.items())}"]
                             if self.minus else []))
        a, b, m = side(*self.a), side(*self.b), f"{self.margin:g}"
        relation = ({1: f"{a} > {b}", -1: f"{a} < {b}"} if not self.margin else
                    {1: f"{a} > {b} - {m}", -1: f"{a} < {b} + {m}", 0: f"{a} within {m} of {b}"})[self.direction]
        files = self.experiment + (f" vs {self.b_experiment}" if self.b_experiment else "")
        return f"{relation} ({self.metric}{', ' + where if where else ''}; {files})"


@dataclasses.dataclass(frozen=True)
class Reading:
    """The claim under the other reading of a passage the paper leaves open (docs/decisions.md `decision`):
    `comparisons` are the claim's under it; `printed`: whether that other reading is the paper as printed
    (then the claim's own reading is not)."""
    decision: str          # "D3.5"
    own: str               # the reading of the claim's comparisons, in words
    other: str             # the other reading, in words
    comparisons: tuple["Comparison", ...]
    printed: bool


@dataclasses.dataclass(frozen=True)
class Claim:
    key: str
    paper: str            # "TAM" | "history" | "GERMS"
    source: str           # where the paper says it ("Table 3", "Sec. 4.2, conclusion 3", ...)
    statement: str        # the paper's statement, shortened
    comparisons: tuple[Comparison, ...] = ()
    untestable: str | None = None    # why this data cannot carry the claim (then no comparisons)
    reading: Reading | None = None   # judged again under the other reading (module docstring)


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

    def holds(self) -> bool:           # the interval lies on the paper's side of its bound
        c = self.comparison
        return {1: self.low > -c.margin, -1: self.high < c.margin,
                0: -c.margin < self.low and self.high < c.margin}[c.direction]

    def opposite(self) -> bool:        # the interval lies wholly on the other side
        c = self.comparison
        return {1: self.high < -c.margin, -1: self.low > c.margin,
                0: self.low >= c.margin or self.high <= -c.margin}[c.direction]

    def text(self) -> str:
        return f"{self.comparison.label()}: A - B = {self.mean:+.3g} ± {self.half:.2g} ({self.pairs} seeds)"


@dataclasses.dataclass(frozen=True)
class Verdict:
    claim: Claim
    verdict: str
    reason: str
    evidence: tuple[Evidence, ...] = ()
    departures: str = ""               # the departures of the files read, in brief (_departure_note)
    other: "Verdict | None" = None     # the claim under its other reading (Claim.reading)
    only_under: str | None = None      # reproduced only under this reading not printed in the paper ("D3.5")

    def cell(self) -> str:
        name = f"{self.verdict} under {self.only_under} only" if self.only_under else self.verdict
        return f"**{name}**" + ("" if self.reason == HOLDS else f": {self.reason}")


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


def _side(rows: Sequence[dict], method: str, c: Comparison, where: Mapping) -> np.ndarray:
    """One side's per-seed values (Comparison: a plain row, the best over steps, or a gain)."""
    if c.minus:
        start = per_seed(select_row(rows, method, c.metric, {**where, **c.minus}), c.missing_as)
        end = per_seed(select_row(rows, method, c.metric, where), c.missing_as)
        return np.subtract(*np.broadcast_arrays(end, start))
    if c.best_up_to is None:
        return per_seed(select_row(rows, method, c.metric, where), c.missing_as)
    steps = sorted({r["step"] for r in rows if r.get("method") == method and r.get("metric") == c.metric
                    and isinstance(r.get("step"), int) and r["step"] <= c.best_up_to
                    and all(r.get(k) == v for k, v in where.items())})
    if not steps:
        raise MissingRow(f"no row {method} {c.metric} {dict(where)} with a step <= {c.best_up_to}")
    curves = np.broadcast_arrays(*[per_seed(select_row(rows, method, c.metric, {**where, "step": s}), c.missing_as)
                                   for s in steps])
    return np.max(curves, axis=0)


def paired_evidence(comparison: Comparison, docs: Mapping[str, dict]) -> Evidence | str:
    """The paired difference of one comparison, or the reason it cannot be computed."""
    sides = []
    for (method, extra), experiment in ((comparison.a, comparison.experiment),
                                        (comparison.b, comparison.b_experiment or comparison.experiment)):
        doc = docs.get(experiment)
        if doc is None:
            raise MissingRow(f"results/{experiment}.json is missing")
        sides.append(_side(doc.get("rows", []), method, comparison, {**comparison.where, **extra}))
    b_experiment = comparison.b_experiment or comparison.experiment
    if read_other_data(docs[comparison.experiment], docs[b_experiment]):
        return f"{comparison.experiment} and {b_experiment} ran on different data: not paired"
    a, b = sides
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


def _files_read(comparisons: Sequence[Comparison]) -> list[str]:
    return list(dict.fromkeys(e for c in comparisons for e in (c.experiment, c.b_experiment) if e))


def _departure_note(labels: dict, paper: str) -> str:
    """The departures of the files a verdict reads, in brief: those beyond the paper's protocol exceptions
    by their labels, the exceptions (every run of the paper makes them here) by a pointer to the titles."""
    own = [label for setting, label in labels.items() if setting not in PROTOCOL_EXCEPTIONS.get(paper, ())]
    if own:
        return "run with settings not in the paper: " + "; ".join(own) + ", and its table title's other departures"
    return "run under the paper's protocol, except the departures its table's title lists" if labels else ""


def _judge_comparisons(claim: Claim, comparisons: Sequence[Comparison], docs: Mapping[str, dict]) -> Verdict:
    evidence = []
    for comparison in comparisons:
        try:
            found = paired_evidence(comparison, docs)
        except MissingRow as e:
            return Verdict(claim, NOT_TESTABLE, str(e), tuple(evidence))
        if isinstance(found, str):
            return Verdict(claim, NOT_TESTABLE, f"{comparison.label()}: {found}", tuple(evidence))
        evidence.append(found)
    labels = {}
    for experiment in _files_read(comparisons):
        labels.update(doc_labels(docs[experiment]) or {})
    departures = _departure_note(labels, claim.paper)
    failing = [e for e in evidence if not e.holds()]
    if not failing:
        return Verdict(claim, REPRODUCED, HOLDS, tuple(evidence), departures)
    opposite = [e for e in failing if e.opposite()]
    if opposite:
        return Verdict(claim, OPPOSITE, f"the interval lies on the other side: {opposite[0].comparison.label()}",
                       tuple(evidence), departures)
    return Verdict(claim, INCONCLUSIVE, f"the interval includes the paper's bound: {failing[0].comparison.label()}",
                   tuple(evidence), departures)


def judge(claim: Claim, docs: Mapping[str, dict]) -> Verdict:
    """The verdict of one claim from the results documents {experiment: doc} (module docstring)."""
    if claim.untestable:
        return Verdict(claim, NOT_TESTABLE, claim.untestable)
    own = _judge_comparisons(claim, claim.comparisons, docs)
    reading = claim.reading
    if reading is None:
        return own
    other = _judge_comparisons(claim, reading.comparisons, docs)
    printed, unprinted = (other, own) if reading.printed else (own, other)
    printed_name, unprinted_name = (reading.other, reading.own) if reading.printed else (reading.own, reading.other)
    if printed.verdict == REPRODUCED and unprinted.verdict != REPRODUCED:
        why = f"{reading.decision}: it holds as printed ({printed_name}), not with {unprinted_name}: {unprinted.reason}"
        return dataclasses.replace(own, verdict=REPRODUCED, reason=why, other=other)
    if printed.verdict != REPRODUCED and unprinted.verdict == REPRODUCED:
        why = (f"{reading.decision}: it holds with {unprinted_name}, not as printed ({printed_name}): "
               + (printed.reason if printed.verdict != NOT_TESTABLE else f"not run ({printed.reason})"))
        return dataclasses.replace(own, verdict=REPRODUCED, reason=why, other=other, only_under=reading.decision)
    return dataclasses.replace(own, other=other)


def judge_all(claims: Sequence[Claim], docs: Mapping[str, dict]) -> list[Verdict]:
    return [judge(claim, docs) for claim in claims]


def _moved(comparisons: Sequence[Comparison], variants: Mapping[str, str],
           matched_floors: Mapping[str, Mapping[str, str]]) -> tuple[Comparison, ...]:
    out = []
    for c in comparisons:
        moved = dataclasses.replace(c, experiment=variants[c.experiment],
                                    b_experiment=c.b_experiment and variants[c.b_experiment])
        out.append(moved)
        matched = matched_floors.get(moved.experiment, {}).get(c.b[0])
        if matched:
            out.append(dataclasses.replace(moved, b=(matched, c.b[1])))
    return tuple(out)


def on_variant(claim: Claim, variants: Mapping[str, str],
               matched_floors: Mapping[str, Mapping[str, str]] | None = None) -> Claim | None:
    """The claim with every comparison (its other reading's too) read from the variant of its experiment
    (variants: paper-protocol experiment -> the experiment of its named variant); None where one has no
    variant. A comparison against a floor that the variant matches to its test rule (matched_floors:
    variant -> {floor: matched floor}) is followed by the same comparison against the matched floor."""
    every = claim.comparisons + (claim.reading.comparisons if claim.reading else ())
    if claim.untestable or not all(e in variants for e in _files_read(every)):
        return None
    floors = matched_floors or {}
    reading = claim.reading and dataclasses.replace(
        claim.reading, comparisons=_moved(claim.reading.comparisons, variants, floors))
    return dataclasses.replace(claim, comparisons=_moved(claim.comparisons, variants, floors), reading=reading)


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


def counts(verdicts: Sequence[Verdict]) -> str:
    """"N claims: a reproduced (b of them under a reading not printed in the paper only), c inconclusive, ..."."""
    parts = []
    for name in VERDICTS:
        n = sum(v.verdict == name for v in verdicts)
        only = sum(v.verdict == name and bool(v.only_under) for v in verdicts)
        parts.append(f"{n} {name}" + (f" ({only} of them under a reading not printed in the paper only)" if only else ""))
    return f"{len(verdicts)} claims: " + ", ".join(parts)


def _evidence_lines(v: Verdict) -> list[str]:
    lines = [e.text() for e in v.evidence]
    if v.other is not None:
        reading = v.claim.reading
        lines.append(f"under the other reading of {reading.decision} ({reading.other}): "
                     + ("; ".join(e.text() for e in v.other.evidence) or v.other.reason))
    return lines


def markdown_table(verdicts: Sequence[Verdict], variant_verdicts: Sequence[Verdict | None] | None = None) -> str:
    """One row per claim: paper, where it says so, the statement, our evidence, the verdict and its reason;
    with variant_verdicts, a last column with the same rule on the named variants (not in the paper)."""
    header = "| paper | claim (where) | our evidence: paired difference A - B, 95% interval | verdict |"
    lines = [header + (" under the variant (not in the paper): evidence and verdict |" if variant_verdicts else ""),
             "|---|---|---|---|" + ("---|" if variant_verdicts else "")]
    for i, v in enumerate(verdicts):
        evidence = "<br>".join(_evidence_lines(v)) or "-"
        if v.departures:
            evidence += f"<br>({v.departures})"
        line = f"| {v.claim.paper} | {v.claim.statement} ({v.claim.source}) | {evidence} | {v.cell()} |"
        if variant_verdicts:
            w = variant_verdicts[i]
            line += " - |" if w is None else " " + "<br>".join(_evidence_lines(w) + [w.cell()]) + " |"
        lines.append(line)
    return "\n".join(lines)
