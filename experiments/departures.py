"""Settings of an experiment run that depart from the paper's protocol, and their labels.

PAPER_PROTOCOL holds, per paper, the value the paper (or docs/decisions.md, where the paper is silent
and the code takes a reading of it) gives each setting a run can change, as "source.key":
- "table.key", a config setting: the config's own value, else the default of the settings class of that
  table (SETTINGS_CLASSES);
- "backbone.key" (an AVD bundle) and "beliefs.key" (GERMS belief files): what the meta.json of the
  run's data folder records (data_record), or, for a folder not built yet, what precompute builds there
  by default;
- "code.key": what the code does with no option to do otherwise (CODE_FACTS).
NOT_GIVEN marks a setting the paper gives no value for: every value is this project's choice.

Each setting that differs must be named in the config's `[departures]` table with a label saying what it
is and why; tests/test_departures.py fails on an unlabelled departure, or on a label of a setting that
does not depart. run_config writes the labels of the run's departures into its results file, and the
report's titles print them (title_suffix): "(the paper's protocol, except: ...)" where every departure is
one of PROTOCOL_EXCEPTIONS (the data and code every run of the paper shares here, and values the paper
does not give), "(not in the paper: ...)" where the run makes others.
"""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path

from aodjax.agents import dql, dqn, history
from aodjax.config import ConfigError, load_config
from experiments.cache_key import data_checksums
from experiments.context import CONFIG_DIR, STUDIES_DIR
from experiments.germs.settings import DataSettings as GermsDataSettings
from experiments.history.settings import DataSettings as HistoryDataSettings
from experiments.tam.settings import DataSettings as TamDataSettings
from precompute.backbones import SEEDED_INIT
from precompute.germs_beliefs import BeliefConfig
from precompute.pipeline import DEFAULT_BACKBONE, DEFAULT_IMAGE_SIZE, DEFAULT_WEIGHTS, NAMED_WEIGHTS

NOT_GIVEN = "none given"
IMAGENET = "imagenet"           # a torchvision weights file (README: torchvision's ImageNet weights)

PAPER_PROTOCOL = {
    "TAM": {   # Table 2, Algorithm 1, Sec. 3.1; docs/decisions.md D3
        "data.state_space": "rgb+box", "data.normalisation": "none", "data.train_episode_steps": 0,
        "data.allow_overlap": False,
        "agent.hidden": 64, "agent.batch_size": 64, "agent.memory_size": 2000, "agent.random_steps": 200,
        "agent.learning_starts": 2000, "agent.target_sync": 2000, "agent.test_policy": "argmax",
        "agent.test_network": "target", "hparams.lr": 0.001, "hparams.gamma": 0.9,
        # Sec. 3.1, Fig. 3: a conv and pooling layer, 16 residual blocks of 1x1 and 3x3 convs (ResNet-50's
        # layout, D3.15), all parameters trained from Algorithm 1's random initialisation; Table 2: 224 x 224
        "backbone.name": "resnet50", "backbone.weights": SEEDED_INIT, "backbone.image_size": 224,
        "backbone.trained": True, "hparams.epsilon": NOT_GIVEN,
    },
    "history": {   # Sec. III-IV; docs/decisions.md D4
        "agent.history_len": 3, "agent.episode_len": 5, "agent.eval_len": 16, "agent.test_policy": "argmax",
        "hparams.entropy_coef": 0.0, "hparams.final_lr_fraction": 1.0, "hparams.standardise_advantage": False,
        # Sec. III: "the first nine layers of Resnet-18", its pre-trained weights [18] kept fixed; no image size
        "backbone.name": "resnet18", "backbone.weights": IMAGENET, "backbone.image_size": NOT_GIVEN,
        "backbone.trained": False,
        "code.history_lstm": "ConvLSTM", "data.pooled_size": "none: the layer2 map as it is",
        "code.input_standardisation": False, "code.baseline": NOT_GIVEN, "data.max_eval_tasks": "every test task",
    },
    "GERMS": {   # Sec. 3; docs/decisions.md D5
        "dql.variant": "paper", "dql.batch_size": 128, "dql.game_length": 5, "dql.iterations": 3500,
        "dql.range_rule": "clamp", "dql.reward": "paper", "dql.batch_gradient": "sum",
        "dql.fusion": "every_move", "dql.observation": "belief", "dql.revisits": "allowed",
        "dql.hidden": 512, "hparams.lr": 0.01, "hparams.lr_decay": 0.1, "hparams.lr_decay_every": 1000.0,
        "hparams.gamma": 0.9, "hparams.temperature": 1.0,
        # Sec. 3, Fig. 6: beliefs from a softmax layer on the ImageNet AlexNet's seventh layer
        "beliefs.weights": IMAGENET, "beliefs.pca_dims": 0,
    },
}

