"""What the synthetic homes are made of: the 33 target instances, clutter, furniture, textures.

Pure data (no pybullet): the layout code places these by their footprint, the renderer builds them.
Every mesh and texture ships inside the pybullet_data package; box and lathe ("turned") shapes are
generated meshes wearing pybullet_data textures as their printed labels.

Instance ids keep the real AVD's look-alike groups at the same ids ({15, 28, 29, 30, 31},
{22, 23, 24}, {10, 11}: same shape, other colour), so protocols that merge those groups apply unchanged.
"""

from __future__ import annotations

import dataclasses
import functools
from pathlib import Path

import numpy as np
import pybullet_data

DATA = Path(pybullet_data.getDataPath())


@dataclasses.dataclass(frozen=True)
class Shape:
    """How to build an object. kind: "mesh" (obj file of pybullet_data), "box" or "lathe".

    mesh: `source` is the obj path, scaled so that its largest side is `size` metres, then rotated by
          `upright` (Euler xyz, radians; some meshes are modelled y-up).
    box:  `size` = (x, y, z) metres, the label texture wrapped once around the faces.
    lathe: `size` = (radius, height); `source` names a profile in LATHE_PROFILES.
    """
    kind: str
    size: tuple[float, ...] | float
    source: str = ""
    texture: str = ""                       # pybullet_data path, "" = the mesh's own material
    rgba: tuple[float, float, float, float] = (1.0, 1.0, 1.0, 1.0)
    upright: tuple[float, float, float] = (0.0, 0.0, 0.0)


@dataclasses.dataclass(frozen=True)
class Instance:
    id: int
    name: str
    shape: Shape


def _box(size, texture, rgba):
    return Shape("box", size, texture=texture, rgba=rgba)


def _lathe(profile, radius, height, texture, rgba):
    return Shape("lathe", (radius, height), source=profile, texture=texture, rgba=rgba)


def _mesh(path, size, rgba=(1, 1, 1, 1), texture="", upright=(0.0, 0.0, 0.0)):
    return Shape("mesh", size, source=path, texture=texture, rgba=rgba, upright=upright)


_Y_UP = (np.pi / 2, 0.0, 0.0)  # meshes modelled with y up stand on z after this rotation
_GRANOLA = ((0.19, 0.04, 0.13), "colors16.png")
_CEREAL = ((0.19, 0.07, 0.27), "tex256.png")

INSTANCES: tuple[Instance, ...] = (
    Instance(1, "yellow_duck", _mesh("duck.obj", 0.17, upright=_Y_UP)),
    Instance(2, "brown_teddy", _mesh("teddy2_VHACD_CHs.obj", 0.26, rgba=(0.62, 0.42, 0.25, 1), upright=_Y_UP)),
    Instance(3, "soccer_ball", _mesh("soccerball.obj", 0.2)),
    Instance(4, "orange_blob", _mesh("random_urdfs/012/012.obj", 0.15, rgba=(0.95, 0.5, 0.1, 1))),
    Instance(5, "red_lego_brick", _mesh("lego/lego.obj", 0.11, rgba=(0.85, 0.1, 0.1, 1))),
    Instance(6, "jenga_block", _mesh("jenga/jenga.obj", 0.25)),
    Instance(7, "shape_sorter", _mesh("toys/shape_sorter.obj", 0.2, upright=_Y_UP)),
    Instance(8, "green_prism", _mesh("toys/prism.obj", 0.14, upright=_Y_UP)),
    Instance(9, "blue_cylinder_toy", _mesh("toys/cylinder.obj", 0.13, upright=_Y_UP)),
    Instance(10, "cereal_box_honey", _box(*_CEREAL, (1.0, 0.85, 0.35, 1))),
    Instance(11, "cereal_box_almond", _box(*_CEREAL, (0.45, 0.6, 1.0, 1))),
    Instance(12, "tomato_can", _lathe("can", 0.04, 0.11, "racecar/meshes/wheel.jpg", (1.0, 0.45, 0.4, 1))),
    Instance(13, "concave_box", _mesh("toys/concave_box.obj", 0.18, rgba=(0.8, 0.75, 0.3, 1), upright=_Y_UP)),
    Instance(14, "rice_box", _box((0.14, 0.06, 0.2), "domino/domino.jpg", (1.0, 0.9, 0.7, 1))),
    Instance(15, "granola_box_chocolate", _box(*_GRANOLA, (0.55, 0.35, 0.2, 1))),
    Instance(16, "picture_cube", _box((0.1, 0.1, 0.1), "cube.png", (1, 1, 1, 1))),
    Instance(17, "pink_bottle", _lathe("bottle", 0.04, 0.2, "uvmap.png", (1.0, 0.55, 0.75, 1))),
    Instance(18, "chips_tube", _lathe("can", 0.038, 0.24, "quadruped/t-motor.jpg", (1.0, 0.6, 0.35, 1))),
    Instance(19, "green_blob", _mesh("random_urdfs/037/037.obj", 0.15, rgba=(0.2, 0.7, 0.25, 1))),
    Instance(20, "snack_pack", _box((0.15, 0.03, 0.1), "laikago/laikago_tex.jpg", (1.0, 0.95, 0.6, 1))),
    Instance(21, "energy_can", _lathe("can", 0.027, 0.135, "checker_blue.png", (0.6, 0.7, 1.0, 1))),
    Instance(22, "mug_white", _mesh("objects/mug.obj", 0.11, rgba=(0.95, 0.95, 0.92, 1))),
    Instance(23, "mug_gold", _mesh("objects/mug.obj", 0.11, rgba=(0.9, 0.7, 0.2, 1))),
    Instance(24, "mug_blue", _mesh("objects/mug.obj", 0.11, rgba=(0.25, 0.4, 0.9, 1))),
    Instance(25, "fruit_snack_box", _box((0.16, 0.05, 0.2), "aliengo/meshes/aliengo.png", (1.0, 0.8, 0.9, 1))),
    Instance(26, "hot_sauce_bottle", _lathe("bottle", 0.028, 0.17, "table/table.png", (0.75, 0.12, 0.08, 1))),
    Instance(27, "shampoo_bottle", _lathe("bottle", 0.04, 0.22, "heightmaps/gimp_overlay_out.png", (0.5, 0.9, 0.5, 1))),
    Instance(28, "granola_box_almond", _box(*_GRANOLA, (0.95, 0.8, 0.45, 1))),
    Instance(29, "granola_box_cashew", _box(*_GRANOLA, (0.55, 0.8, 0.45, 1))),
    Instance(30, "granola_box_peanut", _box(*_GRANOLA, (0.95, 0.45, 0.3, 1))),
    Instance(31, "granola_box_mixed_nut", _box(*_GRANOLA, (0.65, 0.45, 0.8, 1))),
    Instance(32, "paper_plate", _lathe("plate", 0.11, 0.02, "", (0.97, 0.97, 0.95, 1))),
    Instance(33, "red_cup", _lathe("cup", 0.045, 0.12, "", (0.85, 0.08, 0.1, 1))),
)
assert [inst.id for inst in INSTANCES] == list(range(1, 34))

