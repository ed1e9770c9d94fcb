"""Probe targets (`wbm.motion.probes`): deterministic, in the robot frame, starting at the standing wrists."""

import numpy as np
import pytest

from wbm.errors import UsageError
from wbm.motion.kinematics import stand_target_poses
from wbm.motion.probes import PROBE_NAMES, PROBES, probe_targets


@pytest.mark.parametrize("name", PROBE_NAMES)
def test_a_probe_is_deterministic_and_starts_still_at_the_standing_wrists(name):
    pos, quat = probe_targets(name)
    pos2, quat2 = probe_targets(name)
    np.testing.assert_array_equal(pos, pos2)
    np.testing.assert_array_equal(quat, quat2)
    spec = PROBES[name]
    assert pos.shape == (round(30 * (spec.move_s + spec.hold_s)) + 1, 2, 3) and quat.shape == pos.shape[:2] + (4,)
    stand_pos, stand_quat = stand_target_poses()
    np.testing.assert_allclose(pos[0], stand_pos, atol=1e-9)
    np.testing.assert_allclose(np.abs(np.sum(quat[0] * stand_quat, -1)), 1.0, atol=1e-9)
    assert np.abs(pos[1] - pos[0]).max() < 1e-3  # minimum jerk: at rest at the start (0.3 mm on frame 1)
    np.testing.assert_allclose(np.linalg.norm(quat, axis=-1), 1.0, atol=1e-9)


def test_the_probes_are_where_their_names_say_in_the_robot_frame():
    """Robot frame: pelvis above the origin facing +x, floor z = 0, left = +y."""
    tpose, _ = probe_targets("tpose")
    end = tpose[-1]
    assert end[0, 1] > 0.45 and end[1, 1] < -0.45  # spread to the sides
    np.testing.assert_allclose(end[0] * [1, -1, 1], end[1], atol=1e-4)  # mirror-symmetric (the URDF to 1e-5 m)
    assert 0.95 < end[0, 2] < 1.10 and abs(end[0, 0]) < 0.05  # at shoulder height, beside the shoulders
    np.testing.assert_allclose(tpose[45:], np.broadcast_to(end, tpose[45:].shape), atol=1e-12)  # then held
    over, _ = probe_targets("overhead")
    assert over[-1, :, 2].min() > 1.35  # above the head (the G1 is ~1.32 m tall)
    side, _ = probe_targets("side_reach")
    assert side[:, 1, 1].min() < -0.55 and np.ptp(side[50:, 1, 2]) > 0.15  # right hand far out, swept up and down
    assert side[:, 0, 1].min() > 0.0  # the left hand stays on the left (carried by the waist's roll)


def test_an_unknown_probe_names_the_known_ones():
    with pytest.raises(UsageError, match="tpose, overhead, side_reach"):
        probe_targets("cartwheel")
