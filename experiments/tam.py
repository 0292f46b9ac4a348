"""The TAM paper's experiments (Liu et al. 2023) on an AVD bundle: Tables 3, 5, 6, 7, Figs. 7, 8, and the two
readings of the action memory beside the Random and Forward floors.

Every experiment trains its methods x seeds in one sweep (aodjax.sweep: one `jit(vmap(...))` over runs,
sharded over the XLA devices), tests them from every test task with the configured test policy
(aodjax.agents.dqn.TEST_POLICIES, test network and detector accuracy) and writes
results/<name>.json (../shared/docs/results.md) with the paper's numbers beside ours in `published`.
The paper's numbers come from the real AVD; on the synthetic bundle they are a reference only, and every
title says which data ours come from.

Config tables (experiments/configs/tam_*.toml): [data] (DataSettings), [agent] (dqn.Config), [hparams]
(dqn.HParams scalars shared by every method: lr, gamma, epsilon, oda, test_oda) and [sweep] (SweepSettings:
the methods, and the ODA values, state spaces or floors the experiment varies; a key the runner does not
use is an error).

Runs of the same setting and seed in two experiments (TAM in Table 3 and in Table 7, say) draw the same
random numbers, but their float results can differ in the last bits with what they are batched with (the
batched matmuls reassociate), and training amplifies that: such rows agree as samples, not digit for digit.
"""

from __future__ import annotations

import dataclasses
import time
from pathlib import Path

import jax
import numpy as np

from aodjax.agents import baselines, dqn
from aodjax.bundle import load_avd_bundle
from aodjax.config import ConfigError, check_keys, dataclass_from_table
from aodjax.results import read_experiment, row, save_figure, write_experiment
from aodjax.sweep import run_sweep, seeds_of_slice

TAM_TRAIN_SCANS = ("Home_001_1", "Home_002_1", "Home_003_1", "Home_004_1", "Home_004_2", "Home_005_1",
                   "Home_006_1", "Home_008_1", "Home_014_1", "Home_014_2")
TAM_TEST_SCANS = ("Home_001_2", "Home_005_2")
HPARAM_RANGES = {"lr": (0.0, None), "gamma": (0.0, 1.0), "epsilon": (0.0, 1.0), "oda": (0.0, 1.0),
                 "test_oda": (0.0, 1.0)}   # lr > 0; the others in [0, 1]
DEFAULT_BUDGET = 100
ODA_READINGS = ("test", "train_and_test")  # Table 5: boxes drawn at the ODA at test only (the paper's words:
# "our model was tested with different ODAs"; one model trained at [hparams] oda), or in training and test


@dataclasses.dataclass(frozen=True)
class DataSettings:
    bundle: str = "data/bundles/synthetic-avd"
    state_space: str = "rgb+box"
    train_scans: tuple[str, ...] = TAM_TRAIN_SCANS
    test_scans: tuple[str, ...] = TAM_TEST_SCANS
    train_episode_steps: int = 100       # truncation of a training episode (Algorithm 1 has none)
    normalisation: str = "balanced"     # dqn.NORMALISATIONS; "none" is the paper's printed model

    def __post_init__(self):
        if self.normalisation not in dqn.NORMALISATIONS:
            raise ValueError(f"normalisation {self.normalisation!r} is not one of {', '.join(dqn.NORMALISATIONS)}")
        if self.state_space not in dqn.STATE_SPACES:
            raise ValueError(f"state_space {self.state_space!r} is not one of {', '.join(dqn.STATE_SPACES)}")


