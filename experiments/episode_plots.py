"""Episode pictures: one test episode of an AVD policy (a top-down map of the scan with the path, and the views
along it) or of a GERMS policy (the fused belief after each rotation), each one small PNG.

The episodes come as rollout records, one method and seed over a whole test set: AvdRollouts (built from
aodjax.evaluation's Episode by `avd_rollouts`, for the project's runs by experiments/<paper>/episodes.py and
for a policy of one's own as docs/env.md shows) and GermsRollouts (aodjax.envs.germs.Episodes).

The map: for a synthetic scan, its walls, furniture and target placements, rebuilt from the seed its
render_info.json records (precompute.synth.avd_render.rendered_layouts; the layout is deterministic), when its
grid points are the scan's; otherwise (a real AVD scan) the grid points from the views' poses
(image_structs.mat world_pos and direction, ViewGraph.position/direction) and the target where the bundle
has its position in a view's camera frame. Top-down is the plane perpendicular to the scan's up, the axis
rotate_ccw turns its views about (map_axes): the synthetic layout's (x, y), whatever frame a reconstruction
of a real scan has.
"""

from __future__ import annotations

import dataclasses
import functools
import io
import json
from pathlib import Path

import numpy as np

from aodjax.actions import LEFT, MOVES, ROTATE_CCW
from aodjax.atomic import write_bytes_atomic
from aodjax.bundle import AVDBundle
from aodjax.envs import aod, germs
from aodjax.evaluation import Episode
from aodjax.oracle import distances_to_score, optimal_steps

MAX_THUMBNAILS = 12          # views in the strip; a longer path shows its first and last halves of these
THUMBNAIL_WIDTH = 112        # pixels of a stored view kept in the strip
DPI = 80
PALETTE_COLOURS = 128        # the PNG is stored with an adaptive palette of this many colours (small files)
UP = np.array([0.0, 1.0, 0.0])   # the synthetic renderer's .mat frame's up: map_axes' fallback


# ------------------------------------------------------------------------------------------- records
@dataclasses.dataclass(frozen=True)
class AvdRollouts:
    """One method's test episodes on AVD with one seed: arrays over the M test tasks."""
    paper: str                     # "TAM" or "history": what success means
    config: str                    # the experiment (or any label)
    method: str
    seed: int
    test_rule: str                 # the test policy the results name ("argmax", ...), or the floor's
    bundle: AVDBundle
    avd_root: Path                 # the scan folders (jpg_rgb), for the view thumbnails
    start: np.ndarray              # int [M]: start view
    target: np.ndarray             # int [M]: target instance
    end_view: np.ndarray           # int [M]: TAM's end state (GMES), -1 where the task has none (history)
    optimal: np.ndarray            # int [M]: the oracle's fewest moves to success, -1 unreachable
    views: np.ndarray              # int [M, T + 1]: view before each move and after the last (frozen once ended)
    moves: np.ndarray              # int [M, T]: move taken, -1 once ended
    success: np.ndarray            # bool [M]
    steps: np.ndarray              # int [M]: moves taken
    scores: np.ndarray | None = None   # float [M, T + 1]: the target's detector score along the path (history)
    where: str = ""                # the test set, e.g. "split 1, unknown scenes"

    @property
    def num_tasks(self) -> int:
        return int(self.start.shape[0])


def bundle_root(bundle: AVDBundle) -> Path:
    """The AVD root a bundle was precomputed from (meta.json dataset root)."""
    return Path(bundle.meta.get("dataset", {}).get("root", ""))


