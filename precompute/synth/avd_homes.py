"""Layout of the synthetic AVD homes: rooms, furniture, target instances, the robot's grid and moves.

Pure numpy, no rendering: `dataset_layout(seed)` decides every scan of the dataset at once (milliseconds),
so each rendering process can rebuild any scan by name and the result does not depend on which process
renders what. A home (Home_001) is shared by its scans (Home_001_1, Home_001_2): same rooms and
furniture; the second scan has some instances moved, removed and added, and other light.

Coordinates are pybullet's: metres, z up, yaw counter-clockwise from +x. Rooms are axis-aligned and
their boundaries lie half-way between lattice lines, so a grid point is never on a wall.

Moves (aodjax.actions order). Heading k (0..11) looks at yaw 30k degrees; index within a grid point
increases counter-clockwise (rotate_ccw: k+1, rotate_cw: k-1), as in the real dataset. A translation
goes to the lattice neighbour (8-neighbourhood, 0.3 m axial or 0.42 m diagonal) whose direction is
closest to the heading (forward), heading+90 (left), heading-90 (right) or heading+180 (backward),
keeping the heading: with 30-degree headings the closest neighbour is never more than 15 degrees
off. Headings 0/90/180/270 move axially, the others diagonally. A translation exists when the
neighbour is a grid point and the straight path to it is free, and the scale's edge_keep keeps that
path as a captured move (captured_edges); forward and backward (and left and right) are exact inverses.
"""

from __future__ import annotations

import numpy as np

from precompute.synth import catalog
from precompute.synth.avd_layout import (DEFAULT_HOMES, GRID_STEP, HOME_SCALES, HOMES, MAX_VIEW_DISTANCE,
                                         NUM_HEADINGS, ROBOT_RADIUS, SCANS, WALL_THICKNESS, Home, HomeScale, Light,
                                         Placement, Rect, Room, ScanLayout, Surface, rng_for, tint)
from precompute.synth.furniture import place_furniture, surfaces_of

# Lattice neighbour offsets by direction (multiples of 45 degrees, counter-clockwise from +x).
_NEIGHBOURS = np.array([(1, 0), (1, 1), (0, 1), (-1, 1), (-1, 0), (-1, -1), (0, -1), (1, -1)])
# Direction of each move relative to the heading (rotations have none).
_MOVE_OFFSET_DEG = {2: 90.0, 3: -90.0, 4: 0.0, 5: 180.0}


# ====================================================================== data


# ====================================================================== rooms
def _snap(value: float) -> float:
    """Nearest boundary coordinate: half-way between lattice lines."""
    return GRID_STEP * (np.round(value / GRID_STEP - 0.5) + 0.5)


def _make_rooms(rng: np.random.Generator, office: bool,
                scale: HomeScale) -> tuple[list[tuple[float, float, float, float]], list[Rect]]:
    """Rectangles, each next one sharing part of an edge (with a door) with an earlier one; fewer than drawn
    when no room fits on after many tries."""
    num_rooms = int(rng.choice(list(scale.office_rooms if office else scale.home_rooms)))
    side = scale.room_side[num_rooms]
    rooms = [(_snap(0.0), _snap(0.0), _snap(rng.uniform(*side)), _snap(rng.uniform(*side)))]
    doors = []
    for _ in range(500):
        if len(rooms) == num_rooms:
            break
        base = rooms[int(rng.integers(len(rooms)))]
        w, d = _snap(rng.uniform(*side)), _snap(rng.uniform(*side))
        east = rng.random() < 0.5
        if east:  # new room to the east, overlapping in y
            y0 = _snap(base[1] + rng.uniform(-0.6, 0.6))
            room = (base[2], y0, base[2] + w, y0 + d)
            lo, hi = max(base[1], room[1]), min(base[3], room[3])
        else:     # to the north, overlapping in x
            x0 = _snap(base[0] + rng.uniform(-0.6, 0.6))
            room = (x0, base[3], x0 + w, base[3] + d)
            lo, hi = max(base[0], room[0]), min(base[2], room[2])
        clash = any(min(room[2], r[2]) - max(room[0], r[0]) > 1e-6 and min(room[3], r[3]) - max(room[1], r[1]) > 1e-6
                    for r in rooms)
        if clash or hi - lo < 1.5:
            continue
        # Door centred on a lattice line of the shared edge, at least 0.45 m from its ends.
        centre = GRID_STEP * np.round(rng.uniform(lo + 0.6, hi - 0.6) / GRID_STEP)
        width = rng.uniform(0.9, 1.1)
        doors.append(Rect(base[2], centre, 0.15, width / 2) if east else Rect(centre, base[3], width / 2, 0.15))
        rooms.append(room)
    return rooms, doors


