"""aodjax calibrate: the floors per scan against a plain-Python count on a chain, the scan card, the checks."""

import numpy as np
import pytest

from aodjax.actions import FORWARD
from aodjax.graph import ViewGraph
from aodjax.sweep import run_keys
from experiments import calibrate
from experiments.history.settings import TABLE1_MOVES


def chain(num_views: int, good_view: int) -> tuple[ViewGraph, np.ndarray]:
    """Views 0 -> 1 -> ... by forward only (every other move impossible, so the test's replacement of an
    impossible move makes Random walk forward too); instance 1 labelled everywhere, scoring 0.9 at good_view."""
    next_view = np.full((num_views, 6), -1, np.int32)
    next_view[:-1, FORWARD] = np.arange(1, num_views)
    visible = np.zeros((num_views, 2), bool)
    visible[:, 1] = True
    boxes = np.zeros((num_views, 2, 4), np.float32)
    boxes[..., :2], boxes[..., 2:] = 100.0, 300.0
    graph = ViewGraph(next=next_view, boxes=boxes, visible=visible, difficulty=np.where(visible, 1, 0).astype(np.int8),
                      image_size=(384, 216), scan_of_view=np.zeros(num_views, np.int32), scan_names=("Home_001_1",),
                      image_names=tuple(f"{i:015d}.jpg" for i in range(num_views)), instance_names=("background", "a"),
                      position=np.zeros((num_views, 3), np.float32), direction=np.zeros((num_views, 3), np.float32),
                      cluster=np.arange(num_views, dtype=np.int32))
    scores = np.where(visible, 0.1, 0.0).astype(np.float32)
    scores[good_view, 1] = 0.9
    return graph, scores


@pytest.mark.parametrize("method", calibrate.FLOORS)
def test_floor_success_counts_the_tasks_within_sixteen_moves(method):
    graph, scores = chain(24, good_view=20)
    starts = [v for v in range(24) if v != 20]
    expected = np.mean([0 <= 20 - v <= TABLE1_MOVES for v in starts])   # views past the good one never reach it
    sr = calibrate.floor_success(graph, scores, "Home_001_1", method, run_keys(0, [0, 1]))
    np.testing.assert_allclose(sr, [expected, expected])


def test_scan_card_counts_views_instances_and_moves():
    graph, scores = chain(24, good_view=20)
    card = calibrate.scan_card(graph, scores, "Home_001_1")
    assert (card["views"], card["instances"], card["tasks"], card["grid_points"]) == (24, 1, 23, 24)
    assert card["share_of_views_showing_target"]["median"] == 1.0
    moves = [20 - v for v in range(20)]                                # views after 20 cannot reach it
    assert card["moves_to_good_view"]["median"] == np.median(moves)


def test_checks_use_the_published_value_and_the_tolerance_of_a_scan_or_the_average():
    inside = calibrate.check("Random", "Home_001_1", [0.242 + 0.11, 0.242 + 0.13])
    assert inside["within"] and inside["published"] == 0.242 and inside["tolerance"] == calibrate.SCAN_TOLERANCE
    assert not calibrate.check("Random", "average", [0.298 + 0.06])["within"]
    assert calibrate.check("Forward", "average", [0.203 - 0.04])["within"]
