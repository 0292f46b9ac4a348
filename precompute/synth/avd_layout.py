"""What a synthetic AVD scan is made of (rooms, furniture, surfaces, placed objects, light, the robot's grid)
and the constants of the dataset's geometry: the types avd_homes.py builds and avd_render.py and scene.py
draw."""

from __future__ import annotations

import dataclasses
import zlib

import numpy as np

from precompute.synth import catalog


SCANS = ("Home_001_1", "Home_001_2", "Home_002_1", "Home_003_1", "Home_003_2", "Home_004_1", "Home_004_2",
         "Home_005_1", "Home_005_2", "Home_006_1", "Home_008_1", "Home_014_1", "Home_014_2", "Office_001_1")
HOMES = tuple(dict.fromkeys(scan.rsplit("_", 1)[0] for scan in SCANS))     # a home's scans share its layout


GRID_STEP = 0.3


NUM_HEADINGS = 12


CAMERA_HEIGHT = 1.1


CAMERA_PITCH = np.deg2rad(-15.0)   # aimed slightly down, so that floor and table tops are in view


ROBOT_RADIUS = 0.25                 # a grid point this close to an obstacle is not reachable


WALL_THICKNESS = 0.05               # each room's own wall, inside its boundary (shared walls are 0.1)


WALL_HEIGHT = 2.5


@dataclasses.dataclass(frozen=True)
class HomeScale:
    """How large the synthetic homes are (docs/decisions.md D8.3)."""
    min_points: int                       # grid points per scan, drawn per home in [min, max]
    max_points: int
    points_power: float                   # the draw: min + (max - min) * u ** power (1: uniform)
    home_rooms: tuple[int, ...]           # room counts a home draws from (uniformly)
    office_rooms: tuple[int, ...]
    room_side: dict                       # room count -> (shortest, longest) side in metres
    min_targets: int                      # target instances per scan
    max_targets: int
    clutter: tuple[int, int]              # clutter objects per scan, [lo, hi)
    grid_fill: float                      # chance a free lattice neighbour joins the growing grid (1: compact)
    edge_keep: float                      # chance a free path between neighbouring grid points is a move (1: every one)
    edge_keep_by_home: dict = dataclasses.field(default_factory=dict)   # home -> its own edge_keep (D8.6)

    def edge_keeps(self, edge_keep: float | dict | None = None) -> dict[str, float]:
        """Every home's edge keep: edge_keep for all of them if a number, a {home: value} mapping's value where
        it has one, else the home's own (edge_keep_by_home), else the scale's."""
        given = {home: edge_keep for home in HOMES} if isinstance(edge_keep, (int, float)) else dict(edge_keep or {})
        unknown = sorted(set(given) - set(HOMES))
        if unknown:
            raise ValueError(f"edge_keep of {unknown[0]!r}: not a home of the synthetic scans ({', '.join(HOMES)})")
        keeps = {home: float(given.get(home, self.edge_keep_by_home.get(home, self.edge_keep))) for home in HOMES}
        for keep in keeps.values():
            if not 0.0 <= keep <= 1.0:
                raise ValueError(f"edge_keep = {keep}: a chance in [0, 1]")
        return keeps


HOME_SCALES = {
    # A few rooms, compact grids: quick to render; a blind walk finds the target far more often than on
    # the real AVD (results/calibration_small_homes.json).
    "small": HomeScale(40, 48, 1.0, (1, 2, 2, 3), (2, 3), {1: (3.0, 3.9), 2: (2.4, 3.3), 3: (2.1, 3.0)},
                       8, 15, (6, 12), 1.0, 1.0),
    # The real AVD's size: 58-201 grid points a scan (its mean near the real 102.5), whole homes of 3-6 rooms, the grid
    # spread over them; the edge keeps aodjax calibrate --choose-edge-keep chose, each home with test scans its own
    # (results/calibration_edge_keep.json).
    "avd": HomeScale(58, 201, 3.0, (3, 4, 4, 5, 6), (4, 5, 6), {n: (2.7, 4.5) for n in range(3, 7)},
                     12, 22, (12, 24), 0.5, 0.3,
                     {"Home_001": 0.3, "Home_008": 0.3, "Home_003": 0.0, "Office_001": 0.5, "Home_002": 0.0,
                      "Home_014": 0.8}),
}
DEFAULT_HOMES = "avd"


SCALE = 1000.0                      # image_structs world units are metres: world_pos * scale = mm


MAX_VIEW_DISTANCE = 3.0             # targets go where some grid point sees them from closer than this


@dataclasses.dataclass(frozen=True)
class Rect:
    """Oriented rectangle on the floor: centre, half extents along its own axes, yaw."""
    cx: float
    cy: float
    hx: float
    hy: float
    yaw: float = 0.0

    def to_local(self, points: np.ndarray) -> np.ndarray:
        c, s = np.cos(self.yaw), np.sin(self.yaw)
        d = np.asarray(points, np.float64) - (self.cx, self.cy)
        return np.stack([c * d[..., 0] + s * d[..., 1], -s * d[..., 0] + c * d[..., 1]], -1)

    def to_world(self, local: np.ndarray) -> np.ndarray:
        c, s = np.cos(self.yaw), np.sin(self.yaw)
        local = np.asarray(local, np.float64)
        return np.stack([self.cx + c * local[..., 0] - s * local[..., 1],
                         self.cy + s * local[..., 0] + c * local[..., 1]], -1)

    def distance(self, points: np.ndarray) -> np.ndarray:
        """Distance from each point to the rectangle (0 inside)."""
        local = np.abs(self.to_local(points)) - (self.hx, self.hy)
        return np.linalg.norm(np.maximum(local, 0.0), axis=-1)