@dataclasses.dataclass(frozen=True)
class SweepSettings:
    methods: tuple[str, ...] = ("TAM",)
    oda: tuple[float, ...] = ()            # Table 5: one setting per (method, ODA, reading)
    oda_readings: tuple[str, ...] = ODA_READINGS   # Table 5: ODA_READINGS
    state_spaces: tuple[str, ...] = ()     # Table 6: one sweep per state space
    floors: tuple[str, ...] = ()           # "Random", "Forward": evaluated, not trained
    evaluate_every: int = 0                # chunks between test evaluations (Fig. 8); 0 = at the end

    def __post_init__(self):
        if not self.methods:
            raise ValueError("methods is empty")
        for value in self.oda:
            if not 0.0 <= value <= 1.0:
                raise ValueError(f"oda {value!r} is not in [0, 1]")
        for reading in self.oda_readings:
            if reading not in ODA_READINGS:
                raise ValueError(f"oda reading {reading!r} is not one of {', '.join(ODA_READINGS)}")
        for method in self.methods:
            if method not in dqn.METHODS:
                raise ValueError(f"method {method!r} is not one of {', '.join(dqn.METHODS)}")
        for floor in self.floors:
            if floor not in baselines.BASELINES:
                raise ValueError(f"floor {floor!r} is not one of {', '.join(baselines.BASELINES)}")
        for space in self.state_spaces:
            if space not in dqn.STATE_SPACES:
                raise ValueError(f"state space {space!r} is not one of {', '.join(dqn.STATE_SPACES)}")


# Published numbers (real AVD): (SR Home_001_2, SR Home_005_2, SR average, AS ..., AS ..., AS average)
PUBLISHED = {
    "Table 3": {"DQN": (0.1984, 0.7229, 0.4607, 26.1421, 21.6625, 23.9023),
                "DDQN": (0.3669, 0.8705, 0.6187, 28.5379, 18.2388, 23.3884),
                "D3QN": (0.1294, 0.8223, 0.4759, 28.1935, 19.7875, 23.9905),
                "DQN_dueling": (0.2559, 0.9494, 0.6027, 23.0592, 18.0036, 20.5314),
                "TAM": (0.6020, 0.9849, 0.7935, 24.1997, 17.8532, 21.0265)},
    "Table 5": {0.7: (0.47, 0.69, 0.58, 22.94, 13.88, 18.41), 0.8: (0.54, 0.80, 0.67, 22.80, 13.86, 18.33),
                0.9: (0.61, 0.88, 0.75, 22.81, 13.80, 18.31), 1.0: (0.67, 1.00, 0.84, 22.79, 13.88, 18.34)},
    "Table 6": {"rgb+box": (0.6747, 0.9970, 0.8359, 22.7858, 13.8761, 18.3310),
                "depth+box": (0.4730, 0.9398, 0.7064, 26.4076, 19.5962, 23.0019),
                "rgb+depth+box": (0.5815, 0.8102, 0.6959, 26.5360, 19.4572, 22.9966)},
    "Table 7": {"RTA": (0.58, 0.99, 0.79, 22.77, 13.98, 18.38), "TAM": (0.67, 1.00, 0.84, 22.79, 13.88, 18.34)},
}


# ------------------------------------------------------------------------------------------ settings
def _settings(cfg: dict):
    """The config's tables, checked; [sweep] may hold only the keys its runner uses (RUNNER_SWEEP_KEYS)."""
    path = cfg.get("_path", "config")
    sweep_keys, required = RUNNER_SWEEP_KEYS[cfg["experiment"]["runner"]]
    check_keys(cfg, {"experiment", "run", "data", "agent", "hparams", "sweep", "_path"}, path)
    data = dataclass_from_table(DataSettings, cfg.get("data"), f"{path}: [data]")
    check_keys(cfg.get("sweep", {}), sweep_keys, f"{path}: [sweep] ({cfg['experiment']['runner']} runner)")
    sweep = dataclass_from_table(SweepSettings, cfg.get("sweep"), f"{path}: [sweep]")
    for key in required:
        if not cfg.get("sweep", {}).get(key):
            raise ConfigError(f"{path}: [sweep] {key} is missing or empty ({cfg['experiment']['runner']} runner)")
    hparams = dict(cfg.get("hparams", {}))
    check_keys(hparams, HPARAM_RANGES, f"{path}: [hparams]")
    for key, value in hparams.items():
        if not isinstance(value, (int, float)) or isinstance(value, bool):
            raise ConfigError(f"{path}: [hparams] {key} = {value!r} is not a number")
        low, high = HPARAM_RANGES[key]
        if not (value > low if key == "lr" else low <= value <= high):
            raise ConfigError(f"{path}: [hparams] {key} = {value!r} is out of range "
                              f"({'> 0' if key == 'lr' else f'[{low:g}, {high:g}]'})")
    agent_table = {"num_test_groups": len(data.test_scans), **cfg.get("agent", {})}
    agent = dataclass_from_table(dqn.Config, agent_table, f"{path}: [agent]")
    if agent.num_test_groups != len(data.test_scans):
        raise ConfigError(f"{path}: [agent] num_test_groups must equal the number of test scans")
    return data, agent, sweep, hparams


