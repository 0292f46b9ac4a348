"""The `aodjax` command: precompute, train, sweep, merge, eval, episodes, report, compare, bench, train-all.

Every subcommand prints one clear line and exits with status 2 on bad input (a wrong path, a config
with an unknown key, a bundle from another version) instead of a traceback; AODJAX_DEBUG=1 shows it.
"""

from __future__ import annotations

import argparse
import contextlib
import json
import os
import re
import sys
import time
from pathlib import Path

from aodjax.defaults import DATA_PATHS, DataPaths


def cpu_seconds() -> float:
    """CPU time of this process and of its finished child processes (the render workers), user + system."""
    t = os.times()
    return t.user + t.system + t.children_user + t.children_system


class CompileClock:
    """Wall seconds this process has spent in XLA's backend compilation since the clock was first read: the
    sum of JAX's backend-compile events (a persistent-cache read counts as the compile it replaces)."""
    EVENT = "/jax/core/compile/backend_compile_duration"
    seconds = 0.0
    listening = False

    @classmethod
    def read(cls) -> float:
        if not cls.listening:
            from jax import monitoring
            monitoring.register_event_duration_secs_listener(cls._add)
            cls.listening = True
        return cls.seconds

    @classmethod
    def _add(cls, event: str, seconds: float, **_) -> None:
        if event == cls.EVENT:
            cls.seconds += seconds


class Stages:
    """Prints each stage as it starts and its wall and CPU time when it ends; a summary at the end. A stage
    may name the wall seconds of its parts in the dict it yields (precompute: its integrity pass); the XLA
    compilation it waited for in this process is one of them (the render's worker processes are not counted)."""

    def __init__(self):
        self.times: list[tuple[str, float, float]] = []     # (stage, wall seconds, CPU seconds)
        self.parts: dict[str, dict[str, float]] = {}        # stage -> {part: wall seconds}

    @contextlib.contextmanager
    def stage(self, name: str):
        print(f"\n=== {name}", flush=True)
        start, start_cpu, start_compile = time.perf_counter(), cpu_seconds(), CompileClock.read()
        parts = self.parts[name] = {}
        yield parts
        elapsed, cpu = time.perf_counter() - start, cpu_seconds() - start_cpu
        if CompileClock.read() > start_compile:
            parts["XLA compilation"] = round(CompileClock.read() - start_compile, 3)
        self.times.append((name, elapsed, cpu))
        print(f"=== {name}: {elapsed:.1f} s ({cpu:.1f} CPU-s){self.parts_text(name)}", flush=True)

    def parts_text(self, name: str) -> str:
        parts = self.parts.get(name)
        return f" (of which {', '.join(f'{p} {t:.1f} s' for p, t in parts.items())})" if parts else ""

    def summary(self) -> str:
        total, total_cpu = sum(t for _, t, _ in self.times), sum(c for _, _, c in self.times)
        width = max((len(n) for n, _, _ in self.times), default=5)
        rows = [f"  {n:<{width}}  {t:8.1f} s  {c:8.1f} CPU-s{self.parts_text(n)}" for n, t, c in self.times]
        return "\n".join(["Stage times:", *rows, f"  {'total':<{width}}  {total:8.1f} s  {total_cpu:8.1f} CPU-s"])


