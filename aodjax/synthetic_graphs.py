"""AVD-like view graphs built in a few lines of NumPy, for probes, tests and benchmarks: a grid of camera
positions with 12 (or any number of) headings and instances projected into boxes by a pinhole camera.
No images: the graph's tables only (aodjax.graph.ViewGraph)."""

from __future__ import annotations

import math

import numpy as np

from aodjax.actions import BACKWARD, FORWARD, LEFT, RIGHT, ROTATE_CCW, ROTATE_CW
from aodjax.graph import ViewGraph


def random_graph(seed: int = 0, num_positions: int = 250, headings: int = 12, num_instances: int = 34,
                 image_size: tuple[int, int] = (1920, 1080), spacing_mm: float = 300.0) -> ViewGraph:
    """An AVD-like view graph: camera positions on a grid (a random subset of the cells), `headings`
    views per position (rotations step between them), translations to the neighbouring cell in the
    rounded direction of the move (impossible where that cell is absent), and instances 1..K-1 at random
    places projected by a pinhole camera (60 degree field of view) into boxes, each dropped as occluded
    with probability 0.1. N = num_positions * headings views."""
    rng = np.random.default_rng(seed)
    side = math.ceil(math.sqrt(num_positions / 0.8))
    cells = rng.choice(side * side, num_positions, replace=False)
    cell_xy = np.stack([cells // side, cells % side], -1)
    grid = np.full((side, side), -1)
    grid[cell_xy[:, 0], cell_xy[:, 1]] = np.arange(num_positions)
    position_of_view = np.repeat(np.arange(num_positions), headings)
    heading_of_view = np.tile(np.arange(headings), num_positions)
    angle = 2 * np.pi * heading_of_view / headings
    num_views = num_positions * headings

    next_view = np.full((num_views, 6), -1, np.int32)
    base = position_of_view * headings
    next_view[:, ROTATE_CW] = base + (heading_of_view - 1) % headings
    next_view[:, ROTATE_CCW] = base + (heading_of_view + 1) % headings
    for move, offset in ((FORWARD, 0.0), (BACKWARD, np.pi), (LEFT, np.pi / 2), (RIGHT, -np.pi / 2)):
        step_xy = np.rint(np.stack([np.cos(angle + offset), np.sin(angle + offset)], -1)).astype(int)
        target_xy = cell_xy[position_of_view] + step_xy
        inside = ((target_xy >= 0) & (target_xy < side)).all(-1) & (np.abs(step_xy).sum(-1) > 0)
        neighbour = np.where(inside, grid[np.clip(target_xy[:, 0], 0, side - 1), np.clip(target_xy[:, 1], 0, side - 1)], -1)
        next_view[:, move] = np.where(neighbour >= 0, neighbour * headings + heading_of_view, -1)

    camera = cell_xy[position_of_view] * spacing_mm                               # [N, 2] mm
    forward_dir = np.stack([np.cos(angle), np.sin(angle)], -1)
    left_dir = np.stack([-np.sin(angle), np.cos(angle)], -1)
    objects = rng.uniform(0, side * spacing_mm, (num_instances, 2))
    height = rng.uniform(-300, 300, num_instances)
    size = rng.uniform(80, 300, num_instances)
    width, image_height = image_size
    half_fov = np.radians(30)
    focal = width / 2 / np.tan(half_fov)
    relative = objects[None] - camera[:, None]                                    # [N, K, 2]
    depth = (relative * forward_dir[:, None]).sum(-1)
    lateral = (relative * left_dir[:, None]).sum(-1)
    safe_depth = np.maximum(depth, 1.0)
    cx = width / 2 - focal * lateral / safe_depth
    cy = image_height / 2 - focal * height / safe_depth
    half = focal * size / safe_depth / 2
    boxes = np.stack([np.clip(cx - half, 0, width), np.clip(cy - half, 0, image_height),
                      np.clip(cx + half, 0, width), np.clip(cy + half, 0, image_height)], -1)
    box_w, box_h = boxes[..., 2] - boxes[..., 0], boxes[..., 3] - boxes[..., 1]
    visible = ((depth > 150) & (depth < 4000) & (np.abs(np.arctan2(lateral, depth)) < half_fov)
               & (box_w >= 2) & (box_h >= 2) & (rng.random(depth.shape) > 0.1))
    visible[:, 0] = False                                                         # background
    area = box_w * box_h
    difficulty = np.select([area >= 300 * 300, area >= 200 * 200, area >= 100 * 100, area >= 50 * 30], [1, 2, 3, 4], 5)
    boxes = np.where(visible[..., None], np.rint(boxes), 0).astype(np.float32)
    graph = ViewGraph(
        next=next_view, boxes=boxes, visible=visible, difficulty=np.where(visible, difficulty, 0).astype(np.int8),
        image_size=image_size, scan_of_view=np.zeros(num_views, np.int32), scan_names=("Synthetic_001_1",),
        image_names=tuple(f"00011{v + 1:06d}0101.jpg" for v in range(num_views)),
        instance_names=("background",) + tuple(f"instance_{k:02d}" for k in range(1, num_instances)),
        position=np.concatenate([camera, np.zeros((num_views, 1))], -1).astype(np.float32),
        direction=np.concatenate([forward_dir, np.zeros((num_views, 1))], -1).astype(np.float32),
        cluster=position_of_view.astype(np.int32))
    graph.validate("random_graph")
    return graph


def scans_graph(num_views: int, positions_per_scan: int = 150, headings: int = 12) -> ViewGraph:
    """About num_views views as disconnected scans of positions_per_scan grid points each (random_graph with
    seed = scan index), the shape more data takes: more homes, each of a real AVD scan's size (58-201 grid
    points)."""
    scans = max(1, round(num_views / (positions_per_scan * headings)))
    parts = [random_graph(seed=i, num_positions=positions_per_scan, headings=headings) for i in range(scans)]
    offsets = np.cumsum([0] + [g.num_views for g in parts[:-1]])
    graph = ViewGraph(
        next=np.concatenate([np.where(g.next >= 0, g.next + o, -1) for g, o in zip(parts, offsets)]).astype(np.int32),
        boxes=np.concatenate([g.boxes for g in parts]), visible=np.concatenate([g.visible for g in parts]),
        difficulty=np.concatenate([g.difficulty for g in parts]), image_size=parts[0].image_size,
        scan_of_view=np.concatenate([np.full(g.num_views, i, np.int32) for i, g in enumerate(parts)]),
        scan_names=tuple(f"Synthetic_{i + 1:03d}_1" for i in range(scans)),
        image_names=tuple(f"{i + 1:04d}1{v + 1:06d}0101.jpg" for i, g in enumerate(parts) for v in range(g.num_views)),
        instance_names=parts[0].instance_names, position=np.concatenate([g.position for g in parts]),
        direction=np.concatenate([g.direction for g in parts]),
        cluster=np.concatenate([g.cluster + o // headings for g, o in zip(parts, offsets)]).astype(np.int32))
    graph.validate("scans_graph")
    return graph
