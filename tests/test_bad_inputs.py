"""The bad-input matrix: every case runs the `aodjax` command in-process on a tiny fixture and must end in
exit status 2 with one line on stderr naming the file or key at fault, leaving every earlier output
(results, a merged file, a report) exactly as it was."""

import json
from pathlib import Path

import pytest

from aodjax.results import row, write_experiment
from experiments import cli

GOOD_CONFIG = ('[experiment]\nname = "toy"\npaper = "TAM"\nrunner = "table3"\n[run]\nseeds = 3\n'
               '[data]\nbundle = "{bundle}"\n')


def run_cli(argv, capsys) -> str:
    code = cli.main([str(a) for a in argv])
    lines = [line for line in capsys.readouterr().err.replace("\r", "\n").splitlines()
             if line.strip() and "%|" not in line]          # progress bars aside
    assert code == 2, lines
    assert len(lines) == 1 and lines[0].startswith("aodjax "), lines
    return lines[0]


# --------------------------------------------------------------------------- configs and CLI flags
CONFIG_CASES = {
    "not TOML": ("[experiment\n", "not valid TOML"),
    "binary file": (b"\xff\xfe\x00", "not UTF-8"),
    "no [experiment]": ('[run]\nseeds = 2\n', "[experiment]"),
    "unknown paper": (GOOD_CONFIG.replace('"TAM"', '"DQN"'), "paper"),
    "unknown runner": (GOOD_CONFIG.replace('"table3"', '"table99"'), "runner"),
    "unknown [run] key": (GOOD_CONFIG.replace("seeds = 3", "sedes = 3"), "sedes"),
    "seeds = 0": (GOOD_CONFIG.replace("seeds = 3", "seeds = 0"), "seeds"),
    "seeds = true": (GOOD_CONFIG.replace("seeds = 3", "seeds = true"), "seeds"),
    "base_seed as text": (GOOD_CONFIG.replace("seeds = 3", 'seeds = 3\nbase_seed = "zero"'), "base_seed"),
    "checkpoint_every = 0": (GOOD_CONFIG.replace("seeds = 3", "seeds = 3\ncheckpoint_every = 0"), "checkpoint_every"),
}


@pytest.mark.parametrize("case", CONFIG_CASES)
def test_bad_config(tmp_path, capsys, case):
    text, named = CONFIG_CASES[case]
    config = tmp_path / "exp.toml"
    config.write_bytes(text if isinstance(text, bytes) else text.format(bundle=tmp_path).encode())
    err = run_cli(["train", config, "--out", tmp_path / "results", "--checkpoints", tmp_path / "ck"], capsys)
    assert named in err and "exp.toml" in err
    assert not (tmp_path / "results" / "toy.json").exists() and not (tmp_path / "ck").exists()


FLAG_CASES = {
    "--seeds 0": (["train", "--seeds", "0"], "--seeds 0"),
    "--slice beyond the seeds": (["sweep", "--slice", "4/5"], "--slice 4/5"),
    "--slice not i/n": (["sweep", "--slice", "a/b"], "--slice"),
    "--slice i >= n": (["sweep", "--slice", "3/3"], "--slice"),
    "missing config": (["train"], "no such config file"),
}


@pytest.mark.parametrize("case", FLAG_CASES)
def test_bad_flag_before_any_work(tmp_path, capsys, case):
    """Refused before any data is read or built: the config's bundle does not even exist."""
    argv, named = FLAG_CASES[case]
    config = tmp_path / ("exp.toml" if case != "missing config" else "absent.toml")
    if case != "missing config":
        config.write_text(GOOD_CONFIG.format(bundle=tmp_path / "no-bundle"))
    err = run_cli([argv[0], config, *argv[1:], "--out", tmp_path / "results", "--checkpoints", tmp_path / "ck"],
                  capsys)
    assert named in err
    assert sorted(p.name for p in tmp_path.iterdir()) == ([] if case == "missing config" else ["exp.toml"])