# ------------------------------------------------------------------------------------ precompute
def precompute(args, stages: Stages | None = None, paths: DataPaths | None = None, smoke: bool = False) -> None:
    """smoke: the synthetic default rendered and precomputed at experiments.smoke's sizes."""
    stages = stages or Stages()
    paths = paths or DATA_PATHS
    from precompute.pipeline import precompute_avd
    check_precompute_flags(args)
    if smoke:
        from experiments import smoke as smoke_scale
    if args.avd_root is None:
        from precompute.synth.avd_render import render_synthetic_avd
        from precompute.target_position import PUBLISHED_INTRINSICS   # the real AVD's camera and image size
        with stages.stage("render synthetic AVD homes"):
            render_synthetic_avd(root=paths.synthetic_avd, objects_root=paths.synthetic_avd_objects,
                                 workers=args.workers, **({"homes": args.homes} if args.homes else {}),
                                 **(smoke_scale.AVD_RENDER if smoke else
                                    {"image_size": PUBLISHED_INTRINSICS["size"]} if args.full_resolution else {}))
        avd_root, objects_root = paths.synthetic_avd, paths.synthetic_avd_objects
        bundle = Path(args.bundle or paths.avd_bundle)
    else:
        avd_root, objects_root = Path(args.avd_root), args.objects_root
        bundle = Path(args.bundle or paths.root / "bundles" / Path(args.avd_root).name)
    options = {"backbone": args.backbone, "image_size": args.image_size, "weights": args.weights,
               "detector_train_scans": args.detector_train_scans, "check_files": not args.skip_integrity_check,
               **(smoke_scale.avd_precompute_options() if smoke else {})}
    if _complete_bundle(bundle, options, avd_root) and not args.force:
        print(f"AVD bundle {bundle} is complete (backbone {args.backbone or 'default'}); --force rebuilds it")
    else:
        with stages.stage(f"precompute AVD bundle -> {bundle}") as parts:
            meta = json.loads(precompute_avd(avd_root, bundle, objects_root=objects_root, **options).read_text())
            parts["integrity check"] = meta["timings"]["integrity_s"]
    if args.avd_root is None:   # the synthetic homes' score model is calibrated; a real AVD's is left as trained
        from experiments.calibrate import calibrate, summary
        with stages.stage("choose the detector temperature (aodjax calibrate)"):
            print(summary(calibrate(bundle, out_dir=getattr(args, "out", None), choose_temperature=True)[1]))
    if not args.skip_germs:
        from precompute.synth import germs_build
        if args.germs_beliefs is None:
            with stages.stage("render synthetic GERMS and its beliefs"):
                germs_build.render_and_precompute(frames_root=paths.synthetic_germs, beliefs_root=paths.germs_beliefs,
                                                   workers=args.workers,
                                                   **(smoke_scale.germs_render_options() if smoke else {}))
        else:
            from aodjax.germs_io import read_belief_files
            with stages.stage(f"check GERMS belief files in {args.germs_beliefs}"):
                read_belief_files(args.germs_beliefs)


MIN_IMAGE_SIZE = 32   # the spatial map is ResNet-18's layer2 (stride 8) average-pooled to at least 4x4


def check_precompute_flags(args) -> None:
    """The flags that cannot work together or at all, refused before any rendering or reading."""
    if args.avd_root is None and args.objects_root is not None:
        raise ValueError(f"--objects-root {args.objects_root}: object images go with a given --avd-root (the "
                         f"synthetic homes bring their own)")
    if args.image_size is not None and args.image_size < MIN_IMAGE_SIZE:
        raise ValueError(f"--image-size {args.image_size}: at least {MIN_IMAGE_SIZE} pixels")
    if args.workers < 1:
        raise ValueError(f"--workers {args.workers}: at least 1 process")
    for flag, folder in (("--avd-root", args.avd_root), ("--objects-root", args.objects_root),
                         ("--germs-beliefs", args.germs_beliefs)):
        if folder is not None and not Path(folder).is_dir():
            raise FileNotFoundError(f"{flag} {folder}: no such folder")


def _complete_bundle(bundle: Path, options: dict, avd_root) -> bool:
    """A finished bundle made from avd_root's files as they are now (pipeline.graph_sources: a new render
    changes them), with the asked-for backbone, weights and input size (precompute_avd's options), the
    target positions and the detector's probabilities (a bundle made before any of these was recorded is
    rebuilt: the TAM ceilings' oracle state reads the positions, the choice of the detector temperature the
    probabilities)."""
    from aodjax.bundle import DETECTOR_PROBABILITIES_FILE, load_avd_bundle
    from aodjax.graph import BundleError
    from precompute.pipeline import DEFAULT_WEIGHTS, NAMED_WEIGHTS, graph_sources
    if not (bundle / "meta.json").is_file():
        return False
    try:
        meta = load_avd_bundle(bundle).meta
    except BundleError:
        return False
    made = meta.get("backbone", {})
    weights = options["weights"] or DEFAULT_WEIGHTS
    wanted_weights = weights if weights in NAMED_WEIGHTS else Path(weights).name
    return ((options["backbone"] is None and made.get("default")) or made.get("name") == options["backbone"]) \
        and made.get("weights") == wanted_weights \
        and (options["image_size"] is None or made.get("image_size") == options["image_size"]) \
        and bool(meta.get("target_position")) and (bundle / DETECTOR_PROBABILITIES_FILE).is_file() \
        and meta.get("dataset", {}).get("read_from") == graph_sources(avd_root, meta["dataset"].get("scans", []))


