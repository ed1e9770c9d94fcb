"""Walking in the hybrid planner and the IK (issue 32) on the travelling probes (`wbm.motion.probes`), shipped
model: the issue's bounds (wrists <= 2 cm mean / 5 cm max, no joint-velocity-limit violation, stance feet slide
< 1 mm per frame) and the footsteps in the motion's meta."""

import numpy as np
import pytest

from robots.g1_dex3 import constants as c
from wbm.motion import stepping, walking
from wbm.motion.kinematics import body_poses
from wbm.motion.metrics import body_joint_velocity_limits
from wbm.motion.probes import probe_targets


def _same_steps(a, b) -> bool:
    """Same footsteps to float32 and JSON rounding (the hybrid plans from float32 targets; the meta keeps 4 digits of s)."""
    rows = lambda steps: np.array([[s.side, s.t_lift, s.t_land, *s.start, *s.end] for s in steps])  # noqa: E731
    return len(a) == len(b) and np.allclose(rows(a), rows(b), atol=1e-4)


def _scores(motion, target_pos, steps):
    pos, _ = body_poses(motion, c.WRIST_BODIES)
    err = np.linalg.norm(pos - target_pos, axis=-1)
    speed = np.abs(np.diff(motion.joint_pos, axis=0)) * motion.fps
    feet, _ = body_poses(motion, c.FOOT_BODIES)
    return err, (speed / body_joint_velocity_limits()).max(), stepping.stance_slide(feet, steps, motion.fps).max()


@pytest.mark.parametrize("name", ["turn_spot", "walk_curve"])
def test_the_hybrid_walks_with_the_targets(shipped_planner, name):
    """Measured (2-core CPU): turn_spot 0.08 / 0.34 cm, slide 0.006 mm; walk_curve (10 m at 1 m/s) 0.12 / 0.53 cm,
    slide 0.25 mm, the fastest joint at 0.47 of its limit."""
    pos, quat = probe_targets(name)
    (motion,), (report,) = shipped_planner.plan_batch_with_reports(pos[None], quat[None])
    steps = list(report.footsteps)
    assert steps and _same_steps([stepping.Footstep.from_json(d) for d in motion.meta["footsteps"]], steps)
    assert _same_steps(steps, walking.plan_walk(pos, 30.0, stepping.stepping_config()).footsteps)
    err, speed_ratio, slide = _scores(motion, pos, steps)
    assert err.mean() < 0.02 and err.max() < 0.05
    assert speed_ratio <= 1.0 + 1e-9
    assert slide < 1e-3


def test_the_ik_gets_the_same_footsteps():
    from wbm.motion.ik import ik_config, plan_wrist_trajectory

    pos, quat = probe_targets("turn_spot")
    res = plan_wrist_trajectory(pos, quat, 30.0, config=ik_config(on_unreachable="report"), stepping=True)
    assert _same_steps(res.footsteps, walking.plan_walk(pos, 30.0, stepping.stepping_config()).footsteps)
    err, _, slide = _scores(res.motion, pos, list(res.footsteps))
    assert err.mean() < 0.02 and slide < 1e-3  # measured 0.07 cm mean, 0.002 mm