# ----------------------------------------------------------------------------------- merge, report
def _slice(folder, index, count, values, **extra):
    return write_experiment(f"toy.slice-{index}-of-{count}", {"paper": "TAM", "seeds": len(values),
                            "rows": [row("TAM", "SR", values, scan="average")], **extra}, folder)


MERGE_CASES = {
    "the same slice twice": (lambda f: [_slice(f, 0, 2, [0.5]), _slice(f, 0, 2, [0.5]), _slice(f, 1, 2, [0.7])],
                             "given twice"),
    "overlapping slicings": (lambda f: [_slice(f, 0, 2, [0.5]), _slice(f / "b", 0, 3, [0.5])], "in 3 parts"),
    "an incomplete set": (lambda f: [_slice(f, 0, 3, [0.5]), _slice(f, 2, 3, [0.7])], "slice 1/3"),
    "slices of different runs": (lambda f: [_slice(f, 0, 2, [0.5], fingerprint={"lr": 0.1}),
                                            _slice(f, 1, 2, [0.7], fingerprint={"lr": 0.5})], "fingerprint"),
    "a truncated file": (lambda f: [_slice(f, 0, 2, [0.5]), _truncate(_slice(f, 1, 2, [0.7]))], "slice-1-of-2"),
    "not a results file": (lambda f: [_slice(f, 0, 2, [0.5]), _write(f / "x.json", "[1, 2]")], "x.json"),
    "not a slice": (lambda f: [_write(f / "toy.json", json.dumps({"experiment": "toy", "rows": []}))], "toy.json"),
    "binary file": (lambda f: [_slice(f, 0, 2, [0.5]), _write(f / "y.json", b"\x89PNG")], "y.json"),
    "a row without per_seed": (lambda f: [_slice(f, 0, 2, [0.5]), _write(f / "z.json", json.dumps(
        {"experiment": "toy.slice-1-of-2", "rows": [{"method": "TAM", "metric": "SR", "mean": 1, "ci95": 0,
                                                     "n": 1}]}))], "per_seed"),
}


def _truncate(path):
    path.write_text(path.read_text()[:40])
    return path


def _write(path, content):
    path.parent.mkdir(parents=True, exist_ok=True)
    (path.write_bytes if isinstance(content, bytes) else path.write_text)(content)
    return path


@pytest.mark.parametrize("case", MERGE_CASES)
def test_bad_merge(tmp_path, capsys, case):
    make, named = MERGE_CASES[case]
    files = make(tmp_path)
    out = _write(tmp_path / "merged.json", '{"earlier": true}')
    err = run_cli(["merge", *files, "--output", out], capsys)
    assert named in err
    assert out.read_text() == '{"earlier": true}'


def test_allow_partial_labels_the_merge(tmp_path):
    files = [_slice(tmp_path, 0, 3, [0.5, 0.6]), _slice(tmp_path, 2, 3, [0.7])]
    assert cli.main(["merge", *map(str, files), "--output", str(tmp_path / "toy.json"), "--allow-partial"]) == 0
    merged = json.loads((tmp_path / "toy.json").read_text())
    assert merged["partial"] == {"slices": [0, 2], "of": 3} and merged["rows"][0]["per_seed"] == [0.5, 0.6, 0.7]


REPORT_CASES = {
    "a truncated results file": ("tam_table3.json", '{"experiment": "tam_table3", "rows": [', "tam_table3.json"),
    "a binary results file": ("history_table1.json", b"\x00\xff", "history_table1.json"),
    "a results file without rows": ("germs_fig7.json", '{"experiment": "germs_fig7"}', "germs_fig7.json"),
    "a corrupt bench file": ("bench.json", "{", "bench.json"),
}


@pytest.mark.parametrize("case", REPORT_CASES)
def test_report_names_a_damaged_file(tmp_path, capsys, case):
    name, content, named = REPORT_CASES[case]
    _write(tmp_path / "report.md", "earlier report")
    _write(tmp_path / name, content)
    err = run_cli(["report", "--out", tmp_path], capsys)
    assert named in err and (tmp_path / "report.md").read_text() == "earlier report"