# ---------------------------------------------------------------------------------------- train
def parse_slice(text: str | None) -> tuple[int, int] | None:
    """--slice 'i/n' -> (i, n), 0 <= i < n: this job's share of the seeds (aodjax.sweep.seeds_of_slice)."""
    if text is None:
        return None
    match = re.fullmatch(r"(\d+)/(\d+)", text.strip())
    if not match or not 0 <= int(match[1]) < int(match[2]):
        raise ValueError(f"--slice {text!r}: expected i/n with 0 <= i < n, e.g. 0/4")
    return int(match[1]), int(match[2])


def train(args) -> None:
    from experiments.run import run_config
    for config in args.configs:
        run_config(config, args.out, seeds=args.seeds, slice_=parse_slice(getattr(args, "slice", None)),
                   resume=args.resume, checkpoint_root=args.checkpoints)


def evaluate(args) -> None:
    from experiments.run import run_config
    for config in args.configs:
        run_config(config, args.out, seeds=args.seeds, resume=True, evaluate_only=True,
                   checkpoint_root=args.checkpoints)


def episodes(args) -> None:
    from experiments.episodes import episodes_command
    episodes_command(args)


def merge(args) -> None:
    from experiments.run import merge_slices
    print(merge_slices(args.slices, args.output, allow_partial=args.allow_partial))


def report(args) -> None:
    from experiments.report import write_report
    print(write_report(args.out, data_metas()))


def compare(args) -> int:
    from experiments.compare import compare_folders
    differences, files = compare_folders(args.before, args.after, args.rtol, args.only)
    print("\n".join(differences) if differences else
          f"{files} results files: every per_seed value of {args.after} equals {args.before}'s")
    return 1 if differences else 0


def data_metas(paths: DataPaths | None = None) -> dict[str, dict]:
    paths = paths or DATA_PATHS
    metas = {}
    for name, path in (("synthetic-avd", paths.avd_bundle / "meta.json"),
                       ("synthetic-germs", paths.germs_beliefs / "meta.json")):
        if path.is_file():
            metas[name] = json.loads(path.read_text())
    return metas


# ---------------------------------------------------------------------------------------- bench
def bench_mains() -> dict:
    """The benchmarks of `aodjax bench`, in the order they run: name -> main(quick)."""
    from experiments.bench import env, features, germs, history, precompute, render, scale, tam
    return {"env": env.main, "features": features.main, "render": render.main, "precompute": precompute.main,
            "germs": germs.main, "history": history.main, "tam": tam.main, "scale": scale.main}


def expose_cores_as_devices() -> None:
    """One XLA CPU device per core, unless JAX_NUM_CPU_DEVICES is set (make exports 2): ours then gets the
    machine, as the references do. Before JAX is imported."""
    from experiments.bench.parallel import cores
    os.environ.setdefault("JAX_NUM_CPU_DEVICES", str(cores()))


def bench(args) -> None:
    expose_cores_as_devices()
    from experiments.report import bench_table
    mains = bench_mains()
    unknown = [name for name in args.only or () if name not in mains]
    if unknown:
        raise ValueError(f"--only {unknown[0]!r} is not a benchmark; the benchmarks: {', '.join(mains)}")
    for name in args.only or mains:
        print(f"\n=== bench {name}", flush=True)
        mains[name](quick=args.quick)
    path = Path(os.environ.get("AODJAX_RESULTS", "results")) / "bench.json"
    if path.is_file():
        print("\n" + bench_table(json.loads(path.read_text())))


