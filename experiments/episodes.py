"""`aodjax episodes CONFIG`: test episodes of a finished run, or of a floor, one small PNG each
(experiments/episode_plots.py), and the report's pictures (`report_pictures`, a stage of `make train-all`).

The episodes drawn are the ones the results score: each paper's episodes module (experiments/<paper>/episodes.py)
runs Trainer.episodes, the function Trainer.evaluate scores, on the run's trained state read through
`aodjax eval`'s path (the finished checkpoint of this config's training, checked to be of it, restored and
tested again; TAM's methods tables, without one, the trained state the TAM cache keeps), placed and keyed as
the sweep placed its evaluation; a floor's with the keys of its results rows.
"""

from __future__ import annotations

import dataclasses
import re
from pathlib import Path

import numpy as np

from aodjax.atomic import write_json_atomic
from aodjax.config import ConfigError, load_config
from aodjax.results import read_json
from experiments.context import NoTrainedState
from experiments.episode_plots import AvdRollouts, GermsRollouts, draw_avd, draw_germs
from experiments.germs import episodes as germs_episodes
from experiments.history import episodes as history_episodes
from experiments.run import CONFIG_DIR, check_config, prepare_run
from experiments.tam import episodes as tam_episodes

PAPERS = {"TAM": tam_episodes, "history": history_episodes, "GERMS": germs_episodes}
OPTIONS = {"TAM": (), "history": ("split", "scenes"), "GERMS": ("arm",)}   # each paper's --options
TASK_CHOICES = "a task index, first-success, first-failure or sample:N[:SEED]"


def load_rollouts(config: str | Path, methods: list[str] | None = None, *, seed: int = 0, out="results",
                  checkpoints="checkpoints", reduce=None, **options) -> dict[str, AvdRollouts | GermsRollouts]:
    """{method: every test task's episode of it in the run's seed `seed`} for `methods` (default the paper's
    headline method) of the finished run of `config` (its checkpoints under `checkpoints`, the caches under
    `out`); options: the paper's OPTIONS (None: its default)."""
    cfg = _loaded(config, reduce)
    paper, name = cfg["experiment"]["paper"], cfg["experiment"]["name"]
    given = [key for key, value in options.items() if value is not None]
    foreign = [key for key in given if key not in OPTIONS[paper]]
    if foreign:
        raise ValueError(f"--{foreign[0]} is for {' and '.join(p for p, keys in OPTIONS.items() if foreign[0] in keys)} "
                         f"configs; {config} is a {paper} config")
    folder = Path(checkpoints) / name
    _, settings, run = prepare_run(config, out, resume=True, evaluate_only=True,
                                   checkpoint_root=checkpoints if folder.is_dir() else None, reduce=reduce)
    module = PAPERS[paper]
    if run.experiment.runner not in module.RUNNERS:
        raise ConfigError(f"{config}: runner {run.experiment.runner!r}: episodes are drawn for the {paper} runners "
                          f"{', '.join(module.RUNNERS)}, whose results test the final state of their sweeps")
    methods = list(methods or [module.HEADLINE])
    unknown = [m for m in methods if m not in module.methods(settings)]
    if unknown:
        raise ValueError(f"--method {unknown[0]!r}: {name} draws {', '.join(module.methods(settings))}")
    if seed not in run.seeds:
        raise ValueError(f"--seed {seed}: the run's seeds are {run.seeds[0]}..{run.seeds[-1]}")
    try:
        return module.rollouts(settings, run, methods, run.seeds.index(seed), **{k: options[k] for k in given})
    except NoTrainedState as e:
        raise FileNotFoundError(f"{folder}: no finished checkpoint of {name}{', ' + str(e) if str(e) else ''}; "
                                f"`aodjax train {config}` makes one, unless it reads its training from the results "
                                f"cache: then draw the config that trained it (a floor needs none: --method Random)"
                                ) from None


def _loaded(config, reduce=None) -> dict:
    cfg = load_config(config)
    return reduce(cfg) if reduce is not None else cfg