def _load(data: DataSettings, state_space: str | None = None):
    bundle = load_avd_bundle(data.bundle)
    state_space = state_space or data.state_space
    missing = [m for m in dqn.STATE_SPACES[state_space] if m not in bundle.features]
    if missing:
        raise ConfigError(f"{data.bundle}: state space {state_space!r} needs {missing[0]!r} features; the bundle "
                          f"has {', '.join(sorted(bundle.features)) or 'none'}")
    tam_data, summary = dqn.make_data(
        bundle.graph, bundle.features, state_space, data.train_scans, data.test_scans,
        scores=bundle.scores, train_episode_steps=data.train_episode_steps,
        normalisation=data.normalisation)
    return bundle, tam_data, summary


def _progress(label: str):
    from tqdm import tqdm
    bar = tqdm(desc=label, unit="chunk", leave=False)

    def on_chunk(done, total):
        bar.total = total
        bar.n = done
        bar.refresh()
        if done == total:
            bar.close()
    return on_chunk


def _sweep(cfg, agent: dqn.Config, tam_data, settings: list[dqn.HParams], label: str, evaluate_every=0):
    run = cfg["run"]
    seeds = seeds_of_slice(run["seeds"], run.get("slice"))
    checkpoint_dir = run.get("checkpoint_dir")
    if checkpoint_dir is not None:
        checkpoint_dir = Path(checkpoint_dir) / label.replace("+", "_")
    start = time.perf_counter()
    result = run_sweep(dqn.make_train(agent), tam_data, settings, seeds, base_seed=run.get("base_seed", 0),
                       checkpoint_dir=checkpoint_dir, resume=run.get("resume", False),
                       checkpoint_every=run.get("checkpoint_every", 1), evaluate_every=evaluate_every or None,
                       on_chunk=_progress(label))
    return result, seeds, time.perf_counter() - start


def _per_setting(tree, runs, setting):
    """Leaves [R, ...] -> the rows of one setting, seeds in order: [S, ...]."""
    index = [i for i, r in enumerate(runs) if r.setting == setting]
    return jax.tree.map(lambda x: np.asarray(x)[index], tree)


# ------------------------------------------------------------------------------------------- rows
def test_rows(evaluation: dict, method: str, scans, budgets, **where) -> list[dict]:
    """Result rows of one method from per-seed evaluations (leaves [S, G, B] or [S, G]): SR at every budget,
    AS and SPL at the default budget, per test scan and for the scans' average (the paper's "Average" is
    the mean of the two scans), and optimal_AS per scan."""
    rows = []
    for metric in ("SR", "AS", "SPL"):
        values = np.asarray(evaluation[metric], np.float64)
        for bi, budget in enumerate(budgets):
            if metric != "SR" and budget != _default_budget(budgets):
                continue
            per_scan = values[:, :, bi]
            for g, scan in enumerate(scans):
                rows.append(row(method, metric, per_scan[:, g], scan=scan, budget=budget, **where))
            with np.errstate(all="ignore"):
                average = np.nanmean(per_scan, 1) if metric == "AS" else per_scan.mean(1)
            rows.append(row(method, metric, average, scan="average", budget=budget, **where))
    optimal = np.asarray(evaluation["optimal_AS"], np.float64)
    for g, scan in enumerate(scans):
        rows.append(row(method, "optimal_AS", optimal[:, g], scan=scan, **where))
    rows.append(row(method, "optimal_AS", optimal.mean(1), scan="average", **where))
    return rows


def _default_budget(budgets) -> int:
    return DEFAULT_BUDGET if DEFAULT_BUDGET in budgets else max(budgets)


