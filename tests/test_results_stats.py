"""The paired difference of two methods over the same seeds, against a hand computation."""

import math

import pytest
from scipy import stats

from aodjax.results import paired_difference


def test_paired_difference_matches_a_hand_computation():
    tam = [0.5, 0.4, 0.6, 0.3]
    dqn = [0.4, 0.4, 0.3, 0.2]
    # differences 0.1, 0.0, 0.3, 0.1: mean 0.125; squared deviations sum to 0.0475, s = sqrt(0.0475 / 3);
    # half-width = t(0.975, 3 dof) * s / sqrt(4), t = 3.182446305284263 (tables)
    s = math.sqrt(0.0475 / 3)
    mean, half, n = paired_difference(tam, dqn)
    assert n == 4
    assert mean == pytest.approx(0.125)
    assert half == pytest.approx(3.182446305284263 * s / 2)
    assert half == pytest.approx(0.2002245, abs=1e-6)
    low, high = stats.ttest_rel(tam, dqn).confidence_interval(0.95)  # scipy's paired t interval agrees
    assert (mean - half, mean + half) == pytest.approx((low, high))


def test_paired_difference_drops_a_seed_missing_on_either_side_and_checks_lengths():
    mean, half, n = paired_difference([1.0, float("nan"), 3.0], [0.0, 5.0, 1.0])
    assert (mean, n) == (1.5, 2)  # differences 1 and 2; the NaN seed's pair is dropped
    assert half == pytest.approx(stats.t.ppf(0.975, 1) * math.sqrt(0.5) / math.sqrt(2))
    with pytest.raises(ValueError, match="3 values against 2"):
        paired_difference([1.0, 2.0, 3.0], [1.0, 2.0])
