"""The report's departures check: every setting of a run that differs from the paper's protocol is labelled,
config settings and the backbone of the data alike, and the titles say which kind of departure it is."""

import dataclasses
import json
from pathlib import Path

import pytest

from aodjax.config import load_config
from experiments.claims import VARIANTS
from experiments.departures import (CODE_FACTS, PAPER_PROTOCOL, PROTOCOL_EXCEPTIONS, SETTINGS_CLASSES, check,
                                    data_record, default_meta, departures, doc_labels, effective_value, labelled,
                                    title_suffix)

ROOT = Path(__file__).parent.parent
EXPERIMENTS = ROOT / "experiments"
CONFIGS = sorted(EXPERIMENTS.glob("configs/*.toml")) + sorted(EXPERIMENTS.glob("tuning/*.toml"))
# a TAM bundle as the paper would have it, but for the backbone's training (precomputed features are frozen)
PAPER_LIKE_BUNDLE = {"backbone": {"name": "resnet50", "weights": "seeded-init", "image_size": 224}, "image_size": 224}


def tam_config(**departures):
    return {"experiment": {"name": "x", "paper": "TAM"}, "data": {"normalisation": "none", "train_episode_steps": 0},
            "agent": {"test_policy": "argmax", "test_network": "target"},
            "departures": {"backbone.trained": "frozen", "hparams.epsilon": "epsilon 0.1", **departures}}


def bundle(tmp_path, backbone: dict) -> str:
    folder = tmp_path / "bundle"
    folder.mkdir(exist_ok=True)
    (folder / "meta.json").write_text(json.dumps({"backbone": backbone, "image_size": backbone["image_size"]}))
    return str(folder)


@pytest.mark.parametrize("path", CONFIGS, ids=[p.stem for p in CONFIGS])
def test_every_departure_of_a_config_is_labelled(path):
    assert check(load_config(path)) == []


def test_each_paper_table_has_a_paper_protocol_config():
    """A paper-protocol config departs only where every run of the paper must here (PROTOCOL_EXCEPTIONS: the
    data, the code's fixed readings, values the paper does not give); its variant departs beyond that."""
    found = {load_config(p)["experiment"]["name"]: (load_config(p)["experiment"]["paper"], departures(load_config(p)))
             for p in CONFIGS}
    for name, variant in VARIANTS.items():
        paper, own = found[name]
        assert set(own) <= PROTOCOL_EXCEPTIONS[paper], (name, set(own) - PROTOCOL_EXCEPTIONS[paper])
        assert set(found[variant][1]) - PROTOCOL_EXCEPTIONS[paper], variant


def test_the_check_fails_on_an_unlabelled_departure_and_on_a_stale_label():
    cfg = tam_config()
    assert check(cfg, PAPER_LIKE_BUNDLE) == []
    cfg["agent"]["test_policy"] = "argmax_no_undo"
    (problem,) = check(cfg, PAPER_LIKE_BUNDLE)
    assert "agent.test_policy = 'argmax_no_undo' differs from the paper's 'argmax'" in problem
    cfg["departures"]["agent.test_policy"] = "test rule argmax_no_undo"
    assert check(cfg, PAPER_LIKE_BUNDLE) == []
    cfg["departures"]["data.normalisation"] = "balanced"
    (problem,) = check(cfg, PAPER_LIKE_BUNDLE)
    assert "data.normalisation labels a setting that does not depart" in problem
    # a key the config leaves out takes its settings class's default: the data defaults are the paper's
    del cfg["data"]["normalisation"]
    assert effective_value(cfg, "TAM", "data.normalisation") == "none"
    # a value the paper does not give departs whatever it is (hparams.epsilon, dqn.HParams' default)
    del cfg["departures"]["hparams.epsilon"]
    assert "hparams.epsilon = 0.1 (the paper gives none) without a [departures] label" in check(cfg, PAPER_LIKE_BUNDLE)[0]


def test_the_check_fails_on_a_config_whose_backbone_differs_from_the_papers_without_a_label(tmp_path):
    """The backbone is the bundle's (its meta.json): ResNet-18 at 112 with weights trained on the synthetic
    objects departs from TAM's ResNet-50 at 224 from a random initialisation on three counts."""
    cfg = tam_config()
    cfg["data"]["bundle"] = bundle(tmp_path, {"name": "resnet18", "weights": "trained-on-synthetic", "image_size": 112})
    problems = check(cfg)
    assert [p.split(": ")[1].split(" = ")[0] for p in problems] == ["backbone.name", "backbone.weights",
                                                                    "backbone.image_size"]
    assert "backbone.image_size = 112 differs from the paper's 224 without a [departures] label" in problems[2]
    cfg["departures"].update({"backbone.name": "ResNet-18", "backbone.weights": "trained on synthetic objects",
                              "backbone.image_size": "112 px"})
    assert check(cfg) == []
    # a torchvision weights file is read as ImageNet's: the paper's size and layout, weights not its own
    cfg["data"]["bundle"] = bundle(tmp_path, {"name": "resnet50", "weights": "resnet50.safetensors", "image_size": 224})
    assert sorted(p.split(": ")[1].split(" ")[0] for p in check(cfg)) == ["[departures]", "[departures]"]
    assert departures(cfg)["backbone.weights"] == ("imagenet", "seeded-init")
    # a bundle not built yet is what precompute builds by default
    cfg["data"]["bundle"] = str(tmp_path / "not-built")
    assert {s: v for s, (v, _) in departures(cfg).items() if s.startswith("backbone.")} == \
        {s: v for s, v in data_record("TAM", default_meta("TAM")).items() if s != "backbone.trained"} | \
        {"backbone.trained": False}


