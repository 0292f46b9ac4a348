"""aodjax episodes: the episodes drawn are the rollouts the results score (step by step, with the same keys), a
real-format scan without a layout (image_structs.mat only) draws its map from its poses, and a config without
a finished run is refused in one line. Tiny real-format scans, a bundle written from them, tiny trainings."""

import json
import shutil
from pathlib import Path

import jax
import numpy as np
import pytest

import aodjax
from aodjax import checkpoints, evaluation
from aodjax.agents import baselines, dqn
from aodjax.agents.dqn_data import network_box
from aodjax.agents.dqn_network import embed_views, q_head
from aodjax.bundle import (BUNDLE_FORMAT, BUNDLE_FORMAT_VERSION, GRAPH_FILE, SCORES_FILE, SPATIAL_FILE,
                           TARGET_POSITION_FILE, features_file, file_record, load_avd_bundle)
from aodjax.config import load_config
from aodjax.envs import aod
from aodjax.sweep import run_keys
from experiments.episode_plots import avd_rollouts, draw_avd, map_axes, scan_map, target_xy_from_poses
from experiments.episodes import choose_tasks, load_rollouts, report_lines, report_pictures
from experiments.run import check_config, prepare_run, run_config
from experiments.tam.cache import read_trained_state, trained_state_file
from experiments.tam.common import load_data
from experiments.tam.settings import method_hparams
from precompute.avd_io import read_avd
from test_avd_io import tiny_scan, write_root
from test_bad_inputs import run_cli
from test_envlib import tiny_beliefs

SCANS = ("Home_001_1", "Home_001_2", "Home_004_1", "Home_008_1")   # history split 1's test scans and one more
TARGET = (1, np.array([0.5, 1.0, 0.8]))    # instance 1 stands here (.mat units) in Home_001_2 (the pose test)
TAM_CONFIG = """[experiment]
name = "tiny_tam"
paper = "TAM"
runner = "table3"
[run]
seeds = 2
[data]
bundle = "{bundle}"
train_scans = ["Home_004_1", "Home_001_1"]
test_scans = ["Home_001_2", "Home_008_1"]
normalisation = "balanced"
train_episode_steps = 20
[agent]
hidden = 8
batch_size = 8
memory_size = 64
random_steps = 8
learning_starts = 24
target_sync = 24
chunk_steps = 6
num_chunks = 2
budgets = [12]
[sweep]
methods = ["TAM"]
floors = ["Random"]
"""
HISTORY_CONFIG = """[experiment]
name = "tiny_history"
paper = "history"
runner = "table1"
[run]
seeds = 2
[data]
bundle = "{bundle}"
max_eval_tasks = 8
[agent]
conv_channels = [4, 4]
lstm_size = 8
embed_size = 4
hidden_size = 8
batch_episodes = 4
updates_per_chunk = 2
num_chunks = 1
[table]
splits = [1]
methods = ["Random", "Ours3"]
"""
GERMS_CONFIG = """[experiment]
name = "tiny_germs"
paper = "GERMS"
runner = "fig7"
[run]
seeds = 2
[data]
beliefs = "{beliefs}"
synthetic = false
arms = ["left"]
[dql]
iterations = 2
num_chunks = 1
batch_size = 2
hidden = 8
eval_steps = 4
"""


def write_bundle(root: Path, out: Path, records) -> Path:
    """The bundle of the AVD root as precompute lays it out (graph from the reader, random features and scores),
    with the target positions of TARGET in Home_001_2's views: the world point seen through each view's R."""
    graph = read_avd(root)
    rng = np.random.default_rng(0)
    n, k = graph.num_views, graph.num_instances
    out.mkdir(parents=True)
    graph.save(out / GRAPH_FILE)
    names = {m: features_file(m, "resnet18") for m in ("rgb", "depth")}
    for name in names.values():
        np.save(out / name, rng.standard_normal((n, 8)).astype(np.float16))
    np.save(out / SPATIAL_FILE, rng.random((n, 4, 4, 8)).astype(np.float16))
    np.save(out / SCORES_FILE, np.where(graph.visible, rng.random((n, k)), 0).astype(np.float32))
    position = np.zeros((n, k, 3), np.float32)
    instance, world = TARGET
    scan = records[SCANS.index("Home_001_2")]
    for local, view in enumerate(graph.views_of_scan("Home_001_2")):
        if np.isfinite(scan.R[local]).all():
            position[view, instance] = scan.R[local] @ (world - scan.world_pos[local]) * scan.scale
    np.save(out / TARGET_POSITION_FILE, position)
    files = [GRAPH_FILE, SCORES_FILE, SPATIAL_FILE, TARGET_POSITION_FILE, *names.values()]
    meta = {"format": BUNDLE_FORMAT, "format_version": BUNDLE_FORMAT_VERSION, "synthetic": False,
            "dataset": {"root": str(root), "scans": list(graph.scan_names), "views": n},
            "backbone": {"name": "resnet18", "weights": "seeded-init"}, "features": names, "spatial": SPATIAL_FILE,
            "target_position": {"file": TARGET_POSITION_FILE}, "files": {f: file_record(out / f) for f in files}}
    (out / "meta.json").write_text(json.dumps(meta))
    return out