def avd_rollouts(bundle: AVDBundle, episodes: Episode, env: aod.EnvParams, start, target, *, method: str,
                 config: str = "episodes", seed: int = 0, test_rule: str = "", avd_root=None, optimal=None,
                 paper: str = "TAM", where: str = "") -> AvdRollouts:
    """AvdRollouts of aodjax.evaluation episodes (leaves [M, ...]) from the tasks (start, target) on env.
    paper "TAM": success = the task's end state (env.end_view) reached; "history": a view whose detector score
    beats env.success_score reached, the score along the path drawn. The shortest paths are the oracle's unless
    given; avd_root defaults to the bundle's."""
    start, target = np.asarray(start), np.asarray(target)
    views, alive = np.asarray(episodes.views), np.asarray(episodes.alive)
    if paper == "TAM":
        end_view, scores, success = np.asarray(env.end_view)[start, target], None, np.asarray(episodes.arrived).any(-1)
        if optimal is None:
            optimal = optimal_steps(bundle.graph.next, start, end_view)
    else:
        end_view = np.full(start.shape, -1)
        scores = np.asarray(env.score)[views, target[:, None]]
        success = (scores[:, 1:] > float(env.success_score)).any(-1)
        if optimal is None:
            optimal = distances_to_score(bundle.graph.next, env.score, float(env.success_score))[start, target]
    return AvdRollouts(paper, config, method, seed, test_rule, bundle,
                       Path(avd_root) if avd_root else bundle_root(bundle), start, target, end_view,
                       np.asarray(optimal), views, np.asarray(episodes.moves), success, alive.sum(-1), scores, where)


@dataclasses.dataclass(frozen=True)
class GermsRollouts:
    """One method's test plays on GERMS with one seed, from every test frame of one arm (S starts)."""
    config: str
    method: str
    seed: int
    arm: str
    tracks: germs.TrackSet         # the test tracks (poses, labels, class names)
    start_track: np.ndarray        # int [S]
    start_frame: np.ndarray        # int [S]
    frames: np.ndarray             # int [S, T + 1]: frame looked at after each move (entry 0 the start)
    belief: np.ndarray             # float [S, T + 1, C]: the fused belief
    correct: np.ndarray            # bool [S, T + 1]

    @property
    def num_tasks(self) -> int:
        return int(self.start_track.shape[0])

    @property
    def success(self) -> np.ndarray:
        return self.correct[:, -1]


def germs_rollouts(tracks: germs.TrackSet, params: germs.EnvParams, episodes: germs.Episodes, *, config: str,
                   method: str, seed: int, arm: str, starts=None) -> GermsRollouts:
    """GermsRollouts of germs.Episodes played from params' start frames (every frame of the tracks), or from
    starts = (tracks [S], frames [S])."""
    start_track, start_frame = (params.start_track, params.start_frame) if starts is None else starts
    return GermsRollouts(config, method, seed, arm, tracks, np.asarray(start_track), np.asarray(start_frame),
                         np.asarray(episodes.frames), np.exp(np.asarray(episodes.log_belief, np.float64)),
                         np.asarray(episodes.correct))


# ------------------------------------------------------------------------------------------- the map
@dataclasses.dataclass(frozen=True)
class ScanMap:
    """What the top-down map of a scan draws, in metres."""
    source: str                                # "layout ..." or "poses ..."
    points: np.ndarray                         # [P, 2]: the grid points
    walls: tuple[np.ndarray, ...] = ()         # polygons [4, 2]
    furniture: tuple[np.ndarray, ...] = ()
    targets: dict = dataclasses.field(default_factory=dict)   # instance id -> (x, y), from the layout