def published_rows(table: str, label_key: str, scans) -> list[dict]:
    """The paper's cells of `table` (real AVD), keyed like our rows (label_key: method, oda, state_space)."""
    out = []
    for label, values in PUBLISHED[table].items():
        where = {"method": "TAM", label_key: label} if label_key != "method" else {"method": label}
        for m, metric in enumerate(("SR", "AS")):
            for s, scan in enumerate(list(TAM_TEST_SCANS) + ["average"]):
                if scan in scans or scan == "average":
                    out.append({**where, "scan": scan, "metric": metric, "value": values[3 * m + s],
                                "dataset": "real AVD"})
    return out


def _payload(reproduces: str, bundle, data: DataSettings, agent: dqn.Config, seeds, rows, published, summary, seconds, **extra):
    return {"paper": "TAM", "reproduces": reproduces,
            "dataset": {"name": bundle.path.name, "synthetic": bool(bundle.meta.get("synthetic", True)),
                        "bundle": str(data.bundle), "scans_train": list(data.train_scans),
                        "scans_test": list(data.test_scans), "state_space": data.state_space,
                        "normalisation": data.normalisation, "tasks": summary},
            "backbone": {"name": bundle.backbone, "weights": bundle.weights},
            "test_policy": agent.test_policy, "test_network": agent.test_network,
            "budget": _default_budget(agent.budgets), "seeds": len(seeds), "rows": rows, "published": published,
            "train_seconds": seconds, **extra}


def _hparams(method: str, shared: dict, **overrides) -> dqn.HParams:
    return dqn.hparams_for(method, **{**shared, **overrides})


def _final(result) -> dict:
    return jax.tree.map(lambda x: np.asarray(x)[:, -1], result.evaluations)


# ------------------------------------------------------------------------------------- experiments
def methods_table(cfg: dict, out_dir: Path) -> Path:
    """Methods trained side by side and tested after the last chunk, with the floors: Table 3 (the five
    DQN-based methods after 4650 learning steps) and the readings of the action memory."""
    data, agent, sweep, shared = _settings(cfg)
    bundle, tam_data, summary = _load(data)
    settings = [_hparams(m, shared) for m in sweep.methods]
    result, seeds, seconds = _sweep(cfg, agent, tam_data, settings, "methods")
    final = _final(result)
    rows = [r for i, m in enumerate(sweep.methods)
            for r in test_rows(_per_setting(final, result.runs, i), m, data.test_scans, agent.budgets)]
    rows += floor_rows(sweep.floors, tam_data, agent, shared, seeds, cfg["run"].get("base_seed", 0), data.test_scans)
    reproduces = cfg["experiment"].get("reproduces", "")
    published = published_rows("Table 3", "method", data.test_scans) if reproduces == "Table 3" else []
    payload = _payload(reproduces, bundle, data, agent, seeds, rows, published, summary, seconds,
                       learning_steps=agent.chunk_steps * agent.num_chunks)
    return write_experiment(cfg["run"].get("results_name", cfg["experiment"]["name"]), payload, out_dir)


def table5_oda(cfg: dict, out_dir: Path) -> Path:
    """Table 5: the detector accuracy (ODA) of the observed box, 0.7 .. 1.0, in both ODA_READINGS. "test":
    one model per (method, seed), trained at [hparams] oda, tested at every ODA; "train_and_test": one
    model per (method, ODA, seed), trained and tested at that ODA."""
    data, agent, sweep, shared = _settings(cfg)
    bundle, tam_data, summary = _load(data)
    trained = [(m, reading, oda) for m in sweep.methods for reading in sweep.oda_readings
               for oda in ((None,) if reading == "test" else sweep.oda)]
    settings = [_hparams(m, shared) if oda is None else _hparams(m, shared, oda=oda, test_oda=oda)
                for m, _, oda in trained]
    result, seeds, seconds = _sweep(cfg, agent, tam_data, settings, "oda")
    final = _final(result)
    test_at = jax.jit(jax.vmap(dqn.make_train(agent).evaluate, in_axes=(0, 0, None)))
    rows = []
    for i, (m, reading, oda) in enumerate(trained):
        if oda is not None:
            rows += test_rows(_per_setting(final, result.runs, i), m, data.test_scans, agent.budgets, oda=oda,
                              oda_reading=reading)
            continue
        index = np.asarray([k for k, r in enumerate(result.runs) if r.setting == i])
        states = jax.tree.map(lambda x: x[index], result.state)          # seeds in order (keys stay typed)
        for test_oda in sweep.oda:
            hparams = jax.tree.map(lambda x: np.broadcast_to(x, (len(seeds),) + np.shape(x)),
                                   settings[i].replace(test_oda=np.float32(test_oda)))
            rows += test_rows(jax.device_get(test_at(states, hparams, tam_data)), m, data.test_scans,
                              agent.budgets, oda=test_oda, oda_reading=reading)
    payload = _payload("Table 5", bundle, data, agent, seeds, rows, published_rows("Table 5", "oda", data.test_scans),
                       summary, seconds)
    return write_experiment(cfg["run"].get("results_name", cfg["experiment"]["name"]), payload, out_dir)