def _walls(rooms, doors) -> list[tuple[Rect, int]]:
    """Each room's four walls inside its boundary, cut where a door crosses them."""
    walls = []
    for index, (x0, y0, x1, y1) in enumerate(rooms):
        t = WALL_THICKNESS
        sides = [((x0, x1), y0 + t / 2, "x"), ((x0, x1), y1 - t / 2, "x"),
                 ((y0, y1), x0 + t / 2, "y"), ((y0, y1), x1 - t / 2, "y")]
        for (lo, hi), at, axis in sides:
            cuts = []
            for door in doors:
                if axis == "x" and abs(door.cy - at) < 0.2 and door.hx > door.hy:
                    cuts.append((door.cx - door.hx, door.cx + door.hx))
                if axis == "y" and abs(door.cx - at) < 0.2 and door.hy > door.hx:
                    cuts.append((door.cy - door.hy, door.cy + door.hy))
            start = lo
            for cut_lo, cut_hi in sorted(cuts) + [(hi, hi)]:
                if cut_lo - start > 1e-6:
                    mid, half = (start + cut_lo) / 2, (cut_lo - start) / 2
                    walls.append((Rect(mid, at, half, t / 2) if axis == "x" else Rect(at, mid, t / 2, half), index))
                start = max(start, cut_hi)
    return walls


# ====================================================================== furniture


# ====================================================================== grid
def _free(points: np.ndarray, rooms, obstacles: list[tuple[Rect, float]]) -> np.ndarray:
    """bool per point: inside the home and at least the robot radius (+ extra) from every obstacle. A room
    includes its boundary, so that a path through a door, which crosses the boundary shared by two rooms,
    is inside the home (an outer boundary is walled)."""
    points = np.asarray(points, np.float64)
    inside = np.zeros(len(points), bool)
    for x0, y0, x1, y1 in rooms:
        inside |= (points[:, 0] >= x0) & (points[:, 0] <= x1) & (points[:, 1] >= y0) & (points[:, 1] <= y1)
    for rect, extra in obstacles:
        inside &= rect.distance(points) >= ROBOT_RADIUS + extra
    return inside


def _grid(rng, rooms, doors, obstacles, wanted: int, fill: float = 1.0) -> np.ndarray:
    """Grid points: the free lattice around a start near a door, grown breadth-first to `wanted` points.
    fill < 1: each free neighbour joins with that chance (the others wait until the growth stalls), so the
    grid spreads over more of the home in thinner, branching paths."""
    xs = np.arange(min(r[0] for r in rooms), max(r[2] for r in rooms), GRID_STEP)
    ys = np.arange(min(r[1] for r in rooms), max(r[3] for r in rooms), GRID_STEP)
    lattice = GRID_STEP * np.round(np.stack(np.meshgrid(xs, ys, indexing="ij"), -1).reshape(-1, 2) / GRID_STEP)
    free = lattice[_free(lattice, rooms, obstacles)]
    if len(free) == 0:
        return free
    neighbours = _neighbour_table(free, rooms, obstacles)
    start_at = (np.array([doors[0].cx, doors[0].cy]) if doors
                else np.mean([[r[0], r[1]] for r in rooms] + [[r[2], r[3]] for r in rooms], 0))
    start_at = start_at + rng.normal(0, 0.3, 2)
    start = int(np.argmin(np.linalg.norm(free - start_at, axis=1)))
    order, seen, frontier, waiting = [], {start}, [start], []
    while frontier and len(order) < wanted:
        order.extend(frontier)
        nxt = []
        for i in frontier:
            for j in neighbours[i, ::2]:  # axial neighbours: the region grows in layers
                if j >= 0 and j not in seen:
                    seen.add(j)
                    (nxt if fill >= 1.0 or rng.random() < fill else waiting).append(int(j))
        if not nxt and waiting:
            nxt, waiting = waiting, []
        rng.shuffle(nxt)
        frontier = nxt
    return free[sorted(order[:wanted])]