def test_data_records_of_each_paper():
    """history reads the ResNet-18 layer2 map (the bundle's spatial backbone); GERMS' beliefs name their
    network, layer and PCA; a meta that does not say leaves the setting unknown (never a departure)."""
    meta = {"backbone": {"name": "resnet50", "weights": "x.npz"}, "image_size": 224,
            "spatial_backbone": {"name": "resnet18", "weights": "seeded-init"}}
    assert data_record("history", meta) == {"backbone.name": "resnet18", "backbone.weights": "seeded-init",
                                            "backbone.image_size": 224, "backbone.trained": False}
    assert data_record("TAM", meta)["backbone.weights"] == "imagenet"
    germs = {"backbone": {"name": "alexnet", "weights": "seeded-init", "feature": "fc7"}, "classifier": {"pca_dims": 256}}
    assert data_record("GERMS", germs) == {"beliefs.weights": "seeded-init", "beliefs.pca_dims": 256}
    assert data_record("GERMS", {"backbone": germs["backbone"]}) == {"beliefs.weights": "seeded-init",
                                                                    "beliefs.pca_dims": None}
    cfg = {"experiment": {"name": "g", "paper": "GERMS"}, "dql": {"hidden": 512}}
    assert departures(cfg, None) == {}
    assert departures(cfg, germs) == {"beliefs.weights": ("seeded-init", "imagenet"), "beliefs.pca_dims": (256, 0)}


def test_titles_say_the_papers_protocol_except_or_not_in_the_paper():
    paper = {"paper": "TAM", "departures": {"hparams.epsilon": "epsilon 0.1", "backbone.trained": "frozen"}}
    assert title_suffix(paper) == " (the paper's protocol, except: frozen; epsilon 0.1)"
    variant = {"paper": "TAM", "departures": {**paper["departures"], "agent.test_policy": "argmax_no_undo"}}
    assert title_suffix(variant) == " (not in the paper: argmax_no_undo; frozen; epsilon 0.1)"
    assert title_suffix({"paper": "TAM", "departures": {}}) == " (the paper's protocol)"
    assert title_suffix({"paper": "TAM"}) == ""        # a file that records nothing: nothing said


def test_a_results_file_without_the_new_labels_gets_them_from_its_recorded_config_and_data():
    """A file written before a setting was checked: its departures found from the config its fingerprint
    records and the backbone it records, labelled as the shipped config of its name labels them (else by
    their values); a paper-protocol table is then never titled plain "(the paper's protocol)"."""
    shipped = load_config(EXPERIMENTS / "configs" / "tam_table3.toml")
    identity = {t: v for t, v in shipped.items() if t not in ("_path", "run", "departures")}
    doc = {"paper": "TAM", "departures": {}, "backbone": {"name": "resnet18", "weights": "trained-on-synthetic"},
           "fingerprint": {"config": identity, "data": {}}}
    labels = doc_labels(doc)
    assert labels == {s: shipped["departures"][s] for s in ("backbone.name", "backbone.weights", "backbone.trained",
                                                            "hparams.epsilon")}   # no image size recorded
    assert title_suffix(doc).startswith(" (the paper's protocol, except: backbone ResNet-18")
    doc["fingerprint"]["config"]["departures"] = {"hparams.epsilon": "the run's own label"}   # its config's first
    assert doc_labels(doc)["hparams.epsilon"] == "the run's own label"
    del identity["departures"]
    doc["fingerprint"]["config"] = {**identity, "experiment": {**identity["experiment"], "name": "renamed"}}
    assert doc_labels(doc)["backbone.name"] == "backbone.name = 'resnet18' (the paper: 'resnet50')"
    assert doc_labels(doc)["hparams.epsilon"] == "hparams.epsilon = 0.1 (the paper gives none)"


def test_run_config_labels_a_departure_its_config_does_not():
    cfg = tam_config()
    cfg["agent"]["test_policy"] = "argmax_no_undo"
    assert labelled(cfg, PAPER_LIKE_BUNDLE) == {
        "agent.test_policy": "agent.test_policy = 'argmax_no_undo' (the paper: 'argmax')",
        "hparams.epsilon": "epsilon 0.1", "backbone.trained": "frozen"}


@pytest.mark.parametrize("name", sorted(VARIANTS))
def test_no_committed_paper_protocol_table_hides_a_departure(name):
    """Every committed paper-protocol results file is titled with each departure its recorded run shows."""
    path = ROOT / "results" / f"{name}.json"
    if not path.is_file():
        pytest.skip(f"{path} not committed")
    doc = json.loads(path.read_text())
    labels, suffix = doc_labels(doc), title_suffix(doc)
    assert {"backbone.weights", "beliefs.weights"} & set(labels), name
    assert suffix.startswith(" (the paper's protocol, except: ") and all(label in suffix for label in labels.values())


def test_the_protocol_names_real_settings():
    """Every config setting of PAPER_PROTOCOL is a field of its table's settings class (a misspelt key would
    never be compared); every other one is a value of the data's meta.json or of the code."""
    for paper, settings in PAPER_PROTOCOL.items():
        recorded = set(data_record(paper, default_meta(paper))) | set(CODE_FACTS.get(paper, {}))
        for setting in settings:
            table, key = setting.split(".")
            if table in ("backbone", "beliefs", "code"):
                assert setting in recorded, (paper, setting)
                continue
            fields = {f.name for f in dataclasses.fields(SETTINGS_CLASSES[paper][table])}
            assert key in fields, (paper, setting)
        assert PROTOCOL_EXCEPTIONS[paper] <= set(settings), paper