def calibrate(args) -> None:
    from experiments.calibrate import EDGE_KEEP_FILE, EDGE_KEEPS, TEMPERATURES, calibrate as run_calibration, summary
    edge_keeps, temperatures, name = args.edge_keeps, args.temperatures, args.name
    if args.choose_edge_keep:
        edge_keeps, temperatures, name = EDGE_KEEPS, temperatures or TEMPERATURES, name or EDGE_KEEP_FILE
    path, doc = run_calibration(args.bundle, seeds=args.seeds, out_dir=args.out, name=name or "calibration",
                                temperatures=temperatures, apply=args.apply,
                                choose_temperature=args.choose_temperature, edge_keeps=edge_keeps)
    print(summary(doc) + f"\n{path}")


# ------------------------------------------------------------------------------------ train-all
def train_all(args) -> None:
    """Render, precompute, every config of experiments/configs, the report's episode pictures and the report.
    --smoke: the same at the sizes of experiments.smoke, everything under its folder (data, checkpoints,
    results)."""
    from experiments.episodes import report_pictures
    from experiments.report import write_report
    from experiments.run import experiment_configs, run_config
    stages = Stages()
    args.avd_root = args.objects_root = args.bundle = args.germs_beliefs = args.weights = None
    args.image_size = args.detector_train_scans = None
    args.skip_germs = args.force = args.skip_integrity_check = args.full_resolution = False
    args.homes = None
    paths, reduce = DATA_PATHS, None
    if args.smoke:
        from experiments import smoke
        paths, reduce = DataPaths(smoke.ROOT / "data"), smoke.reduce_config
        args.out = args.out or str(smoke.ROOT / "results")
        args.checkpoints = args.checkpoints or str(smoke.ROOT / "checkpoints")
    args.out, args.checkpoints = args.out or "results", args.checkpoints or "checkpoints"
    precompute(args, stages, paths, smoke=args.smoke)
    configs = experiment_configs()
    for i, config in enumerate(configs, 1):
        with stages.stage(f"[{i}/{len(configs)}] experiment {config.stem}"):
            run_config(config, args.out, seeds=args.seeds, resume=args.resume, checkpoint_root=args.checkpoints,
                       reduce=reduce)
    with stages.stage("episode pictures"):
        print(report_pictures(args.out, args.checkpoints, reduce=reduce))
    with stages.stage("report"):
        print(write_report(args.out, data_metas(paths)))
    print("\n" + stages.summary())
    record_train_all(stages, args)


def studies(args) -> None:
    """Every config of experiments/studies (runs that deepen one table of the main job), then the report."""
    from experiments.report import write_report
    from experiments.context import STUDIES_DIR
    from experiments.run import experiment_configs, run_config
    stages = Stages()
    configs = experiment_configs(STUDIES_DIR)
    for i, config in enumerate(configs, 1):
        with stages.stage(f"[{i}/{len(configs)}] study {config.stem}"):
            run_config(config, args.out, seeds=args.seeds, resume=args.resume, checkpoint_root=args.checkpoints)
    print(write_report(args.out, data_metas(DATA_PATHS)))
    print("\n" + stages.summary())


TRAIN_ALL_BUDGET_S = 1800.0   # the budget: render, precompute and every experiment within 30 minutes on 2 cores


