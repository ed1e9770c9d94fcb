"""`wbm.residual.replay_check.divergence`: the object gap between two tracks, hand-computed."""

from __future__ import annotations

import numpy as np

from wbm.residual.replay_check import Track, divergence


def _track(part_x: np.ndarray, finite: np.ndarray | None = None, contacts: float = 0.0) -> Track:
    n = len(part_x)
    part = np.zeros((n, 2, 3))
    part[:, 0, 0] = part_x  # part 0 moves along x; part 1 stays put
    return Track(
        actions=np.zeros((n - 1, 4), np.float32),
        part_pos=part,
        wrist_pos=np.zeros((n, 2, 3)),
        contacts=np.full(n, contacts),
        finite=np.ones(n, bool) if finite is None else finite,
        max_qvel=np.zeros(n),
    )


def test_divergence_is_the_largest_part_gap_in_cm():
    a = _track(np.zeros(5), contacts=2.0)
    b = _track(np.array([0.0, 0.002, 0.015, 0.03, 0.005]), contacts=1.0)
    d = divergence(a, b)
    np.testing.assert_allclose(d["gap_cm"], [0.0, 0.2, 1.5, 3.0, 0.5])
    assert d["max_cm"] == 3.0 and abs(d["mean_cm"] - 1.04) < 1e-12
    assert d["first_1cm"] == 2  # the first frame whose gap passes 1 cm
    np.testing.assert_array_equal(d["contacts_a"], 2.0)
    np.testing.assert_array_equal(d["contacts_b"], 1.0)
    assert divergence(a, _track(np.full(5, 0.009)))["first_1cm"] is None


def test_frames_where_either_track_failed_the_guard_are_counted_not_averaged():
    finite = np.array([True, True, True, False, False])
    a = _track(np.zeros(5), finite=finite)
    b = _track(np.array([0.0, 0.01, 0.02, 1e6, np.nan]))
    d = divergence(a, b)
    assert np.isnan(d["gap_cm"][3:]).all() and d["max_cm"] == 2.0 and d["mean_cm"] == 1.0
    assert d["invalid_a"] == 2 and d["invalid_b"] == 0
    assert d["first_1cm"] == 2  # gap 2 cm at frame 2 (frame 1 is exactly 1 cm: not past it)