@pytest.fixture(scope="module")
def runs(tmp_path_factory):
    """Tiny real-format scans, their bundle, and finished TAM and history runs of them."""
    base = tmp_path_factory.mktemp("episodes")
    records = [tiny_scan(name, points=5, headings=4, seed=i) for i, name in enumerate(SCANS)]
    root = write_root(base / "avd", *records)
    bundle = write_bundle(root, base / "bundle", records)
    configs = {}
    for name, text in (("tam", TAM_CONFIG), ("history", HISTORY_CONFIG)):
        configs[name] = base / f"{name}.toml"
        configs[name].write_text(text.format(bundle=bundle))
        run_config(configs[name], base / "results", checkpoint_root=base / "ck")
    return {"base": base, "root": root, "bundle": bundle, "configs": configs, "records": records,
            "load": {"out": base / "results", "checkpoints": base / "ck"}}


def reference_metrics(r, budget: int, group: np.ndarray, num_groups: int) -> dict:
    """SR, AS and SPL per test group from the drawn episodes (plain NumPy)."""
    success = r.success & (r.steps <= budget)
    out = {"SR": [], "AS": [], "SPL": []}
    for g in range(num_groups):
        mine = group == g
        out["SR"].append(success[mine].mean())
        out["AS"].append(r.steps[mine][success[mine]].mean() if success[mine].any() else np.nan)
        out["SPL"].append(np.mean(success[mine] * r.optimal[mine] / np.maximum(r.steps[mine], r.optimal[mine])))
    return out


def replay(policy, key, env, config, view, target, budget):
    """One test task's episode stepped in Python with run_tasks' keys: (views, moves) until it ended."""
    reset_key, run_key = jax.random.split(key)
    obs, state = aod.reset_to(reset_key, env, config, view, target)
    step = jax.jit(aod.step, static_argnums=4)
    views, moves = [int(state.view)], []
    for step_key in jax.random.split(run_key, budget):
        act_key, env_key = jax.random.split(step_key)
        obs, state, _, terminated, truncated, info = step(env_key, state, policy(act_key, obs), env, config)
        views.append(int(state.view))
        moves.append(int(info["executed_action"]))
        if terminated or truncated:
            break
    return views, moves


def trained_state(config: Path, out: Path, bundle, tam_data, run_index: int):
    """Run run_index's TrainState of the tiny TAM sweep, from the trained state the cache keeps of it."""
    _, s, run = prepare_run(config, out, checkpoint_root=None)
    settings = [method_hparams(m, s.shared) for m in s.sweep.methods]
    leaves, _ = read_trained_state(trained_state_file(run, s.agent, settings, s.data, bundle, s.agent.num_chunks))
    live = dqn.make_train(s.agent).init(jax.random.key(0), settings[0], tam_data)
    structure = jax.tree.structure(checkpoints.to_storable(live))
    return checkpoints.from_storable(jax.tree.unflatten(structure, [x[run_index] for x in leaves]), live)


