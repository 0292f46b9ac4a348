"""Build a layout (avd_homes) in a pybullet client: visual-only bodies, textured, nothing simulated.

Generated shapes (walls, floors, boxes, turned bottles and cans) are meshes with explicit UVs, so a
texture tiles over a wall at its real scale instead of stretching. `body_instance` maps each body id to
its AVD instance id (0 for everything that is not a target), which turns pybullet's segmentation mask
into instance masks.
"""

from __future__ import annotations

import functools

import numpy as np
import pybullet as p

from precompute.synth import catalog
from precompute.synth.avd_layout import WALL_HEIGHT, WALL_THICKNESS, Furniture, Placement, Rect, ScanLayout
from precompute.synth.furniture import BOOKCASE_BOARD, bookcase_boards

FLOOR_TILE = 0.6   # metres per texture repeat on floors
WALL_TILE = 1.2
DOOR_HEIGHT = 2.05


class SceneBuilder:
    """Creates bodies in one pybullet client and remembers which body is which instance."""

    def __init__(self, client: int):
        self.client = client
        self.body_instance: dict[int, int] = {}
        self._textures: dict[str, int] = {}

    # ------------------------------------------------------------------ primitives
    def texture(self, path: str) -> int:
        if path not in self._textures:
            self._textures[path] = p.loadTexture(str(catalog.DATA / path), physicsClientId=self.client)
        return self._textures[path]

    def mesh_body(self, mesh: tuple, position, yaw: float, rgba, texture: str, instance_id: int = 0,
                  roll_pitch=(0.0, 0.0)) -> int:
        vertices, indices, uvs, normals = mesh
        shape = p.createVisualShape(p.GEOM_MESH, vertices=vertices, indices=indices, uvs=uvs, normals=normals,
                                    rgbaColor=rgba, physicsClientId=self.client)
        return self._body(shape, position, (*roll_pitch, yaw), rgba, texture, instance_id)

    def _body(self, shape: int, position, euler, rgba, texture: str, instance_id: int) -> int:
        body = p.createMultiBody(0, baseVisualShapeIndex=shape, basePosition=list(position),
                                 baseOrientation=p.getQuaternionFromEuler(euler), physicsClientId=self.client)
        if texture:
            p.changeVisualShape(body, -1, textureUniqueId=self.texture(texture), rgbaColor=list(rgba),
                                physicsClientId=self.client)
        self.body_instance[body] = instance_id
        return body

    def box(self, rect: Rect, z0: float, height: float, rgba, texture: str = "", tile: float | None = None,
            instance_id: int = 0) -> int:
        size = (2 * rect.hx, 2 * rect.hy, height)
        return self.mesh_body(box_mesh(size, tile), (rect.cx, rect.cy, z0 + height / 2), rect.yaw, rgba, texture,
                              instance_id)

    def urdf(self, path: str, centre, yaw: float, scale: float, rgba=None) -> int:
        body = p.loadURDF(str(catalog.DATA / path), globalScaling=scale, useFixedBase=True, physicsClientId=self.client)
        return self._place_loaded(body, centre, yaw, rgba)

    def sdf(self, path: str, centre, yaw: float, scale: float, rgba=None) -> int:
        body = p.loadSDF(str(catalog.DATA / path), globalScaling=scale, physicsClientId=self.client)[0]
        return self._place_loaded(body, centre, yaw, rgba)

    def _place_loaded(self, body: int, centre, yaw: float, rgba) -> int:
        """Put a loaded model with its footprint centred on `centre` and its bottom on the floor."""
        p.resetBasePositionAndOrientation(body, [0, 0, 0], [0, 0, 0, 1], physicsClientId=self.client)
        lo, hi = (np.array(v) for v in p.getAABB(body, physicsClientId=self.client))
        offset = Rect(0, 0, 0, 0, yaw).to_world((lo[:2] + hi[:2]) / 2)
        p.resetBasePositionAndOrientation(body, [centre[0] - offset[0], centre[1] - offset[1], -lo[2]],
                                          p.getQuaternionFromEuler((0, 0, yaw)), physicsClientId=self.client)
        if rgba is not None:
            for shape in p.getVisualShapeData(body, physicsClientId=self.client):
                p.changeVisualShape(body, shape[1], rgbaColor=list(rgba), physicsClientId=self.client)
        self.body_instance[body] = 0
        return body

    # ------------------------------------------------------------------ objects
    def place(self, placement: Placement) -> int:
        """A target instance or a clutter object standing on its surface."""
        shape = placement.shape
        if shape.kind == "mesh":
            return self._mesh_object(shape, placement)
        mesh = box_mesh(shape.size) if shape.kind == "box" else lathe_mesh(shape.source, *shape.size)
        # Generated meshes are centred; their bottom goes on the surface.
        half_height = catalog.height_of(shape) / 2 if shape.kind == "box" else 0.0
        return self.mesh_body(mesh, (placement.x, placement.y, placement.z + half_height), placement.yaw,
                              shape.rgba, shape.texture, placement.instance_id)

    def _mesh_object(self, shape: catalog.Shape, placement: Placement) -> int:
        scale, offset = _mesh_fit(shape.source, float(shape.size), shape.upright)
        visual = p.createVisualShape(p.GEOM_MESH, fileName=str(catalog.DATA / shape.source), meshScale=[scale] * 3,
                                     rgbaColor=list(shape.rgba), visualFrameOrientation=p.getQuaternionFromEuler(shape.upright),
                                     visualFramePosition=list(offset), physicsClientId=self.client)
        return self._body(visual, (placement.x, placement.y, placement.z), (0, 0, placement.yaw), shape.rgba,
                          shape.texture, placement.instance_id)

    # ------------------------------------------------------------------ furniture and rooms
    def furniture(self, piece: Furniture) -> None:
        f, h = piece.footprint, piece.height
        centre = (f.cx, f.cy)
        if piece.kind == "dining_table":
            self.urdf("table/table.urdf", centre, f.yaw, piece.scale, piece.rgba)
        elif piece.kind == "side_table":
            self.urdf("table_square/table_square.urdf", centre, f.yaw, piece.scale, piece.rgba)
        elif piece.kind == "shelf":
            self.sdf("kiva_shelf/model.sdf", centre, f.yaw, piece.scale, piece.rgba)
        elif piece.kind == "bookcase":
            self._bookcase(piece)
        elif piece.kind == "sofa":  # seat, back rest, two arm rests
            self.box(_part(f, 0, 0, f.hx, f.hy), 0.0, 0.42, piece.rgba, piece.texture, 0.5)
            self.box(_part(f, 0, f.hy - 0.1, f.hx, 0.1), 0.42, h - 0.42, piece.rgba, piece.texture, 0.5)
            for side in (-1, 1):
                self.box(_part(f, side * (f.hx - 0.08), 0, 0.08, f.hy), 0.42, 0.2, piece.rgba, piece.texture, 0.5)
        elif piece.kind == "tv_stand":  # a dark screen on top, towards the back: an occluder at eye height
            self.box(f, 0.0, h, piece.rgba, piece.texture, 0.8)
            screen = _part(f, 0.0, 0.1, f.hx * 0.85, 0.03)
            self.box(screen, h, 0.55 * f.hx * 2 * 0.56, (0.05, 0.05, 0.06, 1.0))
        else:  # cabinet, partition, carton: one textured block
            self.box(f, 0.0, h, piece.rgba, piece.texture, 0.8)

    def _bookcase(self, piece: Furniture) -> None:
        """Open shelves from boards: two sides, a back, boards (a few hundred pixels of triangles, not 10k)."""
        f, h, t = piece.footprint, piece.height, BOOKCASE_BOARD
        for side in (-1, 1):
            self.box(_part(f, side * (f.hx - t / 2), 0, t / 2, f.hy), 0.0, h, piece.rgba, piece.texture, 0.8)
        self.box(_part(f, 0, f.hy - t / 2, f.hx, t / 2), 0.0, h, piece.rgba, piece.texture, 0.8)
        for z in bookcase_boards(h):
            self.box(_part(f, 0, 0, f.hx - t, f.hy - t), z, t, piece.rgba, piece.texture, 0.8)

    def scan(self, layout: ScanLayout) -> None:
        """Objects first, then furniture, walls and floors: the renderer draws bodies in creation order and
        skips shading pixels already covered by something nearer, so near things first is faster."""
        home = layout.home
        for placement in (*layout.targets, *layout.clutter):
            self.place(placement)
        for piece in home.furniture:
            self.furniture(piece)
        for rect, room_index in home.walls:
            room = home.rooms[room_index]
            self.box(rect, 0.0, WALL_HEIGHT, room.wall_rgba, room.wall_texture, WALL_TILE)
        for door in home.doors:  # the wall above a door: along the wall as wide as the door, as thick as the walls
            across_x = door.hx < door.hy
            lintel = Rect(door.cx, door.cy, WALL_THICKNESS if across_x else door.hx,
                          door.hy if across_x else WALL_THICKNESS)
            self.box(lintel, DOOR_HEIGHT, WALL_HEIGHT - DOOR_HEIGHT, home.rooms[0].wall_rgba,
                     home.rooms[0].wall_texture, WALL_TILE)
        for room in home.rooms:
            floor = Rect((room.x0 + room.x1) / 2, (room.y0 + room.y1) / 2, (room.x1 - room.x0) / 2,
                         (room.y1 - room.y0) / 2)
            self.box(floor, -0.02, 0.02, room.floor_rgba, room.floor_texture, FLOOR_TILE)
            self.box(floor, WALL_HEIGHT, 0.02, (0.93, 0.93, 0.9, 1.0))

    def instance_lut(self) -> np.ndarray:
        """int array: instance id of segmentation value s at index s + 1 (s = -1 is no body)."""
        lut = np.zeros(max(self.body_instance, default=0) + 2, np.int32)
        for body, instance_id in self.body_instance.items():
            lut[body + 1] = instance_id
        return lut


