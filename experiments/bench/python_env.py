"""The plain-Python references of bench/env.py: the AOD environment walked over the annotations dict (as
the dataset ships it), and GMES, one (start view, target) at a time."""

from __future__ import annotations

import math
import random

import numpy as np

from aodjax.actions import BACKWARD, INVERSE
from aodjax.graph import ViewGraph

MAX_STEPS = 100                  # an episode's truncation, as the JAX env's of bench/env.py


ANNOTATION_KEYS = ("rotate_cw", "rotate_ccw", "left", "right", "forward", "backward")  # annotations.json names


def annotations_dict(graph: ViewGraph) -> dict[str, dict]:
    """The graph as AVD's annotations.json: {image: {move: image or "", "bounding_boxes": [[x0,y0,x1,y1,id,diff]]}}."""
    names = graph.image_names
    out = {}
    for v, name in enumerate(names):
        entry = {key: (names[graph.next[v, a]] if graph.next[v, a] >= 0 else "") for a, key in enumerate(ANNOTATION_KEYS)}
        entry["bounding_boxes"] = [[*map(float, graph.boxes[v, k]), k, int(graph.difficulty[v, k])]
                                   for k in np.flatnonzero(graph.visible[v])]
        out[name] = entry
    return out


def _find_box(entry: dict, target: int):
    for box in entry["bounding_boxes"]:
        if box[4] == target:
            return box
    return None


def _python_scores(annotations: dict, name: str, target: int, width: int, height: int) -> list[float]:
    """Eq. 10 for the six moves from one view (same guards as aodjax.views)."""
    box = _find_box(annotations[name], target)
    scores = [-math.inf] * 6
    if box is None:
        return scores
    area = (box[2] - box[0]) * (box[3] - box[1])
    dist = math.hypot((box[0] + box[2]) / 2 - width / 2, (box[1] + box[3]) / 2 - height / 2)
    for a, key in enumerate(ANNOTATION_KEYS):
        after_name = annotations[name][key]
        after = _find_box(annotations[after_name], target) if after_name else None
        if after is None:
            continue
        area_after = (after[2] - after[0]) * (after[3] - after[1])
        dist_after = math.hypot((after[0] + after[2]) / 2 - width / 2, (after[1] + after[3]) / 2 - height / 2)
        scores[a] = (area_after - area) / max(area, 1.0) + (dist - dist_after) / max(dist, 1.0)
    return scores


def python_gmes(annotations: dict, name: str, target: int, width: int, height: int, max_moves: int = 100):
    """Algorithm 2 (docs/decisions.md D3.2) from one start; returns the end image name or None."""
    visited = {name}
    last = None
    for moves in range(max_moves + 1):
        scores = _python_scores(annotations, name, target, width, height)
        if last is not None:
            scores[INVERSE[last]] = -math.inf
        best = max(range(6), key=lambda a: (scores[a], -a))
        if scores[best] == -math.inf or best == BACKWARD:
            return name
        if moves == max_moves:
            return None
        name = annotations[name][ANNOTATION_KEYS[best]]
        if name in visited:
            return None
        visited.add(name)
        last = best


def python_walk(annotations: dict, tasks: list, a_max: dict, end_of: dict, num_steps: int,
                width: int, height: int, seed: int = 0) -> tuple[float, int]:
    """Random moves over the annotations dict, one env step each: the move, the TAM reward (Eq. 8 with a
    precomputed a_max, end state +1 and done), the observation of the new view (normalised box of the
    target, move mask) and a new task at the end of an episode. Returns (total reward, visible steps)."""
    rng = random.Random(seed)
    total, visible_steps = 0.0, 0
    name, target = rng.choice(tasks)
    end, steps = end_of[(name, target)], 0
    for _ in range(num_steps):
        a = rng.randrange(6)
        after = annotations[name][ANNOTATION_KEYS[a]]
        done = False
        if not after:
            reward = -1.0
        elif after == end:
            reward, done = 1.0, True
        else:
            reward = 1.0 if a == a_max.get((name, target), -1) else -1.0
        name = after or name
        box = _find_box(annotations[name], target)
        observation = ((box[0] + box[2]) / 2 / width, (box[1] + box[3]) / 2 / height,
                       (box[2] - box[0]) / width, (box[3] - box[1]) / height) if box else (0.0, 0.0, 0.0, 0.0)
        mask = [bool(annotations[name][key]) for key in ANNOTATION_KEYS]
        total += reward
        visible_steps += observation[2] > 0 and any(mask)
        steps += 1
        if done or steps >= MAX_STEPS:
            name, target = rng.choice(tasks)
            end, steps = end_of[(name, target)], 0
    return total, visible_steps