def choose_tasks(tokens: list[str], success: np.ndarray) -> list[int]:
    """The task indices --tasks names (TASK_CHOICES), in order, each once."""
    chosen = []
    for token in tokens:
        if token in ("first-success", "first-failure"):
            found = np.flatnonzero(success if token == "first-success" else ~success)
            if not found.size:
                raise ValueError(f"--tasks {token}: none of the {len(success)} test tasks is a "
                                 f"{token.removeprefix('first-')} of this run")
            chosen.append(int(found[0]))
        elif re.fullmatch(r"sample:\d+(:\d+)?", token):
            count, seed = (int(v) for v in (token.split(":")[1:] + ["0"])[:2])
            draw = np.random.default_rng(seed).choice(len(success), min(count, len(success)), replace=False)
            chosen += sorted(int(m) for m in draw)
        elif token.isdigit():
            if int(token) >= len(success):
                raise ValueError(f"--tasks {token}: the test set has {len(success)} tasks (0..{len(success) - 1})")
            chosen.append(int(token))
        else:
            raise ValueError(f"--tasks {token!r}: expected {TASK_CHOICES}")
    return list(dict.fromkeys(chosen))


def picture_name(rollouts, task: int) -> str:
    if isinstance(rollouts, GermsRollouts):
        where = f"{rollouts.arm}-play{task}"
    else:
        test_set = re.sub(r"[^A-Za-z0-9]+", "-", rollouts.where).strip("-")
        where = f"{test_set}-task{task}" if test_set else f"task{task}"
    return f"{rollouts.config}-{rollouts.method}-seed{rollouts.seed}-{where}.png"


def draw(rollouts, task: int, folder: Path) -> Path:
    """Task `task` of the rollouts as folder/picture_name."""
    path = Path(folder) / picture_name(rollouts, task)
    return (draw_germs if isinstance(rollouts, GermsRollouts) else draw_avd)(rollouts, task, path)


def episodes_command(args) -> None:
    """The `aodjax episodes` command: draws --tasks and prints each picture's path."""
    rollouts, = load_rollouts(args.config, args.method and [args.method], seed=args.seed, out=args.out,
                              checkpoints=args.checkpoints, split=args.split, scenes=args.scenes,
                              arm=args.arm).values()
    if args.avd_root is not None and isinstance(rollouts, AvdRollouts):
        rollouts = dataclasses.replace(rollouts, avd_root=Path(args.avd_root))
    for task in choose_tasks(args.tasks, rollouts.success):
        print(draw(rollouts, task, Path(args.to or Path(args.out) / "episodes")))


# ------------------------------------------------------------------------------------------ the report
# (config, the floor drawn on the same tasks): per AVD paper and test rule, the paper's protocol first; GERMS
# one picture per arm of the paper's protocol.
REPORT_CONFIGS = (("tam_table3", "Random"), ("tam_table3_variant", "Random"),
                  ("history_fig3", "Random"), ("history_fig3_variant", "Random"), ("germs_fig7_paper", None))
INDEX_FILE = "index.json"       # <out>/episodes/index.json: the report's pictures, written by report_pictures


def report_pictures(out="results", checkpoints="checkpoints", config_dir: Path = CONFIG_DIR, reduce=None) -> Path:
    """The report's episode pictures of the first seed under <out>/episodes, listed in INDEX_FILE: per AVD
    config of REPORT_CONFIGS the first test task the headline method solves and the first it fails, each
    also under the floor; for GERMS per arm the first test frame DQL's play turns from a wrong prediction to
    a right one (else the first it ends wrong). A config whose run cannot be drawn is skipped, in one line.
    The folder keeps only the pictures the index lists."""
    folder = Path(out) / "episodes"
    pictures = []
    for name, floor in REPORT_CONFIGS:
        config = Path(config_dir) / f"{name}.toml"
        try:
            pictures += _pictures_of(config, floor, out, checkpoints, folder, reduce)
        except (ConfigError, FileNotFoundError, ValueError) as e:
            print(f"episode pictures of {name} skipped: {e}", flush=True)
    write_json_atomic(folder / INDEX_FILE, {"pictures": pictures})
    listed = {Path(picture["file"]).name for picture in pictures}
    for stale in folder.glob("*.png"):       # an earlier run's pictures that the index no longer lists
        if stale.name not in listed:
            stale.unlink()
    return folder / INDEX_FILE


