"""Value controls: the values each control sends for a panorama, and their labels."""

from __future__ import annotations

import numpy as np
import pytest

from client import ValueResult
from client.vocabulary import CATEGORIES
from sim_runner.value_controls import (
    VALUE_CONTROLS,
    WRONG_CATEGORY,
    control_label,
    control_values,
    parse_label,
)


def _result() -> ValueResult:
    values = np.arange(12 * 5, dtype=np.float64).reshape(12, 5) / 100.0
    return ValueResult(classes=CATEGORIES, values=values, q_values=values[:, :, None])


def test_the_wrong_category_is_a_derangement_of_the_classes() -> None:
    assert sorted(WRONG_CATEGORY.values()) == sorted(CATEGORIES)
    assert all(WRONG_CATEGORY[c] != c for c in CATEGORIES)
    assert WRONG_CATEGORY["bed"] == "chair" and WRONG_CATEGORY["toilet"] == "bed"


def test_the_wrong_category_is_the_next_of_the_models_own_classes() -> None:
    """A six-class HM3D model's plant is scored with its toilet head, its sofa with its chair."""
    hm3d = ("chair", "bed", "plant", "toilet", "tv_monitor", "sofa")
    values = np.arange(12 * 6, dtype=np.float64).reshape(12, 6) / 100.0
    r = ValueResult(classes=hm3d, values=values, q_values=values[:, :, None])
    rng = np.random.default_rng(0)
    assert np.array_equal(control_values("wrong-category", r, "plant", rng), values[:, 3])
    assert np.array_equal(control_values("wrong-category", r, "sofa", rng), values[:, 0])


def test_each_control_sends_what_it_says() -> None:
    r, rng = _result(), np.random.default_rng(0)
    bed = r.values[:, 0]
    assert np.array_equal(control_values("right-head", r, "bed", rng), bed)
    assert np.array_equal(control_values("untrained", r, "bed", rng), bed)
    assert np.array_equal(control_values("wrong-category", r, "bed", rng), r.values[:, 1])
    assert np.array_equal(control_values("wrong-category", r, "toilet", rng), bed)
    assert np.allclose(control_values("mean-head", r, "couch", rng), r.values.mean(axis=1))
    shuffled = control_values("shuffled", r, "bed", rng)
    assert np.array_equal(np.sort(shuffled), bed) and not np.array_equal(shuffled, bed)
    with pytest.raises(ValueError, match="unknown value control"):
        control_values("sideways", r, "bed", rng)


def test_labels_round_trip() -> None:
    for control in VALUE_CONTROLS:
        assert parse_label(control_label(control)) == control
    assert parse_label("vlv") is None and parse_label("detection_seeker") is None
    with pytest.raises(ValueError, match="unknown value control 'sideways'"):
        parse_label("vlv+sideways")
