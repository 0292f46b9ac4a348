"""The furniture of a synthetic AVD home: which pieces, their sizes, looks and surfaces, placed in the rooms
clear of doors and of each other (part of avd_homes.dataset_layout)."""

from __future__ import annotations

import numpy as np

from precompute.synth import catalog
from precompute.synth.avd_layout import WALL_THICKNESS, Furniture, Rect, Surface, tint


# (kind, weight at home, weight in the office)
_FURNITURE_KINDS = (("dining_table", 2, 3), ("side_table", 2, 1), ("shelf", 1, 1), ("bookcase", 2, 2), ("cabinet", 3, 2),
                    ("sofa", 2, 0), ("tv_stand", 1, 0), ("partition", 0, 2), ("carton", 0, 2))


def _furniture_size(kind: str, rng: np.random.Generator) -> tuple[float, float, float, float]:
    """(w, d, h, scale) of one piece."""
    if kind == "dining_table":   # table/table.urdf: 1.5 x 1.0 x 0.625 at scale 1
        s = rng.uniform(0.6, 0.85)
        return 1.5 * s, 1.0 * s, 0.625 * s, s
    if kind == "side_table":     # table_square: 0.6 x 0.6 x 0.64
        s = rng.uniform(0.8, 1.05)
        return 0.6 * s, 0.6 * s, 0.64 * s, s
    if kind == "shelf":          # kiva_shelf: 0.91 x 0.88 x 2.32
        s = rng.uniform(0.6, 0.75)
        return 0.91 * s, 0.88 * s, 2.32 * s, s
    if kind == "bookcase":
        return rng.uniform(0.7, 1.0), rng.uniform(0.3, 0.38), rng.uniform(1.5, 1.9), 1.0
    if kind == "cabinet":
        return rng.uniform(0.7, 1.4), rng.uniform(0.4, 0.55), rng.uniform(0.7, 0.95), 1.0
    if kind == "sofa":
        return rng.uniform(1.4, 1.9), rng.uniform(0.75, 0.9), 0.8, 1.0
    if kind == "tv_stand":
        return rng.uniform(1.0, 1.4), 0.42, 0.5, 1.0
    if kind == "partition":
        return rng.uniform(0.9, 1.4), 0.06, rng.uniform(1.3, 1.7), 1.0
    return rng.uniform(0.35, 0.55), rng.uniform(0.3, 0.45), rng.uniform(0.3, 0.55), 1.0  # carton


def surfaces_of(piece: Furniture) -> list[Surface]:
    """Where objects stand on a piece (in its own frame: -y is the front)."""
    f, h = piece.footprint, piece.height

    def sub(cx, cy, hx, hy):
        return Rect(*f.to_world(np.array([cx, cy])), hx, hy, f.yaw)

    if piece.kind in ("dining_table", "side_table"):
        return [Surface(sub(0, 0, f.hx - 0.05, f.hy - 0.05), h, "table"),
                Surface(sub(0, 0, f.hx - 0.12, f.hy - 0.12), 0.0, "under_table", max_height=h - 0.1)]
    if piece.kind == "shelf":  # kiva_shelf boards (at scale 1), the ones a camera at 1.1 m sees into
        boards = (0.384, 0.814, 1.074, 1.304, 1.544)
        return [Surface(sub(0, 0, f.hx - 0.06, f.hy - 0.06), z * piece.scale, "shelf",
                        max_height=(top - z) * piece.scale - 0.03)
                for z, top in zip(boards, boards[1:] + (1.794,)) if z * piece.scale < 1.25]
    if piece.kind == "bookcase":
        return [Surface(sub(0, 0, f.hx - BOOKCASE_BOARD - 0.02, f.hy - 0.04), z + BOOKCASE_BOARD, "shelf",
                        max_height=top - z - BOOKCASE_BOARD - 0.03)
                for z, top in zip(bookcase_boards(h), bookcase_boards(h)[1:]) if z < 1.25]
    if piece.kind == "cabinet":
        return [Surface(sub(0, 0, f.hx - 0.05, f.hy - 0.05), h, "cabinet")]
    if piece.kind == "sofa":   # seat in front of the back rest, between the arms
        return [Surface(sub(0, -0.12, f.hx - 0.2, f.hy - 0.3), 0.42, "sofa")]
    if piece.kind == "tv_stand":  # the screen stands at the back
        return [Surface(sub(0, -0.1, f.hx - 0.05, 0.08), h, "stand")]
    if piece.kind == "carton":
        return [Surface(sub(0, 0, f.hx - 0.04, f.hy - 0.04), h, "cabinet")]
    return []


BOOKCASE_BOARD = 0.025   # board thickness