def table6_state(cfg: dict, out_dir: Path) -> Path:
    """Table 6: the state space, rgb+box, depth+box, rgb+depth+box (one sweep each: the input width differs)."""
    data, agent, sweep, shared = _settings(cfg)
    rows, seconds, summaries = [], 0.0, {}
    for space in sweep.state_spaces:
        bundle, tam_data, summaries[space] = _load(data, space)
        settings = [_hparams(m, shared) for m in sweep.methods]
        result, seeds, took = _sweep(cfg, agent, tam_data, settings, space)
        seconds += took
        final = _final(result)
        rows += [r for i, m in enumerate(sweep.methods) for r in
                 test_rows(_per_setting(final, result.runs, i), m, data.test_scans, agent.budgets, state_space=space)]
    payload = _payload("Table 6", bundle, data, agent, seeds, rows,
                       published_rows("Table 6", "state_space", data.test_scans), summaries, seconds)
    payload["dataset"]["state_space"] = list(sweep.state_spaces)       # the file covers every swept space
    return write_experiment(cfg["run"].get("results_name", cfg["experiment"]["name"]), payload, out_dir)


def table7_fig8(cfg: dict, out_dir: Path) -> Path:
    """Table 7 and Fig. 8: RTA vs TAM tested every `chunk_steps` (465) learning steps; Table 7 = the best
    evaluation of each seed (by average SR), Fig. 8 = SR against learning steps."""
    data, agent, sweep, shared = _settings(cfg)
    bundle, tam_data, summary = _load(data)
    settings = [_hparams(m, shared) for m in sweep.methods]
    result, seeds, seconds = _sweep(cfg, agent, tam_data, settings, "curves", sweep.evaluate_every or 1)
    steps = [c * agent.chunk_steps for c in result.evaluation_chunks]
    rows = []
    for i, m in enumerate(sweep.methods):
        curve = _per_setting(jax.tree.map(np.asarray, result.evaluations), result.runs, i)   # [S, E, G, B]
        best = curve["SR"][..., agent.budgets.index(_default_budget(agent.budgets))].mean(-1).argmax(1)
        best_eval = jax.tree.map(lambda x: x[np.arange(x.shape[0]), best], curve)
        rows += test_rows(best_eval, m, data.test_scans, agent.budgets, selection="best")
        rows.append(row(m, "best_learning_steps", np.asarray(steps)[best], scan="average"))
        for e, step in enumerate(steps):
            at = jax.tree.map(lambda x: x[:, e], curve)
            rows += [r for r in test_rows(at, m, data.test_scans, agent.budgets, step=step)
                     if r["metric"] == "SR" and r["budget"] == _default_budget(agent.budgets)]
    out = Path(out_dir)
    plot_fig8(rows, list(data.test_scans) + ["average"], sweep.methods, out / "tam_fig8.png")
    payload = _payload("Table 7, Fig. 8", bundle, data, agent, seeds, rows,
                       published_rows("Table 7", "method", data.test_scans), summary, seconds,
                       plots=["tam_fig8.png"], evaluation_steps=steps)
    return write_experiment(cfg["run"].get("results_name", cfg["experiment"]["name"]), payload, out_dir)


