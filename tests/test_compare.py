"""`aodjax compare`: per-seed values of two results folders, value by value."""

import json

from aodjax.results import row
from experiments import cli
from experiments.compare import compare_folders


def _write(folder, rows, name="exp"):
    folder.mkdir(parents=True, exist_ok=True)
    (folder / f"{name}.json").write_text(json.dumps({"experiment": name, "rows": rows}))


def test_identical_folders_have_no_differences(tmp_path):
    rows = [row("TAM", "SR", [0.5, 0.25], scan="a"), row("TAM", "AS", [float("nan"), 3.0], scan="a")]
    rows = json.loads(json.dumps(rows).replace("NaN", "null"))
    _write(tmp_path / "a", rows)
    _write(tmp_path / "b", list(reversed(rows)))        # row order does not matter
    assert compare_folders(tmp_path / "a", tmp_path / "b") == ([], 1)
    assert cli.main(["compare", str(tmp_path / "a"), str(tmp_path / "b")]) == 0


def test_a_changed_seed_a_missing_row_and_a_missing_file_are_named(tmp_path, capsys):
    _write(tmp_path / "a", [row("TAM", "SR", [0.5, 0.25], scan="a"), row("DQN", "SR", [0.1], scan="a")])
    _write(tmp_path / "a", [row("TAM", "SR", [1.0], scan="a")], name="other")
    _write(tmp_path / "b", [row("TAM", "SR", [0.5, 0.250001], scan="a")])
    lines, files = compare_folders(tmp_path / "a", tmp_path / "b")
    assert files == 2
    assert any("1 of 2 seeds differ" in line and "0.25 -> 0.250001" in line for line in lines)
    assert any("row only in" in line and "method=\"DQN\"" in line for line in lines)
    assert "other.json: missing in" in lines[-1]
    assert compare_folders(tmp_path / "a", tmp_path / "b", rtol=1e-5, names=["exp"])[0] == \
        [line for line in lines if "DQN" in line]
    assert cli.main(["compare", str(tmp_path / "a"), str(tmp_path / "b")]) == 1
    assert "seeds differ" in capsys.readouterr().out