NAMES_BY_ID: dict[int, str] = {0: "background", **{inst.id: inst.name for inst in INSTANCES}}
LOOK_ALIKE_GROUPS = ((15, 28, 29, 30, 31), (22, 23, 24), (10, 11))

# Profiles of turned shapes: (radius fraction, height fraction) from the bottom up.
LATHE_PROFILES: dict[str, tuple[tuple[float, float], ...]] = {
    "can": ((0.92, 0.0), (1.0, 0.04), (1.0, 0.96), (0.92, 1.0)),
    "bottle": ((0.95, 0.0), (1.0, 0.05), (1.0, 0.6), (0.75, 0.75), (0.38, 0.85), (0.38, 1.0)),
    "cup": ((0.75, 0.0), (0.78, 0.03), (1.0, 1.0)),
    "plate": ((0.6, 0.0), (0.65, 0.3), (1.0, 1.0)),
}

# Unlabelled clutter (background class): procedural objects, toys, books, trays.
CLUTTER_MESHES = tuple(f"random_urdfs/{i:03d}/{i:03d}.obj" for i in range(100, 160))
BOOK_TEXTURES = ("jenga/jenga.png", "table/table.png", "tex256.png", "uvmap.png", "colors16.png")

# Surfaces (pybullet_data textures, tinted per room so that no two rooms look alike).
FLOOR_TEXTURES = ("table/table.png", "checker_grid.jpg", "checker_blue.png", "tray/tray.jpg",
                  "roboschool/models_outdoor/stadium/stadium_grass.jpg", "heightmaps/gimp_overlay_out.png")
WALL_TEXTURES = ("table/table.png", "tray/tray.jpg", "", "")   # "" = plain paint
WOOD_TEXTURES = ("table/table.png",)
FABRIC_TEXTURES = ("roboschool/models_outdoor/stadium/stadium_grass.jpg", "heightmaps/gimp_overlay_out.png",
                   "a1/meshes/trunk_A1.png")


@functools.lru_cache(maxsize=None)
def mesh_bounds(path: str) -> tuple[np.ndarray, np.ndarray]:
    """(min, max) corner of an obj file's vertices (visual-only bodies have no AABB in pybullet)."""
    vertices = [line.split()[1:4] for line in (DATA / path).read_text().splitlines() if line.startswith("v ")]
    v = np.asarray(vertices, np.float64)
    return v.min(0), v.max(0)


def footprint_radius(shape: Shape) -> float:
    """Radius of the disc an object needs on a surface (placement spacing)."""
    if shape.kind == "box":
        return 0.5 * float(np.hypot(shape.size[0], shape.size[1]))
    if shape.kind == "lathe":
        return float(shape.size[0])
    return 0.5 * float(shape.size)


def height_of(shape: Shape) -> float:
    """Approximate standing height (shelf clearance)."""
    if shape.kind == "box":
        return float(shape.size[2])
    if shape.kind == "lathe":
        return float(shape.size[1])
    return float(shape.size)