SETTINGS_CLASSES = {
    "TAM": {"data": TamDataSettings, "agent": dqn.Config, "hparams": dqn.HParams},
    "history": {"data": HistoryDataSettings, "agent": history.Config, "hparams": history.HParams},
    "GERMS": {"data": GermsDataSettings, "dql": dql.Config, "hparams": dql.HParams},
}
# What the code does where it offers no other way (aodjax/agents/history.py, history_data.make_data).
CODE_FACTS = {"history": {"code.history_lstm": "LSTM over vectors", "code.input_standardisation": True,
                          "code.baseline": "leave-one-out batch mean"}}
# The departures every run of the paper makes here: the data this project builds, the code's fixed
# readings, and values the paper does not give. A run with no other is "the paper's protocol, except".
PROTOCOL_EXCEPTIONS = {
    "TAM": {"backbone.name", "backbone.weights", "backbone.image_size", "backbone.trained", "hparams.epsilon"},
    "history": {"backbone.name", "backbone.weights", "backbone.image_size", "backbone.trained",
                "code.history_lstm", "code.input_standardisation", "code.baseline", "data.pooled_size",
                "data.max_eval_tasks"},
    "GERMS": {"beliefs.weights", "beliefs.pca_dims", "dql.hidden"},
}
DATA_FOLDER = {"TAM": "data.bundle", "history": "data.bundle", "GERMS": "data.beliefs"}
SHIPPED_CONFIGS = (CONFIG_DIR, STUDIES_DIR, Path(__file__).parent / "tuning")
FROM_FOLDER = object()   # the meta argument's default: read the config's data folder (folder_meta)


def _default(paper: str, table: str, key: str):
    cls = SETTINGS_CLASSES[paper].get(table)
    fields = {f.name: f for f in dataclasses.fields(cls)} if cls else {}
    if key not in fields or fields[key].default is dataclasses.MISSING:
        return dataclasses.MISSING
    return fields[key].default


def _config_value(cfg: dict, paper: str, setting: str):
    table, key = setting.split(".", 1)
    section = cfg.get(table, {})
    return section[key] if key in section else _default(paper, table, key)


def _weights_kind(label: str | None) -> str | None:
    return label if label is None or label in NAMED_WEIGHTS else IMAGENET


def data_record(paper: str, meta: dict | None) -> dict:
    """The "backbone.*" or "beliefs.*" values of a data folder's meta.json (precompute's bundle meta;
    the synthetic GERMS build's); None where the meta does not say (None: nothing known)."""
    if meta is None:
        return {}
    if paper == "GERMS":     # AlexNet's fc7, reduced by PCA (0: none) before the softmax
        classifier = meta.get("classifier")
        return {"beliefs.weights": _weights_kind((meta.get("backbone") or {}).get("weights")),
                "beliefs.pca_dims": None if classifier is None else classifier.get("pca_dims", 0)}
    # history reads the ResNet-18 layer2 map, TAM the backbone's pooled features; both frozen (precomputed)
    backbone = meta.get("spatial_backbone" if paper == "history" else "backbone") or {}
    return {"backbone.name": backbone.get("name"), "backbone.weights": _weights_kind(backbone.get("weights")),
            "backbone.image_size": meta.get("image_size", backbone.get("image_size")), "backbone.trained": False}