def test_tam_episodes_are_the_scored_rollouts(runs):
    """Every test task's drawn episode, for the trained method and the floor and each seed, gives the results'
    SR, AS and SPL per test scan; and a few of them, stepped in Python with the evaluation's keys (the
    trained policy's greedy move from its Q-values, Random's draw), match step by step."""
    config = runs["configs"]["tam"]
    s = check_config(load_config(config))
    doc = json.loads((runs["load"]["out"] / "tiny_tam.json").read_text())
    bundle, tam_data, _ = load_data(s.data)
    budget = max(s.agent.budgets)
    group = np.asarray(tam_data.test_group)
    env = tam_data.env.replace(oda=np.float32(s.shared.test_oda), max_steps=np.int32(budget))
    seed = 1
    drawn = load_rollouts(config, ["TAM", "Random"], seed=seed, **runs["load"])
    for method, r in drawn.items():
        ours = reference_metrics(r, budget, group, len(s.data.test_scans))
        for metric, values in ours.items():
            for g, scan in enumerate(s.data.test_scans):
                row = next(x for x in doc["rows"] if x["method"] == method and x["metric"] == metric
                           and x.get("scan") == scan)
                np.testing.assert_allclose(values[g], row["per_seed"][seed], rtol=1e-6, err_msg=f"{method} {metric} {scan}")
    state = trained_state(config, runs["load"]["out"], bundle, tam_data, seed)     # setting 0 (TAM) first
    embedded = embed_views(state.params, tam_data.features)
    greedy = jax.jit(lambda key, obs: dqn.test_move(q_head(state.params, embedded[obs.view], network_box(
        tam_data, obs.box), False), obs, s.agent.test_policy))
    random = jax.jit(lambda key, obs: baselines.random_policy(None, key, obs, 0)[1])
    for method, policy, key in (("TAM", greedy, evaluation.test_key(state.key)),
                                ("Random", random, run_keys(0, [0, 1])[seed])):
        r = drawn[method]
        task_keys = jax.random.split(key, r.num_tasks)
        for m in range(0, r.num_tasks, 3):
            views, moves = replay(policy, task_keys[m], env, s.agent.env, r.start[m], r.target[m], budget)
            assert views == list(r.views[m, :r.steps[m] + 1]) and moves == list(r.moves[m, :r.steps[m]]), (method, m)
            assert (r.moves[m, r.steps[m]:] == -1).all() and r.success[m] == (views[-1] == r.end_view[m])


def test_history_episodes_are_the_scored_rollouts(runs):
    """The target's detector score along every drawn path, of the trained method and the floor, in both
    scene kinds and each seed, is the per-task score the results were computed from (the history cache)."""
    config = runs["configs"]["history"]
    cache = runs["load"]["out"] / "cache"
    seed = 1
    for scenes in ("unknown", "known"):
        for method, r in load_rollouts(config, ["Ours3", "Random"], seed=seed, scenes=scenes, **runs["load"]).items():
            with np.load(next(cache.glob(f"history-{method}-*.npz"))) as z:
                np.testing.assert_array_equal(r.scores, z[f"1-{scenes}"][seed], err_msg=f"{method} {scenes}")
            assert (r.success == (r.scores[:, 1:] > 0.8).any(-1)).all()
            assert all((r.moves[m, r.steps[m]:] == -1).all() for m in np.flatnonzero(r.success))


def test_map_of_a_real_format_scan_comes_from_its_poses(runs, tmp_path):
    """No layout (image_structs.mat only, no render_info.json): the map's grid points are the poses' (world_pos
    on the plane perpendicular to the axis rotate_ccw turns about), the target's place comes back from its
    camera-frame positions through the views' poses, and an episode of a policy run through the env library
    (docs/env.md) draws as one small PNG."""
    env, params = aodjax.make("AVD-TAM-v0", bundle=runs["bundle"], split="test", train_scans=("Home_004_1",),
                              test_scans=("Home_001_2",))
    start, target = params.env.task_view, params.env.task_target
    episodes = evaluation.run_tasks(lambda carry, key, obs, t: (carry, jax.random.randint(key, (), 0, env.num_actions), ()),
                         jax.random.key(0), params.env, env.config, start, target, 12)
    r = avd_rollouts(load_avd_bundle(runs["bundle"]), episodes, params.env, start, target, method="mine")
    graph = r.bundle.graph
    for m in range(r.num_tasks):
        views, moves = r.views[m, :r.steps[m] + 1], r.moves[m, :r.steps[m]]
        after = graph.next[views[:-1], moves]
        assert (views[1:] == np.where(after >= 0, after, views[:-1])).all()
        assert r.success[m] == (views[-1] == r.end_view[m]) and (r.moves[m, r.steps[m]:] == -1).all()
    record = runs["records"][SCANS.index("Home_001_2")]
    up, axes = map_axes(graph, graph.views_of_scan("Home_001_2"))
    reconstructed = np.isfinite(record.R).all(axis=(1, 2))
    np.testing.assert_allclose(up, -record.R[reconstructed, 1].mean(0), atol=1e-9)     # the camera's up
    expected = np.unique(np.round(record.world_pos[reconstructed] @ axes.T, 3), axis=0)
    plan = scan_map(runs["root"], graph, "Home_001_2")
    assert "poses" in plan.source and not plan.walls and not plan.targets
    np.testing.assert_allclose(plan.points, expected)
    instance, world = TARGET
    place = target_xy_from_poses(r.bundle, graph.views_of_scan("Home_001_2"), instance)
    np.testing.assert_allclose(place, world @ axes.T, atol=1e-4)
    # a render_info.json whose layout is not this scan's: the poses still
    shutil.copytree(runs["root"], tmp_path / "root")
    (tmp_path / "root" / "render_info.json").write_text(json.dumps({"version": 1, "seed": 0, "max_points": 10}))
    assert "poses" in scan_map(tmp_path / "root", graph, "Home_001_2").source
    png = draw_avd(r, int(np.argmax(r.steps)), tmp_path / "episode.png")
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and png.stat().st_size < 100_000


