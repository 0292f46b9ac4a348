"""No unbacked measurement in the prose: README.md, docs/*.md and the docstrings and comments of the
project's code give no test count, time, percentage, approximate figure or "measured:" claim unless the
sentence names the results file a project command writes it into (results/*.json, bench.json, a bundle's
meta.json). An approximate figure ("about 4 minutes") is copied from no file, so nothing backs it. Budgets
(targets, not measurements) may name times; 95% is the intervals' level."""

import ast
import io
import re
import tokenize
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
KINDS = {
    "test count": re.compile(r"\b\d[\d,]*\s+(?:tests?|test cases)\s+(?:pass|passed|run|ran|collected|took)\b"
                             r"|\b\d[\d,]*\s+(?:passed|failed|skipped)\b"),
    "time": re.compile(r"\b\d+(?:[.,]\d+)*\s?-?\s?(?:CPU[- ])?(?:minutes?|mins?|seconds?|secs?|hours?|hrs?|ms)\b"
                       r"(?![ -]load)|\b\d+(?:[.,]\d+)*\s?(?:CPU-s|s wall|s CPU)\b"),
    "percentage": re.compile(r"(?<![\d.])(?!95\s?%)\d+(?:\.\d+)?\s?%"),
    "approximate figure": re.compile(r"(?:~|≈|\babout|\baround|\broughly|\bmedian|\blongest|\bon average)\s?\d"),
    "measurement": re.compile(r"\bmeasured\s*:"),
}
BACKED = re.compile(r"results/[\w.*/-]+\.(?:json|md)|bench\.json|meta\.json")
BUDGET = re.compile(r"\bbudget", re.IGNORECASE)


def unbacked(text: str) -> list[str]:
    """The sentences of `text` that state a measurement of KINDS without naming where it is recorded."""
    found = []
    for sentence in re.split(r"(?<=[.!?])\s+(?=[A-Z`(\"*])", re.sub(r"\s+", " ", text)):
        backed = BACKED.search(sentence)
        for kind, pattern in KINDS.items():
            if backed and kind != "approximate figure" or kind == "time" and BUDGET.search(sentence):
                continue
            if pattern.search(sentence):
                found.append(f"{kind} {pattern.search(sentence).group(0)!r}: {sentence[:160]}")
    return found


def python_prose(path: Path) -> list[str]:
    """The docstrings of a source file, and its comments, consecutive comment lines joined."""
    source = path.read_text()
    texts = [ast.get_docstring(node, clean=False) for node in ast.walk(ast.parse(source))
             if isinstance(node, (ast.Module, ast.ClassDef, ast.FunctionDef, ast.AsyncFunctionDef))]
    blocks, last_line = [], None
    for token in tokenize.generate_tokens(io.StringIO(source).readline):
        if token.type == tokenize.COMMENT:
            if last_line is not None and token.start[0] == last_line + 1:
                blocks[-1] += " " + token.string.lstrip("# ")
            else:
                blocks.append(token.string.lstrip("# "))
            last_line = token.start[0]
    return [t for t in texts if t] + blocks


DOCS = [ROOT / "README.md", *sorted((ROOT / "docs").glob("*.md"))]
SOURCES = sorted(f for d in ("aodjax", "precompute", "experiments") for f in (ROOT / d).rglob("*.py"))


@pytest.mark.parametrize("path", DOCS, ids=lambda p: p.name)
def test_the_docs_state_no_unbacked_measurement(path):
    assert unbacked(path.read_text()) == []


def test_docstrings_and_comments_state_no_unbacked_measurement():
    found = [f"{path.relative_to(ROOT)}: {hit}" for path in SOURCES for text in python_prose(path)
             for hit in unbacked(text)]
    assert found == []


def test_the_check_finds_each_kind_and_lets_a_named_results_file_or_a_budget_pass():
    for claim in ("The suite: 612 tests pass.", "Precompute takes about 4 CPU-minutes.", "It ran 234 CPU-seconds.",
                  "Shortest walks: median 4 moves.", "P ~ 6% of N K.", "(measured: other values on 2 devices)",
                  "A bench of 3.5 s wall.", "It trains in about 4 CPU-minutes; meta.json records its accuracy."):
        assert unbacked(claim), claim
    for fine in ("SR and its 95% interval.", "Fig. 8 tests every 465 learning steps.",
                 "Its time is in results/bench.json: 885 s.", "The budget is 10 minutes on 2 cores.",
                 "The machine's 1-, 5- and 15-minute load averages.", "Eq. 10, second term."):
        assert unbacked(fine) == [], fine