def fig7(cfg: dict, out_dir: Path) -> Path:
    """Fig. 7: per learning step t, transitions learnt T = t * n_bs, positive ones PT = sum Numb(PT_t),
    PTPM = Numb(PT_t) / n_bs (Eq. 13) and PTPB = PT / T (Eq. 14), for RTA and TAM."""
    data, agent, sweep, shared = _settings(cfg)
    bundle, tam_data, summary = _load(data)
    settings = [_hparams(m, shared) for m in sweep.methods]
    result, seeds, seconds = _sweep(cfg, agent, tam_data, settings, "transitions")
    rows = []
    for i, m in enumerate(sweep.methods):
        positives = _per_setting(result.metrics["batch_positives"], result.runs, i)
        positives = positives.reshape(positives.shape[0], -1).astype(np.float64)   # [S, learning steps]
        t = np.arange(1, positives.shape[1] + 1)
        curves = {"T": np.broadcast_to(t * agent.batch_size, positives.shape), "PT": positives.cumsum(1),
                  "PTPM": positives / agent.batch_size,
                  "PTPB": positives.cumsum(1) / (t * agent.batch_size)}
        for metric, values in curves.items():
            rows += [row(m, metric, values[:, k], step=int(t[k])) for k in range(len(t))]
    out = Path(out_dir)
    plot_fig7(rows, sweep.methods, out / "tam_fig7.png")
    payload = _payload("Fig. 7", bundle, data, agent, seeds, rows, [], summary, seconds, plots=["tam_fig7.png"])
    return write_experiment(cfg["run"].get("results_name", cfg["experiment"]["name"]), payload, out_dir)


def floor_rows(floors, tam_data: dqn.TamData, agent: dqn.Config, shared: dict, seeds, base_seed: int,
               scans) -> list[dict]:
    """The floors (aodjax.agents.baselines.BASELINES) from every test task, one evaluation per seed."""
    rows = []
    keys = jax.vmap(lambda s: jax.random.fold_in(jax.random.key(base_seed), s))(np.asarray(seeds))
    env = tam_data.env.replace(oda=np.float32(shared.get("test_oda", shared.get("oda", 1.0))))
    for name in floors:
        act = baselines.BASELINES[name]

        def evaluate(key, env, tam_data, act=act):
            steps = dqn.steps_to_end(lambda k, obs: act(None, k, obs, 0)[1], key, env, tam_data.test_view,
                                     tam_data.test_target, max(agent.budgets))
            return dqn.evaluation_metrics(steps, tam_data.test_optimal, tam_data.test_group,
                                          agent.num_test_groups, agent.budgets)

        evaluations = jax.jit(jax.vmap(evaluate, in_axes=(0, None, None)))(keys, env, tam_data)
        rows += test_rows(evaluations, name, scans, agent.budgets)
    return rows


# ------------------------------------------------------------------------------------------- plots
def _curve(rows, method, metric, **where):
    selected = sorted((r for r in rows if r["method"] == method and r["metric"] == metric and "step" in r
                       and all(r.get(k) == v for k, v in where.items())), key=lambda r: r["step"])
    return (np.array([r["step"] for r in selected]), np.array([r["mean"] for r in selected]),
            np.array([r["ci95"] for r in selected]))


def plot_fig8(rows, scans, methods, path: Path) -> None:
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    fig, axes = plt.subplots(1, len(scans), figsize=(4.2 * len(scans), 3.4), sharey=True)
    for ax, scan in zip(np.atleast_1d(axes), scans):
        for method in methods:
            x, mean, ci = _curve(rows, method, "SR", scan=scan)
            ax.plot(x, mean, marker=".", label=method)
            ax.fill_between(x, mean - np.nan_to_num(ci), mean + np.nan_to_num(ci), alpha=0.2)
        ax.set_title(f"{scan} (synthetic AVD)")
        ax.set_xlabel("learning steps")
    np.atleast_1d(axes)[0].set_ylabel("SR (mean, 95% CI over seeds)")
    np.atleast_1d(axes)[0].legend()
    fig.suptitle("Fig. 8 on synthetic AVD: test SR of RTA and TAM during training")
    fig.tight_layout()
    save_figure(fig, path, dpi=120)