def _neighbour_table(points, rooms, obstacles) -> np.ndarray:
    """int [P, 8]: grid point reached in each lattice direction over a free path, -1 where none."""
    key = {tuple(np.round(p / GRID_STEP).astype(int)): i for i, p in enumerate(points)}
    cells = np.round(points / GRID_STEP).astype(int)
    table = np.array([[key.get(tuple(c + offset), -1) for offset in _NEIGHBOURS] for c in cells]).reshape(-1, 8)
    # One vectorised free-space test of three samples on every candidate path.
    a = np.repeat(points, 8, axis=0)
    b = points[np.maximum(table, 0)].reshape(-1, 2)
    samples = (a[:, None] + np.linspace(0.25, 0.75, 3)[None, :, None] * (b - a)[:, None]).reshape(-1, 2)
    path_free = _free(samples, rooms, obstacles).reshape(-1, 3).all(1).reshape(-1, 8)
    return np.where(path_free & (table >= 0), table, -1)


def captured_edges(neighbours: np.ndarray, keep: float, rng: np.random.Generator) -> np.ndarray:
    """The neighbour table with each edge (a free path between two grid points, both its directions) kept
    with chance `keep`, and those of a random spanning tree of each connected part always: thinning never
    cuts a scan in two. keep = 1 returns the table as it is, drawing nothing."""
    if keep >= 1.0:
        return neighbours
    start, direction = np.nonzero(neighbours >= 0)
    one_way = start < neighbours[start, direction]
    start, direction = start[one_way], direction[one_way]
    end = neighbours[start, direction]
    weight = rng.random(start.size)
    kept = weight < keep
    parent = np.arange(len(neighbours))

    def root(a: int) -> int:
        while parent[a] != a:
            parent[a] = parent[parent[a]]
            a = parent[a]
        return a

    for e in np.argsort(weight):        # Kruskal: the random weights' minimum spanning forest
        a, b = root(start[e]), root(end[e])
        if a != b:
            parent[a] = b
            kept[e] = True
    out = np.full_like(neighbours, -1)
    out[start[kept], direction[kept]] = end[kept]
    out[end[kept], (direction[kept] + 4) % 8] = start[kept]
    return out


def grid_moves(points: np.ndarray, rooms, obstacles, edge_keep: float = 1.0,
               rng: np.random.Generator | None = None) -> np.ndarray:
    """int32 [P * 12, 6]: view reached by each move (see the module docstring), -1 impossible; with
    edge_keep < 1 the translations of captured_edges (rng: its draws)."""
    neighbours = captured_edges(_neighbour_table(points, rooms, obstacles), edge_keep, rng)
    moves = np.full((len(points) * NUM_HEADINGS, 6), -1, np.int32)
    for i in range(len(points)):
        for k in range(NUM_HEADINGS):
            v = i * NUM_HEADINGS + k
            moves[v, 0] = i * NUM_HEADINGS + (k - 1) % NUM_HEADINGS   # rotate_cw
            moves[v, 1] = i * NUM_HEADINGS + (k + 1) % NUM_HEADINGS   # rotate_ccw
            for move, offset in _MOVE_OFFSET_DEG.items():
                direction = int(np.round(((k * 360 / NUM_HEADINGS + offset) % 360) / 45)) % 8
                j = neighbours[i, direction]
                if j >= 0:
                    moves[v, move] = j * NUM_HEADINGS + k
    return moves


# ====================================================================== objects
def _floor_surfaces(rooms) -> list[Surface]:
    """Open floor of each room (objects there block grid points, as a real object would)."""
    m = WALL_THICKNESS + 0.08
    return [Surface(Rect((x0 + x1) / 2, (y0 + y1) / 2, (x1 - x0) / 2 - m, (y1 - y0) / 2 - m), 0.0, "floor")
            for x0, y0, x1, y1 in rooms]