def _part(footprint: Rect, x: float, y: float, hx: float, hy: float) -> Rect:
    """A rectangle given in a piece's own frame (x along it, -y its front), in world coordinates."""
    return Rect(*footprint.to_world(np.array([x, y])), hx, hy, footprint.yaw)


@functools.lru_cache(maxsize=None)
def _mesh_fit(path: str, size: float, upright: tuple) -> tuple[float, tuple]:
    """Scale that makes the mesh's largest side `size`, and the offset that stands it centred on z = 0."""
    lo, hi = catalog.mesh_bounds(path)
    scale = size / float((hi - lo).max())
    corners = np.array([[x, y, z] for x in (lo[0], hi[0]) for y in (lo[1], hi[1]) for z in (lo[2], hi[2])]) * scale
    rotation = np.array(p.getMatrixFromQuaternion(p.getQuaternionFromEuler(upright))).reshape(3, 3)
    turned = corners @ rotation.T
    centre = (turned.min(0) + turned.max(0)) / 2
    return scale, (float(-centre[0]), float(-centre[1]), float(-turned[:, 2].min()))


# ====================================================================== generated meshes
def box_mesh(size, tile: float | None = None) -> tuple:
    """Box centred on the origin. UVs: each face shows the texture once, or repeats every `tile` metres."""
    half = np.asarray(size, np.float64) / 2
    vertices, indices, uvs, normals = [], [], [], []
    for axis in range(3):
        for sign in (-1.0, 1.0):
            u_axis, v_axis = [a for a in range(3) if a != axis]
            normal = np.zeros(3)
            normal[axis] = sign
            base = len(vertices)
            for du, dv in ((-1, -1), (1, -1), (1, 1), (-1, 1)):
                corner = np.zeros(3)
                corner[axis] = sign * half[axis]
                corner[u_axis], corner[v_axis] = du * half[u_axis], dv * half[v_axis]
                vertices.append(corner.tolist())
                normals.append(normal.tolist())
                if tile is None:
                    uvs.append([(du + 1) / 2, (dv + 1) / 2])
                else:
                    uvs.append([(du + 1) * half[u_axis] / tile, (dv + 1) * half[v_axis] / tile])
            # Counter-clockwise seen from outside.
            quad = [0, 1, 2, 0, 2, 3] if (sign > 0) == (axis != 1) else [0, 2, 1, 0, 3, 2]
            indices.extend(base + i for i in quad)
    return vertices, indices, uvs, normals