def record_train_all(stages: Stages, args) -> None:
    """The stage times of this train-all as the train_all entry of <out>/bench.json."""
    import jax

    from aodjax.results import record_bench
    total = sum(t for _, t, _ in stages.times)
    record_bench("train_all", total, None, "s", "none (the budget: render, precompute and every experiment)",
                 None, args.out, devices=jax.device_count(),
                 stages=[{"stage": name, "seconds": round(t, 1), "cpu_seconds": round(c, 1),
                          **({"parts_seconds": stages.parts[name]} if stages.parts.get(name) else {})}
                         for name, t, c in stages.times],
                 total_seconds=round(total, 1), total_cpu_seconds=round(sum(c for _, _, c in stages.times), 1),
                 budget_seconds=TRAIN_ALL_BUDGET_S,
                 within_budget=total <= TRAIN_ALL_BUDGET_S, seeds=args.seeds, resumed=bool(args.resume))


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="aodjax", description=__doc__.splitlines()[0],
                                     formatter_class=argparse.ArgumentDefaultsHelpFormatter)
    sub = parser.add_subparsers(dest="command", required=True)
    fmt = argparse.ArgumentDefaultsHelpFormatter

    def data_options(p):
        p.add_argument("--workers", type=int, default=2, help="parallel processes for rendering")
        p.add_argument("--backbone", default=None,
                       help="backbone of the AVD view features (default: the synthetic default in precompute.pipeline)")

    p = sub.add_parser("precompute", formatter_class=fmt,
                       help="render the synthetic data (when no path is given) and build the array bundles")
    p.add_argument("--avd-root", help="a real AVD root (scan folders + instance_id_map.txt) instead of the synthetic homes")
    p.add_argument("--objects-root", help="folder of instance images (annotations.json) to train the detector on")
    p.add_argument("--bundle", help="where the AVD bundle goes (default data/bundles/<root name>)")
    p.add_argument("--weights", help="backbone weights: a file in torchvision's layout (safetensors/npz), "
                                     "'seeded-init', or 'trained-on-synthetic' (trained by precompute on the "
                                     "object images); default: precompute.pipeline.DEFAULT_WEIGHTS")
    p.add_argument("--image-size", type=int, help="backbone input size (default: 112 for resnet18, 224 otherwise)")
    p.add_argument("--detector-train-scans", nargs="+",
                   help="train the detector on these scans' box crops instead of object images")
    p.add_argument("--force", action="store_true", help="rebuild a bundle that is already complete")
    p.add_argument("--skip-integrity-check", action="store_true",
                   help="skip reading every input image before the backbone runs (recorded in meta.json; a damaged "
                        "image then stops the feature pass when it is reached)")
    p.add_argument("--homes", help="size of the synthetic homes, a name of precompute/synth/avd_layout.py "
                                   "HOME_SCALES (default: its DEFAULT_HOMES)")
    p.add_argument("--full-resolution", action="store_true",
                   help="render the synthetic images at the real AVD's 1920x1080 (default: 384x216)")
    p.add_argument("--germs-beliefs", help="folder of the public GERMS belief pickles instead of synthetic GERMS")
    p.add_argument("--skip-germs", action="store_true", help="only the AVD bundle")
    data_options(p)
    p.set_defaults(func=precompute)

    def run_options(p, many=True):
        p.add_argument("configs", nargs="+" if many else 1, metavar="CONFIG",
                       help="experiment config(s), e.g. experiments/configs/tam_table3.toml")
        p.add_argument("--seeds", type=int, help="number of seeds (overrides [run] seeds of the config)")
        p.add_argument("--out", default="results", help="results folder")
        p.add_argument("--checkpoints", default="checkpoints", help="checkpoint folder (orbax)")

    p = sub.add_parser("train", formatter_class=fmt, help="run experiment configs (all seeds vmapped, sharded over devices)")
    run_options(p)
    p.add_argument("--resume", action="store_true", help="continue from the last checkpoint of a killed run")
    p.set_defaults(func=train)

    p = sub.add_parser("sweep", formatter_class=fmt,
                       help="one config over a slice of its seeds, for spreading a sweep over independent jobs")
    run_options(p)
    p.add_argument("--slice", help="i/n: run the i-th of n contiguous seed blocks (then `aodjax merge`)")
    p.add_argument("--resume", action="store_true", help="continue from the last checkpoint")
    p.set_defaults(func=train)

    p = sub.add_parser("merge", formatter_class=fmt, help="combine the results files of seed slices")
    p.add_argument("slices", nargs="+", help="results/<name>.slice-i-of-n.json files")
    p.add_argument("--output", required=True, help="merged results file, e.g. results/tam_table3.json")
    p.add_argument("--allow-partial", action="store_true",
                   help="merge an incomplete set of slices; the result is labelled partial")
    p.set_defaults(func=merge)

    p = sub.add_parser("eval", formatter_class=fmt,
                       help="rebuild the results of configs from their finished checkpoints, without training")
    run_options(p)
    p.set_defaults(func=evaluate)

    p = sub.add_parser("episodes", formatter_class=fmt,
                       help="draw test episodes of a finished run or of a floor, one PNG each (experiments/episodes.py)")
    p.add_argument("config", metavar="CONFIG", help="experiment config, e.g. experiments/configs/tam_table3.toml")
    p.add_argument("--method", help="a method or floor of the config (default: the paper's headline: TAM, Ours3, DQL)")
    p.add_argument("--seed", type=int, default=0, help="which seed of the run")
    p.add_argument("--tasks", nargs="+", default=["first-success", "first-failure"],
                   help="test tasks: indices, first-success, first-failure, sample:N[:SEED] (N drawn with SEED)")
    p.add_argument("--split", type=int, help="history: the split (default: the config's first)")
    p.add_argument("--scenes", help="history: unknown (the split's test scans, default) or known (its training scans)")
    p.add_argument("--arm", help="GERMS: the arm (default: the config's first)")
    p.add_argument("--out", default="results", help="results folder (the TAM cache of trained states is under it)")
    p.add_argument("--checkpoints", default="checkpoints", help="checkpoint folder of the finished run")
    p.add_argument("--to", help="folder of the pictures (default: OUT/episodes)")
    p.add_argument("--avd-root", help="AVD root of the view images (default: the bundle's, from its meta.json)")
    p.set_defaults(func=episodes)

    p = sub.add_parser("report", formatter_class=fmt, help="write results/report.md from the results files")
    p.add_argument("--out", default="results", help="results folder")
    p.set_defaults(func=report)

    p = sub.add_parser("compare", formatter_class=fmt,
                       help="compare the per-seed values of two results folders (exit status 1 if any differs)")
    p.add_argument("before", help="results folder, e.g. a clone's committed results/")
    p.add_argument("after", help="results folder of a rerun")
    p.add_argument("--only", nargs="*", help="experiment names to compare (default: every results file of BEFORE)")
    p.add_argument("--rtol", type=float, default=0.0, help="relative tolerance (0: identical values)")
    p.set_defaults(func=compare)

    p = sub.add_parser("studies", formatter_class=fmt,
                       help="run the studies of experiments/studies (they deepen one table; train-all leaves them out)")
    p.add_argument("--out", default="results", help="results folder")
    p.add_argument("--checkpoints", default="checkpoints", help="checkpoint folder")
    p.add_argument("--seeds", type=int, default=None, help="seeds per config (default: each config's)")
    p.add_argument("--resume", action="store_true", help="continue killed runs from their checkpoints")
    p.set_defaults(func=studies)

    p = sub.add_parser("calibrate", formatter_class=fmt,
                       help="the history paper's floors (Random, Forward) per test scan of a bundle beside the real AVD's")
    p.add_argument("--bundle", default=str(DATA_PATHS.avd_bundle), help="bundle folder")
    p.add_argument("--seeds", type=int, default=5)
    p.add_argument("--out", default="results", help="results folder")
    p.add_argument("--name", default=None, help="results file name (<out>/<name>.json; default calibration, or "
                                                "calibration_edge_keep with --choose-edge-keep; the report shows "
                                                "both)")
    p.add_argument("--temperatures", nargs="+", type=float, default=None,
                   help="candidate detector temperatures: the floors at each, the one passing the most checks kept")
    p.add_argument("--apply", action="store_true",
                   help="write the scores at the chosen temperature into the bundle (with --temperatures)")
    p.add_argument("--choose-temperature", action="store_true",
                   help="--temperatures experiments.calibrate.TEMPERATURES --apply: what make precompute does "
                        "for the synthetic homes")
    p.add_argument("--edge-keeps", nargs="+", type=float, default=None,
                   help="candidate HomeScale.edge_keep values (synthetic homes: the share of free paths between grid "
                        "points that are moves), each with every temperature, for every home and per home with test "
                        "scans; nothing is applied")
    p.add_argument("--choose-edge-keep", action="store_true",
                   help="--edge-keeps experiments.calibrate.EDGE_KEEPS with its TEMPERATURES (unless --temperatures), "
                        "into <out>/calibration_edge_keep.json: the search HOME_SCALES' edge_keep and "
                        "edge_keep_by_home are set from")
    p.set_defaults(func=calibrate)

    p = sub.add_parser("bench", formatter_class=fmt, help="run the benchmarks and print results/bench.json as a table")
    p.add_argument("--quick", action="store_true", help="small sizes (a smoke run)")
    p.add_argument("--only", nargs="*", help="benchmarks to run (experiments/bench/<name>.py): env, features, render, precompute, germs, history, tam, scale")
    p.set_defaults(func=bench)

    p = sub.add_parser("train-all", formatter_class=fmt,
                       help="render, precompute, run every experiment config and write the report")
    data_options(p)
    p.add_argument("--seeds", type=int, help="override the seeds of every config")
    p.add_argument("--out", help="results folder (default: results; with --smoke, smoke/results)")
    p.add_argument("--checkpoints", help="checkpoint folder (orbax; default: checkpoints, with --smoke smoke/checkpoints)")
    p.add_argument("--resume", action="store_true", help="continue killed experiments from their checkpoints")
    p.add_argument("--smoke", action="store_true",
                   help="the whole job on small data and reduced sizes (experiments/smoke.py), all under smoke/")
    p.set_defaults(func=train_all)
    return parser