def map_axes(graph, views: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(up [3], the map's axes [2, 3]) of the scan of `views`, unit vectors in its poses' frame: up is what
    rotate_ccw turns the views about (counter-clockwise seen from above), the first map axis the frame's x
    made perpendicular to it, the second up x first (for the .mat frame's y up: the plane (x, -z))."""
    direction = np.asarray(graph.direction, np.float64)
    turned = np.asarray(graph.next)[views, ROTATE_CCW]
    pairs = (turned >= 0) & np.isfinite(direction[views]).all(-1)
    pairs[pairs] &= np.isfinite(direction[turned[pairs]]).all(-1)
    up = np.cross(direction[views[pairs]], direction[turned[pairs]]).sum(0)
    up = up / np.linalg.norm(up) if np.linalg.norm(up) > 1e-9 else UP
    first = np.eye(3)[0] - up[0] * up
    first = first / np.linalg.norm(first) if np.linalg.norm(first) > 1e-6 else np.eye(3)[2]
    return up, np.stack([first, np.cross(up, first)])


def view_xy(graph, views: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(positions [V, 2] in metres, unit headings [V, 2]) of `views` (one scan) on its top-down map; NaN
    where a view has no pose."""
    _, axes = map_axes(graph, graph.views_of_scan(graph.scan_names[graph.scan_of_view[views[0]]]))
    position = np.asarray(graph.position, np.float64)[views] / 1000.0 @ axes.T
    heading = np.asarray(graph.direction, np.float64)[views] @ axes.T
    with np.errstate(invalid="ignore", divide="ignore"):
        return position, heading / np.linalg.norm(heading, axis=-1, keepdims=True)


def _rect_corners(rect) -> np.ndarray:
    return rect.to_world(np.array([(-rect.hx, -rect.hy), (rect.hx, -rect.hy), (rect.hx, rect.hy),
                                   (-rect.hx, rect.hy)]))


def scan_map(avd_root: Path, graph, scan: str) -> ScanMap:
    """The map of `scan`: its synthetic layout when the root's render_info.json rebuilds one whose grid
    points are the scan's, else the grid points of its views' poses (module docstring)."""
    xy, _ = view_xy(graph, graph.views_of_scan(scan))
    points = np.unique(np.round(xy[np.isfinite(xy).all(-1)], 3), axis=0)
    layout = _synthetic_layout(Path(avd_root), scan)
    if layout is not None and len(layout.points) == len(points) and np.allclose(
            np.unique(np.round(layout.points, 3), axis=0), points, atol=2e-3):
        home = layout.home
        return ScanMap(f"layout of the synthetic scan (seed {_render_info(Path(avd_root))['seed']})", points,
                       tuple(_rect_corners(rect) for rect, _ in home.walls),
                       tuple(_rect_corners(piece.footprint) for piece in home.furniture),
                       {p.instance_id: (p.x, p.y) for p in layout.targets})
    return ScanMap("grid points from the views' poses (image_structs.mat)", points)


def _render_info(avd_root: Path) -> dict:
    try:
        return json.loads((avd_root / "render_info.json").read_text())
    except (OSError, ValueError):
        return {}


@functools.cache
def _synthetic_layouts(avd_root: Path) -> dict | None:
    from precompute.synth.avd_render import rendered_layouts
    return rendered_layouts(avd_root)


def _synthetic_layout(avd_root: Path, scan: str):
    """The scan's ScanLayout rebuilt from render_info.json, None without one (a real AVD root) or when the
    renderer's layout version is not this code's."""
    layouts = _synthetic_layouts(avd_root)
    return None if layouts is None else layouts.get(scan)


def target_xy_from_poses(bundle: AVDBundle, views: np.ndarray, target: int) -> np.ndarray | None:
    """The target's place on the map of the scan of `views` from the bundle's target positions (mm in a
    view's camera frame: x right, y down, z forward; the camera level, its down the scan's -up) and the
    views' poses: the median over `views` that see it; None without any."""
    if bundle.target_position is None:
        return None
    graph = bundle.graph
    camera = np.asarray(bundle.target_position, np.float64)[views, target]
    seen = (np.abs(camera).sum(-1) > 0) & np.isfinite(graph.position[views]).all(-1)
    if not seen.any():
        return None
    up, axes = map_axes(graph, graph.views_of_scan(graph.scan_names[graph.scan_of_view[views[0]]]))
    forward = np.asarray(graph.direction, np.float64)[views][seen]
    right = np.cross(forward, up)
    right /= np.linalg.norm(right, axis=-1, keepdims=True)
    down = np.cross(forward, right)
    x, y, z = camera[seen].T
    world = (np.asarray(graph.position, np.float64)[views][seen] + x[:, None] * right + y[:, None] * down
             + z[:, None] * forward) / 1000.0
    return np.median(world @ axes.T, axis=0)


# ------------------------------------------------------------------------------------------- drawing
def _pyplot():
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    return plt


def save_small_png(figure, path: Path) -> Path:
    """The figure as a PNG with an adaptive palette (PALETTE_COLOURS), written atomically; closes it."""
    from PIL import Image
    plt = _pyplot()
    buffer = io.BytesIO()
    figure.savefig(buffer, format="png", dpi=DPI)
    plt.close(figure)
    image = Image.open(io.BytesIO(buffer.getvalue())).convert("RGB")
    out = io.BytesIO()
    image.quantize(PALETTE_COLOURS).save(out, format="PNG", optimize=True)
    write_bytes_atomic(path, out.getvalue())
    return Path(path)


def _thumbnail(avd_root: Path, scan: str, image_name: str) -> np.ndarray:
    import cv2
    path = avd_root / scan / "jpg_rgb" / image_name
    image = cv2.imread(str(path), cv2.IMREAD_COLOR)
    if image is None:
        raise FileNotFoundError(f"{path}: the view's image is not there (the episode's views come from the bundle's "
                                f"AVD root; --avd-root names another)")
    scale = THUMBNAIL_WIDTH / image.shape[1]
    small = cv2.resize(image, (THUMBNAIL_WIDTH, max(1, round(image.shape[0] * scale))), interpolation=cv2.INTER_AREA)
    return small[..., ::-1]


def strip_segments(views: np.ndarray, moves: np.ndarray) -> list[tuple[int, int]]:
    """The path's runs of one view and one move (a blocked move repeated, say) as (first, last) time steps,
    the stop its own; all of them, or the first and last MAX_THUMBNAILS / 2."""
    segments, first = [], 0
    for t in range(1, len(views) + 1):
        same = t < len(moves) and views[t] == views[first] and moves[t] == moves[first]
        if not same:
            segments.append((first, t - 1))
            first = t
    if len(segments) <= MAX_THUMBNAILS:
        return segments
    half = MAX_THUMBNAILS // 2
    return segments[:half] + segments[-half:]


def move_label(views: np.ndarray, moves: np.ndarray, t: int, ending: str = "stop") -> str:
    """The move taken from the view at time t (`ending` after the last), `blocked` where a translation left
    the view unchanged."""
    if t >= len(moves) or moves[t] < 0:
        return ending
    name = MOVES[int(moves[t])].replace("_", " ")
    return f"{name} (blocked)" if views[t + 1] == views[t] and not name.startswith("rotate") else name


def _ending(r: AvdRollouts, m: int) -> str:
    if r.success[m]:
        return "end state" if r.paper == "TAM" else "score > 0.8"
    return f"{r.views.shape[1] - 1} moves spent"


def avd_title(r: AvdRollouts, m: int) -> str:
    graph = r.bundle.graph
    scan = graph.scan_names[graph.scan_of_view[r.start[m]]]
    name = graph.instance_names[r.target[m]]
    outcome = "success" if r.success[m] else "failure"
    reached = ("end state reached" if r.paper == "TAM" else "a view scoring above 0.8 reached") if r.success[m] \
        else ("end state not reached" if r.paper == "TAM" else "no view scoring above 0.8")
    shortest = f"shortest path {r.optimal[m]}" if r.optimal[m] >= 0 else "no path to success"
    rule = f", test rule {r.test_rule}" if r.test_rule and r.test_rule != r.method else ""
    where = f", {r.where}" if r.where else ""
    return (f"{r.config}: {r.method}{rule}, seed {r.seed}, task {m}{where} ({scan}, target {name})\n"
            f"{outcome}: {reached} after {r.steps[m]} moves; {shortest}")


def draw_avd(r: AvdRollouts, m: int, path: Path) -> Path:
    """Task m of r as one PNG: the map with the path, the views along it with the target's box and each move
    named, and for history the target's detector score along the path."""
    plt = _pyplot()
    graph = r.bundle.graph
    steps = int(r.steps[m])
    views, moves = r.views[m, :steps + 1], r.moves[m, :steps]
    scan = graph.scan_names[graph.scan_of_view[r.start[m]]]
    segments = strip_segments(views, moves)
    columns = min(len(segments), MAX_THUMBNAILS // 2)
    rows = -(-len(segments) // columns)
    history = r.scores is not None
    figure = plt.figure(figsize=(3.6 + 1.45 * columns, 3.9 + 1.1 * history))
    grid = figure.add_gridspec(2 + history, columns + 1, width_ratios=[3.2 / 1.45] + [1] * columns,
                               height_ratios=[1, 1] + [0.9] * history, left=0.02, right=0.99, bottom=0.1,
                               top=0.84, wspace=0.06, hspace=0.3)
    _draw_map(figure.add_subplot(grid[:, 0]), r, m, views, scan)
    for i, (first, last) in enumerate(segments):
        ax = figure.add_subplot(grid[i // columns if rows == 2 else slice(0, 2), 1 + i % columns])
        ax.set_anchor("S" if rows == 2 and i < columns else "N" if rows == 2 else "C")
        _draw_view(ax, r, m, views, moves, first, last, scan)
        if i and segments[i - 1][1] + 1 != first:
            ax.set_title(f"... moves {segments[i - 1][1] + 1}-{first - 1} not shown", fontsize=7, loc="left", pad=2)
    if history:
        ax = figure.add_subplot(grid[2, 1:])
        ax.plot(np.arange(steps + 1), r.scores[m, :steps + 1], marker=".", color="tab:blue")
        ax.axhline(0.8, color="grey", linestyle=":", linewidth=1)
        ax.set_xlim(-0.3, max(steps, 1) + 0.3)
        ax.set_ylim(0, 1.02)
        ax.set_xlabel("move", fontsize=8)
        ax.set_ylabel("target score", fontsize=8)
        ax.tick_params(labelsize=7)
    figure.suptitle(avd_title(r, m), fontsize=9)
    return save_small_png(figure, path)


def _draw_plan(ax, scan_plan: ScanMap) -> None:
    """Walls, furniture and grid points."""
    from matplotlib.patches import Polygon
    for wall in scan_plan.walls:
        ax.add_patch(Polygon(wall, closed=True, color="0.25", linewidth=0))
    for piece in scan_plan.furniture:
        ax.add_patch(Polygon(piece, closed=True, facecolor="#d9c7a7", edgecolor="#a08660", linewidth=0.5))
    ax.scatter(*scan_plan.points.T, s=6, color="0.7", zorder=2)


def draw_scan_map(avd_root: Path, graph, scan: str, path: Path) -> Path:
    """The top-down map of a scan (the data card's): walls, furniture, grid points, the translations
    between them and, for a synthetic scan, its target instances by id."""
    from matplotlib.collections import LineCollection
    plt = _pyplot()
    scan_plan = scan_map(avd_root, graph, scan)
    figure, ax = plt.subplots(figsize=(4.0, 4.0))
    _draw_plan(ax, scan_plan)
    views = graph.views_of_scan(scan)
    reached = np.asarray(graph.next)[views][:, LEFT:]                         # the translations
    start = np.repeat(views, reached.shape[1])[reached.ravel() >= 0]
    end = reached.ravel()[reached.ravel() >= 0]
    xy = view_xy(graph, np.concatenate([start, end]))[0]
    segments = np.stack([xy[:start.size], xy[start.size:]], 1)
    segments = np.round(segments[np.isfinite(segments).all((1, 2))], 3)
    # each segment once: its two ends in (x, y) order, so that a move and its inverse coincide
    flip = (segments[:, 0, 0] > segments[:, 1, 0]) | ((segments[:, 0, 0] == segments[:, 1, 0])
                                                      & (segments[:, 0, 1] > segments[:, 1, 1]))
    segments[flip] = segments[flip, ::-1]
    ax.add_collection(LineCollection(np.unique(segments, axis=0), colors="tab:blue", linewidths=0.4, zorder=1))
    for instance, (x, y) in scan_plan.targets.items():
        ax.scatter(x, y, marker="*", s=40, color="tab:red", zorder=3)
        ax.annotate(str(instance), (x, y), fontsize=5, xytext=(2, 2), textcoords="offset points", zorder=4)
    every = scan_plan.points[np.isfinite(scan_plan.points).all(-1)]
    low, high = every.min(0) - 0.6, every.max(0) + 0.6
    ax.set_xlim(low[0], high[0])
    ax.set_ylim(low[1], high[1])
    ax.set_aspect("equal")
    ax.set_xticks([])
    ax.set_yticks([])
    ax.set_title(f"{scan}: {len(scan_plan.points)} grid points, the moves between them, target ids\n"
                 f"{scan_plan.source}", fontsize=6)
    return save_small_png(figure, path)


def _draw_map(ax, r: AvdRollouts, m: int, views: np.ndarray, scan: str) -> None:
    graph = r.bundle.graph
    scan_plan = scan_map(r.avd_root, graph, scan)
    _draw_plan(ax, scan_plan)
    marked = np.concatenate([views, [r.end_view[m]] if r.end_view[m] >= 0 else []]).astype(int)
    xy, heading = view_xy(graph, marked)
    path = xy[:len(views)]
    ax.plot(*path.T, color="tab:blue", linewidth=1.5, zorder=3)
    ax.quiver(*path.T, *heading[:len(views)].T, color="tab:blue", scale=9, width=0.008, zorder=4)
    target = scan_plan.targets.get(int(r.target[m]))
    if target is None:
        target = target_xy_from_poses(r.bundle, graph.views_of_scan(scan), int(r.target[m]))
    marks = [(path[0], "o", "tab:green", "start", 90)]
    if r.end_view[m] >= 0:
        marks.append((xy[-1], "D", "tab:orange", "end state", 50))
        ax.quiver(*xy[-1], *heading[-1], color="tab:orange", scale=9, width=0.01, zorder=5)
    marks.append((path[-1], "s", "black", "stopped", 25))
    if target is not None:
        marks.append((np.asarray(target), "*", "tab:red", "target", 110))
    for point, marker, colour, label, size in marks:
        ax.scatter(*point, marker=marker, s=size, color=colour, label=label, zorder=6, edgecolors="white",
                   linewidths=0.5)
    ax.legend(fontsize=7, loc="best", framealpha=0.8, handletextpad=0.2, borderpad=0.3)
    ax.set_aspect("equal")
    ax.set_xticks([])
    ax.set_yticks([])
    ax.set_title(f"{scan}: {scan_plan.source}", fontsize=7)
    # the grid, the path and the target decide the frame; the walls may reach beyond it a little
    every = np.concatenate([scan_plan.points, path] + ([np.asarray(target)[None]] if target is not None else []))
    every = every[np.isfinite(every).all(-1)]                 # a view without a pose has no place
    low, high = every.min(0) - 0.4, every.max(0) + 0.4
    ax.set_xlim(low[0], high[0])
    ax.set_ylim(low[1], high[1])


def _draw_view(ax, r: AvdRollouts, m: int, views, moves, first: int, last: int, scan: str) -> None:
    """The view of time steps first..last (one view, one move) with the target's box, the steps and the move."""
    from matplotlib.patches import Rectangle
    graph = r.bundle.graph
    view, target = int(views[first]), int(r.target[m])
    width, height = graph.image_size
    ax.imshow(_thumbnail(r.avd_root, scan, graph.image_names[view]), extent=(0, width, height, 0))
    if graph.visible[view, target]:
        x0, y0, x1, y1 = graph.boxes[view, target]
        ax.add_patch(Rectangle((x0, y0), x1 - x0, y1 - y0, fill=False, edgecolor="red", linewidth=1.2))
    ax.set_xticks([])
    ax.set_yticks([])
    when = f"{first}" if first == last else f"{first}-{last}"
    times = "" if first == last else f" x{last - first + 1}"
    label = f"{when}: {move_label(views, moves, first, _ending(r, m))}{times}"
    if view == r.end_view[m] and first < len(moves):
        label += "\n(the end state)"
    ax.set_xlabel(label, fontsize=7, labelpad=2)


def germs_title(r: GermsRollouts, s: int) -> str:
    tracks = r.tracks
    track = int(r.start_track[s])
    label = tracks.class_names[tracks.labels[track]]
    outcome = "correct" if r.success[s] else "wrong"
    return (f"{r.config}: {r.method}, seed {r.seed}, {r.arm} arm, test play {s} (track {tracks.track_ids[track]} from "
            f"its frame {r.start_frame[s]}, object {label})\nfused prediction {outcome} after {r.frames.shape[1] - 1} moves")


def draw_germs(r: GermsRollouts, s: int, path: Path) -> Path:
    """Test play s of r as one PNG: the wrist angle after each rotation over the track's frames, and the fused
    belief of the true class and of the top class."""
    plt = _pyplot()
    tracks = r.tracks
    track = int(r.start_track[s])
    label = int(tracks.labels[track])
    frames = r.frames[s]
    degrees = tracks.poses[track] * 360.0 / germs.TICKS_PER_TURN
    steps = np.arange(len(frames))
    figure, (angle_ax, belief_ax) = plt.subplots(2, 1, figsize=(7.5, 4.6), sharex=True,
                                                 gridspec_kw={"height_ratios": [1, 1.2]})
    for pose in degrees[:tracks.lengths[track]]:
        angle_ax.axhline(pose, color="0.88", linewidth=0.6, zorder=1)
    angle_ax.plot(steps, degrees[frames], color="0.5", linewidth=0.8, zorder=2)
    colours = np.where(r.correct[s], "tab:green", "tab:red")
    angle_ax.scatter(steps, degrees[frames], c=colours, s=14, zorder=3)
    angle_ax.set_ylabel("wrist angle (deg)\nof the frame seen", fontsize=8)
    angle_ax.set_title("green: fused prediction right, red: wrong; grey lines: the track's frames", fontsize=7)
    belief = r.belief[s]
    top = belief.argmax(-1)
    belief_ax.plot(steps, belief[:, label], color="tab:green", marker=".", label=f"true class ({tracks.class_names[label]})")
    belief_ax.plot(steps, belief[steps, top], color="tab:purple", linestyle="--", label="top class")
    for t in steps:
        if t == 0 or top[t] != top[t - 1]:
            belief_ax.annotate(tracks.class_names[top[t]], (t, belief[t, top[t]]), fontsize=6, color="tab:purple",
                               xytext=(2, 4), textcoords="offset points")
    belief_ax.set_ylim(0, 1.08)
    belief_ax.set_xlabel("rotations", fontsize=8)
    belief_ax.set_ylabel("fused belief", fontsize=8)
    belief_ax.legend(fontsize=7, loc="lower right")
    for ax in (angle_ax, belief_ax):
        ax.tick_params(labelsize=7)
    figure.suptitle(germs_title(r, s), fontsize=9)
    figure.tight_layout(rect=(0, 0, 1, 0.93))
    return save_small_png(figure, path)