def plot_fig7(rows, methods, path: Path) -> None:
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    fig, axes = plt.subplots(1, len(methods), figsize=(5 * len(methods), 3.6), squeeze=False)
    for ax, method in zip(axes[0], methods):
        for metric in ("T", "PT"):
            x, mean, _ = _curve(rows, method, metric)
            ax.plot(x, mean, label=metric)
        ax.set_xlabel("learning step")
        ax.set_ylabel("transitions learnt")
        twin = ax.twinx()
        for metric, style in (("PTPM", ":"), ("PTPB", "--")):
            x, mean, _ = _curve(rows, method, metric)
            twin.plot(x, mean, style, label=metric, color="tab:red" if metric == "PTPB" else "tab:green")
        twin.set_ylim(0, 0.5)
        twin.set_ylabel("proportion")
        ax.set_title(f"{method} (synthetic AVD)")
        lines = ax.get_legend_handles_labels()
        twins = twin.get_legend_handles_labels()
        ax.legend(lines[0] + twins[0], lines[1] + twins[1], loc="upper left", fontsize=8)
    fig.suptitle("Fig. 7 on synthetic AVD: T, PT, PTPM (Eq. 13), PTPB (Eq. 14)")
    fig.tight_layout()
    save_figure(fig, path, dpi=120)


# ------------------------------------------------------------------------------------------ report
def _cell(rows, interval: bool = True, **where) -> str:
    for r in rows:
        if all(r.get(k) == v for k, v in where.items()):
            if not np.isfinite(r["mean"]):
                return "n/a"
            ci = f" ± {r['ci95']:.2f}" if interval and np.isfinite(r["ci95"]) else ""
            return f"{r['mean']:.2f}{ci}"
    return ""


def _published_cell(published, **where) -> str:
    for p in published:
        if all(p.get(k) == v for k, v in where.items()):
            return f"{p['value']:.2f}"
    return ""


def _methods_table(doc, label_key: str, labels, extra: dict | None = None) -> list[str]:
    rows, published = doc["rows"], doc.get("published", [])
    scans = doc["dataset"]["scans_test"]
    budget = doc.get("budget", DEFAULT_BUDGET)
    other_budgets = sorted({r["budget"] for r in rows if r["metric"] == "SR" and "budget" in r} - {budget})
    head = ([f"SR {s}" for s in scans] + ["SR average"] + [f"SR@{b} average" for b in other_budgets]
            + [f"AS {s}" for s in scans] + ["AS average", "SPL average", "optimal AS average"])
    has_published = bool(published)
    if has_published:
        head += ["paper SR average (real AVD)", "paper AS average (real AVD)"]
    lines = [f"| {label_key} | " + " | ".join(head) + " |", "|---" * (len(head) + 1) + "|"]
    for label in labels:
        where = {label_key: label, **(extra or {})}
        if label_key != "method":
            where.setdefault("method", "TAM")
        cells = [_cell(rows, metric="SR", scan=s, budget=budget, **where) for s in scans]
        cells.append(_cell(rows, metric="SR", scan="average", budget=budget, **where))
        cells += [_cell(rows, metric="SR", scan="average", budget=b, **where) for b in other_budgets]
        cells += [_cell(rows, metric="AS", scan=s, budget=budget, **where) for s in scans]
        cells += [_cell(rows, metric="AS", scan="average", budget=budget, **where),
                  _cell(rows, metric="SPL", scan="average", budget=budget, **where),
                  # the test tasks' shortest paths: the same for every seed, so no interval
                  _cell(rows, metric="optimal_AS", scan="average", interval=False, **where)]
        if has_published:
            key = {label_key: label} if label_key == "method" else {"method": "TAM", label_key: label}
            cells += [_published_cell(published, metric=m, scan="average", **key) for m in ("SR", "AS")]
        lines.append(f"| {label} | " + " | ".join(cells) + " |")
    return lines


def _data_words(doc) -> str:
    dataset = doc["dataset"]
    kind = "synthetic AVD" if dataset.get("synthetic", True) else "AVD"
    return kind