def test_germs_plays_are_the_scored_ones(tmp_path):
    """DQL's and Random's drawn plays from every test frame, and Sequential's from every track, give the
    results' accuracy after every move."""
    config = tmp_path / "germs.toml"
    config.write_text(GERMS_CONFIG.format(beliefs=tiny_beliefs(tmp_path / "beliefs")))
    load = {"out": tmp_path / "results", "checkpoints": tmp_path / "ck"}
    run_config(config, load["out"], checkpoint_root=load["checkpoints"])
    doc = json.loads((load["out"] / "tiny_germs.json").read_text())
    seed = 1
    for method, plays in load_rollouts(config, ["DQL", "Random", "Sequential"], seed=seed, **load).items():
        rows = [next(x for x in doc["rows"] if x["method"] == method and x["metric"] == "accuracy"
                     and x["step"] == step)["per_seed"] for step in range(plays.correct.shape[1])]
        curve = [values[seed if len(values) > 1 else 0] for values in rows]      # Sequential: one value
        np.testing.assert_allclose(plays.correct.mean(0), curve, rtol=1e-6, err_msg=method)
        np.testing.assert_allclose(plays.belief.sum(-1), 1.0, rtol=1e-5)
        assert (plays.correct == (plays.belief.argmax(-1) == plays.tracks.labels[plays.start_track][:, None])).all()


def test_report_pictures_and_their_lines(runs, tmp_path):
    """train-all's pictures: per AVD config a success and a failure of the headline method and the floor on
    the same tasks, listed for the report; a config without a run is skipped in one line."""
    configs = tmp_path / "configs"
    configs.mkdir()
    shutil.copy(runs["configs"]["tam"], configs / "tam_table3.toml")
    out = runs["load"]["out"]
    (out / "episodes").mkdir(parents=True, exist_ok=True)
    (out / "episodes" / "tam_table3-TAM-seed0-task999.png").write_bytes(b"an earlier run's picture")
    index = json.loads(report_pictures(out, runs["load"]["checkpoints"], configs).read_text())["pictures"]
    assert {p["method"] for p in index} == {"TAM", "Random"} and all((out / p["file"]).is_file() for p in index)
    assert sorted(p.name for p in (out / "episodes").glob("*.png")) == sorted(Path(p["file"]).name for p in index)
    ours = [p for p in index if p["method"] == "TAM"]
    assert [p["success"] for p in ours] in ([True, False], [True], [False]) and len(index) == 2 * len(ours)
    assert [p["task"] for p in ours] == [p["task"] for p in index if p["method"] == "Random"]
    lines = report_lines(out, "TAM")
    assert sum(line.count("![") for line in lines) == len(index) and report_lines(out, "GERMS") == []


def test_choose_tasks():
    success = np.array([False, True, False, True])
    assert choose_tasks(["first-success", "first-failure", "3", "1"], success) == [1, 0, 3]
    assert choose_tasks(["sample:2:5"], success) == choose_tasks(["sample:2:5"], success) != []
    assert len(choose_tasks(["sample:9"], success)) == 4
    for tokens, named in ((["4"], "4 tasks"), (["last"], "first-success"), (["first-success"], "none of the 2")):
        with pytest.raises(ValueError, match=named):
            choose_tasks(tokens, success if tokens != ["first-success"] else np.zeros(2, bool))


@pytest.mark.parametrize("case", ["no checkpoints", "checkpoints of another training"])
def test_episodes_refuses_a_config_without_its_finished_run(runs, tmp_path, capsys, case):
    config = tmp_path / "tam.toml"
    config.write_text(TAM_CONFIG.format(bundle=runs["bundle"]).replace('name = "tiny_tam"', 'name = "untrained"'))
    if case == "checkpoints of another training":
        (tmp_path / "ck" / "untrained").mkdir(parents=True)
        shutil.copy(runs["load"]["checkpoints"] / "tiny_tam" / "identity.json", tmp_path / "ck" / "untrained")
    err = run_cli(["episodes", config, "--out", tmp_path / "results", "--checkpoints", tmp_path / "ck"], capsys)
    assert str(tmp_path / "ck" / "untrained") in err
    assert ("no finished checkpoint" if case == "no checkpoints" else "another run") in err
