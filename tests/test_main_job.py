"""The main job whole: `aodjax train-all --smoke` runs every config of experiments/configs through the code
path of `make train-all` (render, precompute, every runner, the caches, the report and its verdicts) on
small rendered data with 2 XLA devices. It is killed part-way first and started again, then run once more
on the same folder, where the trainings that the caches hold are read, not run, and every per_seed value
comes out the same."""

import json
import os
import shutil
import signal
import subprocess
import sys
import time

from experiments.compare import compare_folders
from experiments.run import experiment_configs

COMMAND = [sys.executable, "-m", "experiments.cli", "train-all", "--smoke"]


ENV = {**os.environ, "JAX_PLATFORMS": "cpu", "JAX_NUM_CPU_DEVICES": "2"}


def _train_all(folder):
    done = subprocess.run(COMMAND, cwd=folder, env=ENV, capture_output=True, text=True, timeout=1800)
    assert done.returncode == 0, (done.stdout[-3000:], done.stderr[-3000:])
    return done.stdout


def _killed_while_training(folder, name: str) -> None:
    """train-all --smoke killed (SIGKILL, with its processes) once the experiment `name` has begun to write
    checkpoints: a run stopped in the middle of the job, of an experiment and of its sweep."""
    job = subprocess.Popen(COMMAND, cwd=folder, env=ENV, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
                           start_new_session=True)
    checkpoints = folder / "smoke" / "checkpoints" / name
    deadline = time.monotonic() + 1500
    while not checkpoints.exists() and job.poll() is None and time.monotonic() < deadline:
        time.sleep(0.5)
    os.killpg(job.pid, signal.SIGKILL)
    job.wait()
    assert checkpoints.exists(), f"train-all ended before {name} trained"


def test_train_all_smoke_runs_every_config_killed_and_again_and_a_rerun_reads_the_caches(tmp_path):
    names = [config.stem for config in experiment_configs()]
    _killed_while_training(tmp_path, names[1])
    first = _train_all(tmp_path)
    results = tmp_path / "smoke" / "results"
    assert "Stage times:" in first
    for name in names:
        assert f"experiment {name}:" in first
        doc = json.loads((results / f"{name}.json").read_text())
        assert doc["rows"] and doc["fingerprint"]["devices"] == 2, name
    report = (results / "report.md").read_text()
    assert "What reproduces" in report and "Synthetic vs real AVD" in report
    calibration = json.loads((results / "calibration.json").read_text())    # the data card, its temperature chosen
    assert calibration["applied"] and len(calibration["temperature_search"]) > 1
    bench = json.loads((results / "bench.json").read_text())
    stages = next(e for e in bench["entries"] if e["name"] == "train_all")["stages"]
    assert [s["stage"].split(" experiment ")[-1] for s in stages if " experiment " in s["stage"]] == names

    before = tmp_path / "first-results"
    shutil.copytree(results, before)
    second = _train_all(tmp_path)
    assert "render synthetic AVD homes" in second and "is complete" in second      # the data is not rebuilt
    # Table 3 under both test rules shares one training: the second run trains neither again.
    for name in ("tam_table3_variant", "tam_table3_argmax"):
        assert json.loads((results / f"{name}.json").read_text())["reused_cached_training"], name
    differences, files = compare_folders(before, results)
    assert files == len(names) + 1 and not differences, differences[:5]           # + calibration.json