@dataclasses.dataclass(frozen=True)
class Surface:
    """Where objects can stand: a rectangle at height z, objects up to max_height tall."""
    rect: Rect
    z: float
    kind: str                   # "floor", "under_table", "table", "cabinet", "shelf", "sofa", "stand"
    max_height: float = np.inf


@dataclasses.dataclass(frozen=True)
class Room:
    x0: float
    y0: float
    x1: float
    y1: float
    floor_texture: str
    floor_rgba: tuple
    wall_texture: str
    wall_rgba: tuple


@dataclasses.dataclass(frozen=True)
class Furniture:
    """kind: dining_table, side_table, shelf (kiva), bookcase, cabinet, sofa, tv_stand, partition, carton.

    footprint: the floor it blocks (local -y is its front); scale: of the pybullet_data model
    (tables, shelf); size: (w, d, h) of the generated ones."""
    kind: str
    footprint: Rect
    height: float
    scale: float
    texture: str
    rgba: tuple


@dataclasses.dataclass(frozen=True)
class Placement:
    """An object standing on a surface: a target instance (instance_id >= 1) or clutter (shape only)."""
    instance_id: int            # 0 for clutter
    shape: catalog.Shape
    x: float
    y: float
    z: float
    yaw: float
    surface: str


@dataclasses.dataclass(frozen=True)
class Light:
    direction: tuple            # towards the light (pybullet lightDirection)
    color: tuple
    ambient: float
    diffuse: float
    specular: float
    exposure: float             # camera gain applied to the rendered image


@dataclasses.dataclass(frozen=True)
class Home:
    name: str                   # "Home_001", "Office_001"
    rooms: tuple[Room, ...]
    walls: tuple[tuple[Rect, int], ...]   # wall boxes (footprint, index of the room whose texture it wears)
    doors: tuple[Rect, ...]     # door openings (kept free of furniture)
    furniture: tuple[Furniture, ...]
    surfaces: tuple[Surface, ...]


@dataclasses.dataclass(frozen=True)
class ScanLayout:
    name: str                   # "Home_001_1"
    home: Home
    targets: tuple[Placement, ...]
    clutter: tuple[Placement, ...]
    light: Light
    points: np.ndarray          # float [P, 2] grid points (x, y)
    moves: np.ndarray           # int32 [P * 12, 6] local view index per move, -1 impossible

    @property
    def num_views(self) -> int:
        return len(self.points) * NUM_HEADINGS

    @property
    def present_ids(self) -> list[int]:
        return sorted(p.instance_id for p in self.targets)

    def image_names(self) -> list[str]:
        return [image_name(self.name, v + 1) for v in range(self.num_views)]

    def camera(self, view: int) -> tuple[np.ndarray, np.ndarray]:
        """(eye [3], forward unit vector [3]) of a view, in pybullet coordinates."""
        point, heading = divmod(view, NUM_HEADINGS)
        yaw = heading * 2 * np.pi / NUM_HEADINGS
        eye = np.array([*self.points[point], CAMERA_HEIGHT])
        forward = np.array([np.cos(yaw) * np.cos(CAMERA_PITCH), np.sin(yaw) * np.cos(CAMERA_PITCH),
                            np.sin(CAMERA_PITCH)])
        return eye, forward

    def avd_poses(self) -> dict[str, np.ndarray]:
        """world_pos, direction, R, t, cluster_id of every view in the .mat convention (y up, metres).

        R maps world to camera (x right, y down, z along the optical axis); world_pos = -R^T t,
        direction = R^T [0, 0, 1]."""
        n = self.num_views
        out = {"world_pos": np.zeros((n, 3)), "direction": np.zeros((n, 3)), "R": np.zeros((n, 3, 3)),
               "t": np.zeros((n, 3)), "cluster_id": np.arange(n) // NUM_HEADINGS}
        for v in range(n):
            eye, forward = self.camera(v)
            right = np.cross(forward, (0.0, 0.0, 1.0))
            right /= np.linalg.norm(right)
            down = np.cross(forward, right)
            R = np.stack([_to_avd(right), _to_avd(down), _to_avd(forward)])
            out["R"][v] = R
            out["world_pos"][v] = _to_avd(eye)
            out["t"][v] = -R @ _to_avd(eye)
            out["direction"][v] = _to_avd(forward)
        return out


def _to_avd(v: np.ndarray) -> np.ndarray:
    """pybullet (z up) -> the .mat frame (y up, right-handed): (x, y, z) -> (x, z, -y)."""
    return np.array([v[0], v[2], -v[1]])


def image_name(scan: str, index: int) -> str:
    """AVD RGB name: scene type, scene number, scan, image index (1..n), camera 01, type 01."""
    kind, number, scan_number = scan.split("_")
    return f"{0 if kind == 'Home' else 1}{int(number):03d}{int(scan_number)}{index:06d}0101.jpg"


def rng_for(seed: int, *names: str) -> np.random.Generator:
    """A generator that depends only on the seed and the names (stable across processes and runs)."""
    return np.random.default_rng([seed, *(zlib.crc32(name.encode()) for name in names)])


def tint(rng, brightness: float) -> tuple:
    """A colour near grey/wood tones, times a brightness (room light baked into the surface)."""
    hue = rng.uniform(0.75, 1.0, 3)
    return tuple(float(v) for v in np.clip(hue * brightness, 0, 1)) + (1.0,)