def default_meta(paper: str) -> dict:
    """What precompute writes into the meta.json of a data folder built by default."""
    if paper == "GERMS":
        return {"backbone": {"name": "alexnet", "weights": SEEDED_INIT, "feature": "fc7"},
                "classifier": {"pca_dims": BeliefConfig().pca_dims}}
    weights = {"name": DEFAULT_BACKBONE, "weights": DEFAULT_WEIGHTS}
    return {"backbone": weights, "spatial_backbone": {**weights, "name": "resnet18"},
            "image_size": DEFAULT_IMAGE_SIZE[DEFAULT_BACKBONE]}


def folder_meta(cfg: dict) -> dict | None:
    """The meta.json of the config's data folder; a folder not built yet: the default build's (a GERMS
    folder of given belief files, `synthetic = false`, without one: None, nothing known)."""
    paper = cfg["experiment"]["paper"]
    meta = Path(_config_value(cfg, paper, DATA_FOLDER[paper])) / "meta.json"
    if meta.is_file():
        return json.loads(meta.read_text())
    if paper == "GERMS" and not _config_value(cfg, paper, "data.synthetic"):
        return None
    return default_meta(paper)


def effective_value(cfg: dict, paper: str, setting: str, meta=FROM_FOLDER):
    """The value a run of `cfg` uses for a setting of PAPER_PROTOCOL (module docstring); meta: its data
    folder's meta.json (None: nothing known). None where the data does not say."""
    source = setting.split(".", 1)[0]
    if source == "code":
        return CODE_FACTS[paper][setting]
    if source in ("backbone", "beliefs"):
        return data_record(paper, folder_meta(cfg) if meta is FROM_FOLDER else meta).get(setting)
    return _config_value(cfg, paper, setting)


def _same(value, paper_value) -> bool:
    if paper_value == NOT_GIVEN:
        return False
    if isinstance(paper_value, bool) or isinstance(value, bool):
        return value is paper_value or value == paper_value
    if isinstance(paper_value, (int, float)) and isinstance(value, (int, float)):
        return float(value) == float(paper_value)
    return value == paper_value


def departures(cfg: dict, meta=FROM_FOLDER) -> dict[str, tuple]:
    """{"source.key": (value, paper's value)} of every setting of a run of `cfg` that differs from
    PAPER_PROTOCOL (meta: as effective_value); a setting whose value the data does not say is left out."""
    paper = cfg["experiment"]["paper"]
    if meta is FROM_FOLDER:
        meta = folder_meta(cfg)
    found = {}
    for setting, paper_value in PAPER_PROTOCOL[paper].items():
        value = effective_value(cfg, paper, setting, meta)
        if value is not None and not _same(value, paper_value):
            found[setting] = (value, paper_value)
    return found


def check(cfg: dict, meta=FROM_FOLDER) -> list[str]:
    """Problems with a config's `[departures]` labels: an unlabelled departure, or a label without one."""
    labels = cfg.get("departures", {})
    found = departures(cfg, meta)
    path = cfg.get("_path", cfg["experiment"]["name"])
    problems = [f"{path}: {s} = {v!r} " + ("(the paper gives none)" if p == NOT_GIVEN else f"differs from the paper's {p!r}")
                + " without a [departures] label" for s, (v, p) in found.items() if s not in labels]
    problems += [f"{path}: [departures] {s} labels a setting that does not depart from the paper"
                 for s in labels if s not in found]
    return problems


def _unlabelled(setting: str, value, paper_value) -> str:
    return f"{setting} = {value!r} ({'the paper gives none' if paper_value == NOT_GIVEN else f'the paper: {paper_value!r}'})"