def lathe_mesh(profile_name: str, radius: float, height: float, segments: int = 18) -> tuple:
    """Turned shape (can, bottle, cup, plate) standing on z = 0, texture wrapped once around it."""
    profile = catalog.LATHE_PROFILES[profile_name]
    vertices, indices, uvs, normals = [], [], [], []
    for r_frac, z_frac in profile:
        for j in range(segments + 1):
            angle = 2 * np.pi * j / segments
            c, s = np.cos(angle), np.sin(angle)
            vertices.append([radius * r_frac * c, radius * r_frac * s, height * z_frac])
            uvs.append([j / segments, z_frac])
            normals.append([c, s, 0.0])
    ring = segments + 1
    for level in range(len(profile) - 1):
        for j in range(segments):
            a, b = level * ring + j, level * ring + j + 1
            indices.extend([a, b, b + ring, a, b + ring, a + ring])
    # Bottom cap (cups and plates stay open on top).
    centre = len(vertices)
    vertices.append([0.0, 0.0, 0.0])
    uvs.append([0.5, 0.0])
    normals.append([0.0, 0.0, -1.0])
    for j in range(segments):
        indices.extend([centre, j + 1, j])
    if profile_name in ("can", "bottle"):
        top = len(vertices)
        vertices.append([0.0, 0.0, height])
        uvs.append([0.5, 1.0])
        normals.append([0.0, 0.0, 1.0])
        last = (len(profile) - 1) * ring
        indices.extend(i for j in range(segments) for i in (top, last + j, last + j + 1))
    return vertices, indices, uvs, normals
