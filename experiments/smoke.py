"""The smoke scale of `aodjax train-all --smoke`: the main job whole (render, precompute, every config through
its runner, the caches, the report and the verdicts) on small rendered data and reduced sizes, in minutes.

This module is the one place the reduced sizes live: `reduce_config` rewrites a loaded config, and the
render and precompute settings below replace the default data's. Everything a smoke run writes goes under
one folder (ROOT, under the working folder), so it never meets the default data, checkpoints or results."""

from __future__ import annotations

import dataclasses
from pathlib import Path

from aodjax.config import PAPERS

ROOT = Path("smoke")
SEEDS = 2

# Synthetic AVD: every scan (the configs name them), a few grid points each, small images.
AVD_RENDER = {"image_size": (96, 54), "max_points": 10, "objects_per_instance": 2}
# The bundle: the default's backbone, trained on the object images for a few steps, at the smallest input.
AVD_PRECOMPUTE = {"backbone": "resnet18", "image_size": 32, "crop_size": 32, "batch_size": 16}
BACKBONE_TRAINING_STEPS = 4
# Synthetic GERMS: fewer frames per track, small images (precompute.synth.germs_render.RenderConfig).
GERMS_RENDER = {"frames": 12, "image_size": 64, "crop_size": 64}
BELIEF_STEPS = 50

# [table] key = value, per paper; a table a config does not have is left out (the ceilings' own tables).
CONFIG_TABLES = {
    "TAM": {
        # num_chunks and evaluate_every stay: the caches match runs by chunk count (4x reads 16x, ...)
        "agent": {"batch_size": 8, "memory_size": 64, "random_steps": 8, "learning_starts": 24,
                  "target_sync": 24, "chunk_steps": 6},
        "classifier": {"batch_size": 16, "rounds": 2, "eval_every": 4},
        "tabular": {"num_envs": 8, "chunk_steps": 10, "num_chunks": 2},
    },
    "history": {
        "data": {"max_eval_tasks": 16},
        "agent": {"batch_episodes": 4, "updates_per_chunk": 2, "num_chunks": 2},
    },
    "GERMS": {
        "dql": {"batch_size": 8, "iterations": 14, "num_chunks": 7},
        "hparams": {"lr_decay_every": 7.0},
    },
}
assert set(CONFIG_TABLES) == set(PAPERS)
DATA_KEYS = ("bundle", "beliefs", "frames")     # [data] paths, moved under the smoke folder
ALWAYS = {"agent", "data", "dql"}   # tables every config of its paper takes: set even where a config has none


def avd_precompute_options() -> dict:
    """precompute.pipeline.precompute_avd's options at the smoke scale."""
    from precompute.synthetic_backbone import SyntheticTraining
    return {**AVD_PRECOMPUTE, "progress": False, "synthetic_training": SyntheticTraining(steps=BACKBONE_TRAINING_STEPS)}


def germs_render_options() -> dict:
    """precompute.synth.germs_build.render_and_precompute's options at the smoke scale."""
    from precompute.germs_beliefs import BeliefConfig
    from precompute.synth.germs_render import RenderConfig
    return {"render_config": RenderConfig(**GERMS_RENDER), "belief_config": BeliefConfig(steps=BELIEF_STEPS)}


def data_path(path: str, root: Path) -> str:
    """A config's data path inside the smoke folder: data/X becomes root/data/X, any other path (an absolute
    one too, which would name a user's real data) root/data/<its last name>."""
    parts = Path(path).parts
    return str(root / "data" / (Path(*parts[1:]) if parts and parts[0] == "data" else Path(path).name))


def reduce_config(cfg: dict, root: Path = ROOT) -> dict:
    """A loaded config (aodjax.config.load_config) at the smoke scale: its data under root/data, its seeds
    SEEDS, and the sizes of CONFIG_TABLES; every other setting as the config has it."""
    out = {table: dict(values) if isinstance(values, dict) else values for table, values in cfg.items()}
    out["run"] = dataclasses.replace(cfg["run"], seeds=min(cfg["run"].seeds, SEEDS))
    for table, values in CONFIG_TABLES[cfg["experiment"]["paper"]].items():
        if table in out or table in ALWAYS:
            out[table] = {**out.get(table, {}), **values}
    data = out.setdefault("data", {})
    for field in dataclasses.fields(_data_settings(cfg["experiment"]["paper"])):
        if field.name in DATA_KEYS:
            data[field.name] = data_path(data.get(field.name, field.default), root)
    return out


def _data_settings(paper: str):
    from experiments.germs.settings import DataSettings as GermsData
    from experiments.history.settings import DataSettings as HistoryData
    from experiments.tam.settings import DataSettings as TamData
    return {"TAM": TamData, "history": HistoryData, "GERMS": GermsData}[paper]