def _pictures_of(config: Path, floor: str | None, out, checkpoints, folder: Path, reduce) -> list[dict]:
    load = dict(out=out, checkpoints=checkpoints, reduce=reduce)
    cfg = _loaded(config, reduce)
    headline = PAPERS[cfg["experiment"]["paper"]].HEADLINE
    if floor is None:          # GERMS: per arm, the first play turned from a wrong prediction to a right one
        pictures = []
        for arm in check_config(cfg).data.arms:
            plays = load_rollouts(config, [headline], arm=arm, **load)[headline]
            turned = np.flatnonzero(~plays.correct[:, 0] & plays.success)
            task = int(turned[0]) if turned.size else int(np.argmin(plays.success))
            pictures.append(_entry(plays, task, draw(plays, task, folder), f"{arm} arm"))
        return pictures
    both = load_rollouts(config, [headline, floor], **load)
    ours = both[headline]
    chosen = [(role, int(found[0])) for role, found in
              (("success", np.flatnonzero(ours.success)), ("failure", np.flatnonzero(~ours.success))) if found.size]
    return [_entry(r, task, draw(r, task, folder), role) for r in (ours, both[floor]) for role, task in chosen]


def _entry(rollouts, task: int, path: Path, role: str) -> dict:
    """The index's record of a picture; role: the headline method's "success" or "failure" whose task it
    shows, or GERMS's arm."""
    germs_play = isinstance(rollouts, GermsRollouts)
    return {"paper": "GERMS" if germs_play else rollouts.paper, "config": rollouts.config,
            "test_rule": "" if germs_play else rollouts.test_rule, "method": rollouts.method,
            "seed": rollouts.seed, "task": task, "role": role, "success": bool(rollouts.success[task]),
            "file": f"episodes/{path.name}"}


def report_lines(results_dir: Path, paper: str) -> list[str]:
    """The episode pictures of `paper` listed in <results_dir>/episodes/INDEX_FILE, as markdown for the
    report: one table per config (AVD: the headline method and the floor on its success's and its failure's
    task; GERMS: a play per arm)."""
    path = Path(results_dir) / "episodes" / INDEX_FILE
    pictures = [p for p in read_json(path)["pictures"] if p["paper"] == paper] if path.is_file() else []
    if not pictures:
        return []
    what = ("DQL's fused belief after each rotation in a test play per arm, the first whose first frame alone "
            "is predicted wrong and the fused belief right at the end" if paper == "GERMS" else
            "per test rule, the first test task the headline method solves and the first it fails, and the same "
            "tasks under Random")
    lines = ["#### What the agent does", "",
             f"Episodes of the first seed, drawn from the rollouts the results above score: {what} "
             "(`aodjax episodes CONFIG` draws others).", ""]
    for config in dict.fromkeys(p["config"] for p in pictures):
        mine = [p for p in pictures if p["config"] == config]
        roles = list(dict.fromkeys(p["role"] for p in mine))
        first = mine[0]
        rule = f" (test rule {first['test_rule']})" if first["test_rule"] else ""
        heading = {"success": f"the first task {first['method']} solves", "failure": "the first task it fails"}
        lines += [f"| {config}{rule}, seed {first['seed']} | " + " | ".join(heading.get(r, r) for r in roles) + " |",
                  "|---|" + "---|" * len(roles)]
        for method in dict.fromkeys(p["method"] for p in mine):
            cells = {p["role"]: p for p in mine if p["method"] == method}
            label = method if method == first["method"] else f"{method} on the same tasks"
            lines.append(f"| {label} | " + " | ".join(
                f"![{method}, task {cells[r]['task']}: {'success' if cells[r]['success'] else 'failure'}]"
                f"({cells[r]['file']})" for r in roles) + " |")
        lines.append("")
    return lines