def bookcase_boards(height: float) -> list[float]:
    """Heights of the bottom of each board, floor to top, as many as fit 0.36 m apart, evenly spaced."""
    count = int(round(height / 0.36))
    return [float(z) for z in np.linspace(0.06, height - BOOKCASE_BOARD, count + 1)]


def place_furniture(rng, rooms, doors, office: bool) -> list[Furniture]:
    weights = np.array([k[2] if office else k[1] for k in _FURNITURE_KINDS], np.float64)
    pieces: list[Furniture] = []
    repeats = {"cabinet": 2, "carton": 2}
    keep_clear = [Rect(d.cx, d.cy, d.hx + 0.5, d.hy + 0.5) for d in doors]
    for x0, y0, x1, y1 in rooms:
        area = (x1 - x0) * (y1 - y0)
        wanted = int(np.clip(round(area / 3.0 + rng.uniform(0, 1.5)), 2, 5))
        placed, attempts, in_room = 0, 0, []
        while placed < wanted and attempts < 60:
            attempts += 1
            kind = _FURNITURE_KINDS[rng.choice(len(weights), p=weights / weights.sum())][0]
            if in_room.count(kind) >= repeats.get(kind, 1) or (
                    kind == "shelf" and any(p.kind == "shelf" for p in pieces)):  # 10k triangles: one per home
                continue
            w, d, h, scale = _furniture_size(kind, rng)
            inner = WALL_THICKNESS + 0.02
            middle = kind in ("dining_table", "partition", "carton") and rng.random() < 0.5
            if middle:
                yaw = float(rng.choice([0.0, np.pi / 2]) + rng.uniform(-0.15, 0.15))
                cx, cy = rng.uniform(x0 + 1.0, x1 - 1.0), rng.uniform(y0 + 1.0, y1 - 1.0)
            else:  # back to a wall, front (local -y) towards the room
                side = int(rng.integers(4))
                yaw = (np.pi, 0.0, np.pi / 2, -np.pi / 2)[side]
                along = rng.uniform(0.0, 1.0)
                if side in (0, 1):   # south, north wall
                    cx = x0 + inner + w / 2 + along * max(0.0, x1 - x0 - 2 * inner - w)
                    cy = y0 + inner + d / 2 if side == 0 else y1 - inner - d / 2
                else:                # west, east wall
                    cy = y0 + inner + w / 2 + along * max(0.0, y1 - y0 - 2 * inner - w)
                    cx = x0 + inner + d / 2 if side == 2 else x1 - inner - d / 2
            rect = Rect(float(cx), float(cy), w / 2, d / 2, float(yaw))
            corners = rect.to_world(np.array([[-w, -d], [w, -d], [w, d], [-w, d]]) / 2)
            inside = ((corners[:, 0] >= x0 + inner - 1e-6) & (corners[:, 0] <= x1 - inner + 1e-6)
                      & (corners[:, 1] >= y0 + inner - 1e-6) & (corners[:, 1] <= y1 - inner + 1e-6)).all()
            if not inside or any(_rects_overlap(rect, other.footprint, 0.1) for other in pieces) \
                    or any(_rects_overlap(rect, zone, 0.0) for zone in keep_clear):
                continue
            texture, rgba = _furniture_look(kind, rng)
            pieces.append(Furniture(kind, rect, h, scale, texture, rgba))
            in_room.append(kind)
            placed += 1
    return pieces


def _furniture_look(kind: str, rng) -> tuple[str, tuple]:
    if kind in ("sofa", "partition"):
        texture = str(rng.choice(catalog.FABRIC_TEXTURES))
        return texture, tint(rng, rng.uniform(0.45, 0.9))
    if kind == "carton":
        return "tray/tray.jpg", (0.85, 0.65, 0.42, 1.0)
    if kind == "tv_stand":
        return str(rng.choice(catalog.WOOD_TEXTURES)), tint(rng, rng.uniform(0.35, 0.6))
    if kind in ("cabinet", "dining_table", "side_table", "bookcase"):
        return str(rng.choice(catalog.WOOD_TEXTURES)), tint(rng, rng.uniform(0.6, 1.0))
    return "", tint(rng, rng.uniform(0.7, 1.0))  # the shelf keeps its own material, tinted


def _rects_overlap(a: Rect, b: Rect, margin: float) -> bool:
    """Separating-axis test of two oriented rectangles grown by margin."""
    def corners(r):
        return r.to_world(np.array([[-1, -1], [1, -1], [1, 1], [-1, 1]]) * (r.hx + margin / 2, r.hy + margin / 2))
    ca, cb = corners(a), corners(b)
    for r in (a, b):
        for axis in (np.array([np.cos(r.yaw), np.sin(r.yaw)]), np.array([-np.sin(r.yaw), np.cos(r.yaw)])):
            pa, pb = ca @ axis, cb @ axis
            if pa.max() < pb.min() or pb.max() < pa.min():
                return False
    return True