def _place(rng, shape: catalog.Shape, surfaces: list[Surface], taken: list[tuple[float, float, float, float]],
           blocked: list[Rect], near: np.ndarray | None, instance_id: int,
           kinds: tuple[str, ...] | None = None) -> Placement | None:
    """A pose on a random suitable surface, clear of other objects (and of furniture for floor spots)."""
    radius, height = catalog.footprint_radius(shape), catalog.height_of(shape)
    candidates = [s for s in surfaces if s.max_height >= height and (kinds is None or s.kind in kinds)
                  and s.rect.hx > radius and s.rect.hy > radius]
    for _ in range(40):
        if not candidates:
            return None
        surface = _pick_surface(rng, candidates)
        local = rng.uniform(-1, 1, 2) * (surface.rect.hx - radius, surface.rect.hy - radius)
        x, y = surface.rect.to_world(local)
        if any(np.hypot(x - ox, y - oy) < radius + orad + 0.02 and abs(surface.z - oz) < 0.05
               for ox, oy, oz, orad in taken):
            continue
        if surface.kind == "floor" and any(r.distance(np.array([[x, y]]))[0] < radius + 0.02 for r in blocked):
            continue
        if near is not None:
            distance = np.linalg.norm(near - (x, y), axis=1)
            if distance.min() > MAX_VIEW_DISTANCE or distance.min() < 0.3:
                continue
        taken.append((x, y, surface.z, radius))
        return Placement(instance_id, shape, float(x), float(y), float(surface.z),
                         float(rng.uniform(-np.pi, np.pi)), surface.kind)
    return None


# How often objects stand on the floor, on furniture tops and on shelves (real homes: all three).
_SURFACE_GROUPS = {"floor": 0.3, "under_table": 0.3, "table": 0.45, "cabinet": 0.45, "stand": 0.45,
                   "sofa": 0.45, "shelf": 0.25}


def _pick_surface(rng, candidates: list[Surface]) -> Surface:
    """A group (floor, tops, shelves) by _SURFACE_GROUPS weight, then a surface of it at random."""
    groups: dict[float, list[Surface]] = {}
    for surface in candidates:
        groups.setdefault(_SURFACE_GROUPS[surface.kind], []).append(surface)
    weights = np.array(list(groups))
    group = list(groups.values())[rng.choice(len(groups), p=weights / weights.sum())]
    return group[int(rng.integers(len(group)))]


def _choose_instances(rng, count: int, usage: np.ndarray, exclude=()) -> list[int]:
    """Instance ids, least used first (random among equals), so every instance appears in several scans."""
    ids = [i for i in range(1, 34) if i not in exclude]
    priority = usage[ids] + rng.uniform(0, 0.9, len(ids))
    chosen = [ids[j] for j in np.argsort(priority)[:count]]
    usage[chosen] += 1
    return chosen


def clutter_shape(rng, kind: str) -> catalog.Shape:
    if kind == "book":
        w, t, h = rng.uniform(0.14, 0.22), rng.uniform(0.03, 0.06), rng.uniform(0.18, 0.26)
        return catalog.Shape("box", (w, t, h), texture=str(rng.choice(catalog.BOOK_TEXTURES)),
                             rgba=tint(rng, rng.uniform(0.5, 1.0)))
    color = tuple(float(v) for v in rng.uniform(0.15, 1.0, 3)) + (1.0,)
    return catalog.Shape("mesh", float(rng.uniform(0.08, 0.2)), source=str(rng.choice(catalog.CLUTTER_MESHES)),
                         rgba=color)