# The commands that compile sweeps: every experiment compiles its init, chunk and evaluate programs, and
# experiments that share settings compile the same ones. Not bench: it reports first-call (compile) times.
COMPILING_COMMANDS = ("precompute", "train", "sweep", "eval", "episodes", "train-all", "studies")


def use_compilation_cache() -> str | None:
    """JAX's persistent compilation cache: every XLA program is read from disk by every later compile of the
    same program, in this process or another (the configs of train-all compile many of the same small
    programs; JAX's default keeps only those that took a second, unless JAX_PERSISTENT_CACHE_MIN_COMPILE_TIME_SECS
    says otherwise). The folder is JAX_COMPILATION_CACHE_DIR when set, else AODJAX_COMPILE_CACHE (default
    .cache/xla; empty: no cache). A cached program is the same executable, so no result changes. Returns
    the folder in use."""
    import jax
    if "JAX_PERSISTENT_CACHE_MIN_COMPILE_TIME_SECS" not in os.environ:
        jax.config.update("jax_persistent_cache_min_compile_time_secs", 0)
    if os.environ.get("JAX_COMPILATION_CACHE_DIR"):
        return os.environ["JAX_COMPILATION_CACHE_DIR"]
    folder = os.environ.get("AODJAX_COMPILE_CACHE", ".cache/xla")
    if not folder:
        return None
    folder = str(Path(folder).absolute())
    jax.config.update("jax_compilation_cache_dir", folder)
    return folder


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    if args.command in COMPILING_COMMANDS:
        use_compilation_cache()
    from aodjax.config import ConfigError
    from aodjax.graph import BundleError
    from aodjax.sweep import TrainingDiverged
    expected = (ConfigError, BundleError, TrainingDiverged, FileNotFoundError, PermissionError, ValueError)
    try:
        status = args.func(args)
    except expected as e:
        if os.environ.get("AODJAX_DEBUG"):
            raise
        print(f"aodjax {args.command}: error: {e}", file=sys.stderr)
        return 2
    except OSError as e:  # e.g. a full disk or an unwritable results folder
        where = f"{e.filename}: " if e.filename else ""
        print(f"aodjax {args.command}: error: {where}{e.strerror or e}", file=sys.stderr)
        return 2
    return status or 0


if __name__ == "__main__":
    sys.exit(main())