def labelled(cfg: dict, meta=FROM_FOLDER) -> dict[str, str]:
    """{setting: label} of the departures of a run of `cfg` on its data (what run_config writes into the
    results file): the config's label, or one made of the values where the config has none."""
    labels = cfg.get("departures", {})
    return {s: labels.get(s) or _unlabelled(s, v, p) for s, (v, p) in departures(cfg, meta).items()}


def _shipped_labels(name: str) -> dict:
    for folder in SHIPPED_CONFIGS:
        if (folder / f"{name}.toml").is_file():
            try:
                return load_config(folder / f"{name}.toml").get("departures", {})
            except ConfigError:
                return {}
    return {}


def _recorded_meta(doc: dict, cfg: dict) -> dict:
    """The meta.json of the data folder a results file names, where that folder still holds the data it
    read (the sha256 its fingerprint records of every file but meta.json itself, which a rebuild of the same
    data rewrites); else what the file itself records of the backbone."""
    paper = cfg["experiment"]["paper"]
    key = DATA_FOLDER[paper].split(".", 1)[1]
    folder = Path(str(cfg.get("data", {}).get(key, _default(paper, "data", key))))
    recorded = {name: sha for name, sha in (doc.get("fingerprint", {}).get("data", {}).get(key) or {}).items()
                if name != "meta.json"}
    if recorded and (folder / "meta.json").is_file() and \
            {name: sha for name, sha in data_checksums(folder).items() if name != "meta.json"} == recorded:
        return json.loads((folder / "meta.json").read_text())
    backbone = doc.get("backbone") or {}
    if paper == "history":      # the file names the layer it reads: "resnet18 conv1..layer2"
        return {"spatial_backbone": {**backbone, "name": str(backbone.get("name", "")).split(" ")[0] or None},
                "image_size": backbone.get("image_size")}
    return {"backbone": backbone}


def doc_labels(doc: dict) -> dict[str, str] | None:
    """The departure labels of a results file: those its run wrote, and those of the departures the config
    and data it records show beyond them (a file written before that setting was checked), labelled as its
    recorded config labels them, else as the shipped config of the same name does, else by their values.
    None: a file that records neither."""
    recorded = doc.get("departures")
    identity = doc.get("fingerprint", {}).get("config")
    if not identity or "experiment" not in identity:
        return recorded
    cfg = {**identity, "_path": identity["experiment"]["name"]}
    found = departures(cfg, _recorded_meta(doc, cfg))
    shipped = _shipped_labels(identity["experiment"]["name"])
    own = identity.get("departures", {})
    labels = dict(recorded or {})
    for setting, (value, paper_value) in found.items():
        labels.setdefault(setting, own.get(setting) or shipped.get(setting) or _unlabelled(setting, value, paper_value))
    return labels


def describe(labels: dict, paper: str) -> str:
    """The departures in words: "the paper's protocol, except: ..." where each is one of the paper's
    PROTOCOL_EXCEPTIONS, else "not in the paper: ..." (the run's own first); PAPER_PROTOCOL's order."""
    order = {s: i for i, s in enumerate(PAPER_PROTOCOL.get(paper, {}))}
    exceptions = PROTOCOL_EXCEPTIONS.get(paper, set())
    ranked = sorted(labels, key=lambda s: (s in exceptions, order.get(s, len(order)), s))
    text = "; ".join(labels[s] for s in ranked)
    if all(s in exceptions for s in labels):
        return "the paper's protocol" + (f", except: {text}" if text else "")
    return f"not in the paper: {text}"


def title_suffix(doc: dict) -> str:
    """A table title's list of the settings of a results file that differ from the paper (doc_labels;
    a file that records none: nothing said)."""
    labels = doc_labels(doc)
    return "" if labels is None else f" ({describe(labels, doc.get('paper', ''))})"
