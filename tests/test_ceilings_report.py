"""The report's "TAM: what limits SR" on the committed results files: which Table 3 runs stand beside the
ceilings, and the conclusions' numbers read back from those files."""

from pathlib import Path

import pytest

from aodjax.results import read_experiment
from experiments.context import on_other_data, study_note
from experiments.tam.report import TABLE3_BY_POLICY, TABLE3_LONGER, ceilings_section

RESULTS = Path(__file__).resolve().parents[1] / "results"
NAMES = ["tam_ceilings", "tam_table3", *TABLE3_BY_POLICY.values(), *TABLE3_LONGER]


def average_sr(doc, method):
    return next(r["mean"] for r in doc["rows"] if r["method"] == method and r["metric"] == "SR"
                and r["scan"] == "average" and r.get("budget") == doc["budget"] and "step" not in r)


@pytest.fixture(scope="module")
def docs():
    present = {n: read_experiment(RESULTS / f"{n}.json") for n in NAMES if (RESULTS / f"{n}.json").is_file()}
    if "tam_ceilings" not in present or not all(n in present for n in TABLE3_BY_POLICY.values()):
        pytest.skip("the committed TAM results files are not all present")
    return present


def test_table3_rows_come_from_the_runs_with_the_ceilings_settings(docs):
    text = "\n".join(ceilings_section(docs["tam_ceilings"], docs, "synthetic AVD"))
    for policy, name in TABLE3_BY_POLICY.items():
        block = text.split(f"Test policy {policy}:")[1].split("Test policy")[0]
        tam_line = next(line for line in block.splitlines() if line.startswith("| Table 3 TAM |"))
        assert f"| {average_sr(docs[name], 'TAM'):.2f} ± " in tam_line
        assert docs[name]["dataset"]["normalisation"] == docs["tam_ceilings"]["dataset"]["normalisation"]


def test_conclusions_name_each_longer_training_and_its_best(docs):
    conclusions = ceilings_section(docs["tam_ceilings"], docs, "synthetic AVD")[-2]
    for name in TABLE3_LONGER:
        if name in docs and on_other_data(docs[name], docs):
            assert f"{name} ran on other data than these ceilings: not compared." in conclusions
        elif name in docs:
            methods = ["DQN", "DDQN", "D3QN", "DQN_dueling", "TAM"]
            best = max(methods, key=lambda m: average_sr(docs[name], m))
            assert (f"Trained {docs[name]['learning_steps']:,} steps ({name}), its best ({best}) reaches "
                    f"{average_sr(docs[name], best):.2f}.") in conclusions


def test_a_study_on_other_data_than_the_main_jobs_results_says_so():
    def doc(paper, **files):
        return {"paper": paper, "code_commit": "abc", "written": "today",
                "fingerprint": {"data": {"bundle": {"meta.json": "m", **files}}}}
    main, study = doc("TAM", **{"graph.npz": "1"}), doc("TAM", **{"graph.npz": "1", "meta.json": "other"})
    assert not on_other_data(study, {"tam_table3": main})                # meta.json aside, the same files
    assert "other data" not in study_note("tam_table3_4x", study, {"tam_table3": main})
    rebuilt = doc("TAM", **{"graph.npz": "2"})
    assert on_other_data(study, {"tam_table3": rebuilt, "tam_table3_16x": study})
    assert "**It ran on other data than this report's tables**" in study_note("tam_table3_4x", study,
                                                                             {"tam_table3": rebuilt})
    assert not on_other_data(study, {"germs_fig7": doc("GERMS", **{"graph.npz": "2"})})   # another paper's data
    assert not on_other_data(study, {"tam_table3_16x": rebuilt})        # a study is not the main job
    assert study_note("tam_table3", main, {"tam_table3": rebuilt}) == ""  # the main job's own file