# ====================================================================== homes and scans
def _make_home(seed: int, name: str, wanted_points: int,
               scale: HomeScale) -> tuple[Home, list, np.ndarray, np.random.Generator]:
    """Rooms and furniture of a home, retried until its grid has the wanted points (else the largest of 50
    tries, if it has at least min_points + 4: room for points lost to objects on the floor)."""
    office = name.startswith("Office")
    rng = rng_for(seed, name)
    best = None
    for _ in range(50):
        rooms, doors = _make_rooms(rng, office, scale)
        walls = _walls(rooms, doors)
        furniture = place_furniture(rng, rooms, doors, office)
        obstacles = [(rect, 0.0) for rect, _ in walls] + [(piece.footprint, 0.0) for piece in furniture]
        points = _grid(rng, rooms, doors, obstacles, wanted_points, scale.grid_fill)
        if best is None or len(points) > len(best[-1]):
            best = (rooms, doors, walls, furniture, obstacles, points)
        if len(points) >= wanted_points:
            break
    rooms, doors, walls, furniture, obstacles, points = best
    if len(points) < min(wanted_points, scale.min_points + 4):
        raise RuntimeError(f"{name}: no layout with {scale.min_points + 4} grid points in 50 tries")
    looks = []
    for _ in rooms:
        brightness = rng.uniform(0.7, 1.05)
        looks.append((str(rng.choice(catalog.FLOOR_TEXTURES)), tint(rng, brightness * rng.uniform(0.7, 1.0)),
                      str(rng.choice(catalog.WALL_TEXTURES)), tint(rng, brightness)))
    rooms = tuple(Room(*r, *look) for r, look in zip(rooms, looks))
    surfaces = [s for piece in furniture for s in surfaces_of(piece)] + _floor_surfaces(rooms_xy(rooms))
    return Home(name, rooms, tuple(walls), tuple(doors), tuple(furniture), tuple(surfaces)), obstacles, points, rng


def rooms_xy(rooms) -> list[tuple[float, float, float, float]]:
    return [(r.x0, r.y0, r.x1, r.y1) for r in rooms]


def random_light(rng) -> Light:
    elevation, azimuth = rng.uniform(0.5, 1.3), rng.uniform(-np.pi, np.pi)
    warmth = rng.uniform(-1, 1)
    color = (1.0, 1.0 - 0.06 * abs(warmth), 1.0 - 0.15 * warmth) if warmth > 0 else (0.92, 0.96, 1.0)
    return Light(direction=(float(np.cos(azimuth) * np.cos(elevation)), float(np.sin(azimuth) * np.cos(elevation)),
                            float(np.sin(elevation))),
                 color=tuple(float(c) for c in color), ambient=float(rng.uniform(0.45, 0.65)),
                 diffuse=float(rng.uniform(0.35, 0.6)), specular=float(rng.uniform(0.05, 0.25)),
                 exposure=float(rng.uniform(0.85, 1.1)))


def _finish_scan(name, home, obstacles, points, targets, clutter, light, seed: int, edge_keep: float) -> ScanLayout:
    """Objects on the floor block the grid points next to them; moves follow (their thinning draws from a
    generator of their own, so edge_keep changes nothing else of the scan)."""
    floor_objects = [(Rect(p.x, p.y, 0.0, 0.0), catalog.footprint_radius(p.shape))
                     for p in (*targets, *clutter) if p.surface == "floor"]
    all_obstacles = obstacles + floor_objects
    rooms = rooms_xy(home.rooms)
    points = points[_free(points, rooms, all_obstacles)]
    points = _largest_component(points, rooms, all_obstacles)
    moves = grid_moves(points, rooms, all_obstacles, edge_keep, rng_for(seed, name, "edges"))
    return ScanLayout(name, home, tuple(targets), tuple(clutter), light, points, moves)


def _largest_component(points, rooms, obstacles) -> np.ndarray:
    """The grid points reachable from each other by translations (a scan is one connected capture)."""
    neighbours = _neighbour_table(points, rooms, obstacles)
    label = -np.ones(len(points), int)
    for s in range(len(points)):
        if label[s] >= 0:
            continue
        label[s], stack = s, [s]
        while stack:
            for j in neighbours[stack.pop()]:
                if j >= 0 and label[j] < 0:
                    label[j] = s
                    stack.append(j)
    biggest = np.bincount(label).argmax()
    return points[label == biggest]


def _wanted_points(rng, scale: HomeScale, max_points: int) -> int:
    """A home's grid size, drawn in [min_points + 4, max_points] (the extra 4 for points lost to objects on
    the floor); a max_points of min_points + 4 or less fixes it (small test renders)."""
    low = scale.min_points + 4
    if max_points <= low:
        return max_points
    if scale.points_power == 1.0:
        return int(rng.integers(low, max_points + 1))
    return low + int(round((max_points - low) * rng.random() ** scale.points_power))