def _caption(doc) -> str:
    d = doc["dataset"]
    tasks = d.get("tasks", {})
    if "train_tasks" not in tasks and tasks:
        tasks = next(iter(tasks.values()))
    return (f"{doc['seeds']} seeds, mean ± 95% CI; {doc['backbone']['name']} features "
            f"({doc['backbone']['weights']}), inputs normalised {d.get('normalisation', 'per_dimension')!r} "
            f"(aodjax.agents.dqn.NORMALISATIONS); test policy {doc.get('test_policy', 'argmax')!r} "
            f"(aodjax.agents.dqn.TEST_POLICIES) of the {doc.get('test_network', 'online')} network; {tasks.get('train_tasks', '?')} training tasks, test tasks "
            f"{tasks.get('test_tasks', '?')}; success = reaching the GMES end state within {doc.get('budget', DEFAULT_BUDGET)} moves "
            f"(SR@k: within k); AS = mean moves of the successes; trained in {doc.get('train_seconds', 0):.0f} s.")


def report_section(results_dir) -> str:
    results_dir = Path(results_dir)
    docs = {}
    for path in sorted(results_dir.glob("tam_*.json")):
        if ".slice-" in path.name:
            continue
        try:
            docs[path.stem] = read_experiment(path)
        except ValueError:
            continue
    if not docs:
        return "_No TAM results yet: run `aodjax train experiments/configs/tam_*.toml`._\n"
    out = ["Published numbers are from the paper on the real AVD and are a reference only: ours are on the "
           "data named in each title. The same method, setting and seeds in two tables (TAM in Table 3 and "
           "Table 7, say) can differ: the runs draw the same random numbers, but batched with other runs their "
           "matmuls round differently in the last bits, and training amplifies that.", ""]
    for name, doc in docs.items():
        words, rows = _data_words(doc), doc["rows"]
        methods = list(dict.fromkeys(r["method"] for r in rows))
        reproduces = doc.get("reproduces", "")
        if name == "tam_table5_oda":
            labels = sorted({r["oda"] for r in rows if "oda" in r})
            table = []
            for method in methods:
                for reading in dict.fromkeys(r["oda_reading"] for r in rows if "oda_reading" in r):
                    table += [f"{method}, ODA {'at test only' if reading == 'test' else 'in training and test'}:", ""]
                    table += _methods_table(doc, "oda", labels, {"method": method, "oda_reading": reading}) + [""]
        elif name == "tam_table6_state":
            labels = list(dict.fromkeys(r["state_space"] for r in rows if "state_space" in r))
            table = _methods_table(doc, "state_space", labels)
        elif name == "tam_table7_fig8":
            table = _methods_table(doc, "method", [m for m in methods if any(
                r.get("selection") == "best" and r["method"] == m for r in rows)], {"selection": "best"})
            table += ["", "Best evaluation of each seed by average SR; learning steps of the best: " + ", ".join(
                f"{m} {_cell(rows, method=m, metric='best_learning_steps')}" for m in methods
                if _cell(rows, method=m, metric='best_learning_steps'))]
        elif name == "tam_fig7":
            table = ["| method | PTPM mean over steps | PTPB at the last step | PT at the last step |",
                     "|---|---|---|---|"]
            for m in methods:
                last = max(r["step"] for r in rows if r["method"] == m)
                ptpm = [r["mean"] for r in rows if r["method"] == m and r["metric"] == "PTPM"]
                table.append(f"| {m} | {np.mean(ptpm):.3f} | {_cell(rows, method=m, metric='PTPB', step=last)} | "
                             f"{_cell(rows, method=m, metric='PT', step=last)} |")
        else:
            table = _methods_table(doc, "method", methods)
        out += [f"### {reproduces or name} on {words} ({name})", "", _caption(doc), ""] + table + [""]
        for plot in doc.get("plots", []):
            out += [f"![{plot} ({words})]({plot})", ""]
    return "\n".join(out)


RUNNER_SWEEP_KEYS = {   # runner: ([sweep] keys it uses, those that must be given and non-empty)
    "table3": (("methods", "floors"), ()), "readings": (("methods", "floors"), ()),
    "table5_oda": (("methods", "oda", "oda_readings"), ("oda",)),
    "table6_state": (("methods", "state_spaces"), ("state_spaces",)),
    "table7_fig8": (("methods", "evaluate_every"), ()), "fig7": (("methods",), ())}
EXPERIMENTS = {"table3": methods_table, "readings": methods_table, "table5_oda": table5_oda,
               "table6_state": table6_state, "table7_fig8": table7_fig8, "fig7": fig7}