def dataset_layout(seed: int = 0, max_points: int | None = None, homes: str = DEFAULT_HOMES,
                   edge_keep: float | dict[str, float] | None = None) -> dict[str, ScanLayout]:
    """Every scan of SCANS, decided together (instance usage is balanced over the whole dataset).

    homes: a HOME_SCALES name. max_points caps the grid points of a scan (default: the scale's maximum);
    fewer than its min_points only for tests. edge_keep replaces the scale's, for every home or per home
    (HomeScale.edge_keeps; the moves only: what `aodjax calibrate --choose-edge-keep` tries)."""
    if homes not in HOME_SCALES:
        raise ValueError(f"homes = {homes!r}: one of {', '.join(HOME_SCALES)}")
    scale = HOME_SCALES[homes]
    edge_keeps = scale.edge_keeps(edge_keep)
    max_points = scale.max_points if max_points is None else max_points
    usage = np.zeros(34, np.int64)
    layouts: dict[str, ScanLayout] = {}
    for home_name in HOMES:
        wanted = _wanted_points(rng_for(seed, home_name, "points"), scale, max_points)
        home, obstacles, points, rng = _make_home(seed, home_name, wanted, scale)
        surfaces = list(home.surfaces)
        blocked = [piece.footprint for piece in home.furniture] + [rect for rect, _ in home.walls]
        # First scan: targets spread over floor, furniture tops and shelves; clutter around them.
        taken: list = []
        count = int(rng.integers(scale.min_targets + 1, scale.max_targets))
        targets = []
        for instance_id in _choose_instances(rng, count, usage):
            shape = catalog.INSTANCES[instance_id - 1].shape
            placement = _place(rng, shape, surfaces, taken, blocked, points, instance_id)
            if placement is not None:
                targets.append(placement)
        clutter = []
        for _ in range(int(rng.integers(*scale.clutter))):
            kind = "book" if rng.random() < 0.35 else "blob"
            kinds = ("shelf", "cabinet", "table") if kind == "book" else None
            placement = _place(rng, clutter_shape(rng, kind), surfaces, taken, blocked, points, 0, kinds)
            if placement is not None:
                clutter.append(placement)
        first = f"{home_name}_1"
        layouts[first] = _finish_scan(first, home, obstacles, points, targets, clutter, random_light(rng), seed,
                                      edge_keeps[home_name])
        second = f"{home_name}_2"
        if second in SCANS:
            targets2, clutter2 = _second_scan(rng, targets, clutter, surfaces, blocked, points, usage, scale)
            layouts[second] = _finish_scan(second, home, obstacles, points, targets2, clutter2, random_light(rng),
                                           seed, edge_keeps[home_name])
    return {scan: layouts[scan] for scan in SCANS}


def _second_scan(rng, targets, clutter, surfaces, blocked, points, usage, scale: HomeScale):
    """Same rooms: some instances removed, some moved, some added; a little clutter moved."""
    order = list(rng.permutation(len(targets)))
    removed = set(order[:int(rng.integers(1, 4))])
    moved = set(order[len(removed):len(removed) + int(rng.integers(2, 5))])
    kept = [t for i, t in enumerate(targets) if i not in removed and i not in moved]
    taken = [(p.x, p.y, p.z, catalog.footprint_radius(p.shape)) for p in (*kept, *clutter)]
    new_targets = list(kept)
    for i in sorted(moved):
        placement = _place(rng, targets[i].shape, surfaces, taken, blocked, points, targets[i].instance_id)
        if placement is not None:
            new_targets.append(placement)
    present = {t.instance_id for t in targets}
    wanted_new = int(np.clip(int(rng.integers(1, 4)), scale.min_targets - len(new_targets),
                             scale.max_targets - len(new_targets)))
    for instance_id in _choose_instances(rng, wanted_new, usage, exclude=present):
        placement = _place(rng, catalog.INSTANCES[instance_id - 1].shape, surfaces, taken, blocked, points, instance_id)
        if placement is not None:
            new_targets.append(placement)
    new_clutter = list(clutter)
    for i in rng.permutation(len(clutter))[:2]:
        placement = _place(rng, clutter[i].shape, surfaces, taken, blocked, points, 0)
        if placement is not None:
            new_clutter[i] = placement
    return sorted(new_targets, key=lambda p: p.instance_id), new_clutter
