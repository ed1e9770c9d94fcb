"""Walking from travelling wrist targets (`wbm.motion.walking`): the trigger, the path, the footsteps, the
pendulum COM; no solver (cheap)."""

import math
from pathlib import Path

import numpy as np
import pytest

from wbm.math import min_jerk

from wbm.motion import stepping, walking
from wbm.motion.probes import probe_targets, travel_path

FPS = 30.0
REPO = Path(__file__).resolve().parents[2]


@pytest.fixture(scope="module")
def start():
    return stepping.start_feet_and_com()


def _targets(path: np.ndarray) -> np.ndarray:
    """(T, 2, 3) the standing wrists carried by a support path `(T, 3)` (relative to the start feet's centre)."""
    from wbm.motion.kinematics import stand_target_poses

    feet0, _ = stepping.stand_feet()
    c0 = stepping.feet_centre(feet0)
    pos0, quat0 = stand_target_poses()
    out = []
    for k in range(2):
        p, _ = stepping.carry_with_body(np.repeat(pos0[None, k], len(path), 0), np.repeat(quat0[None, k], len(path), 0),
                                        path + np.array([c0[0], c0[1], 0.0]))
        out.append(p)
    return np.stack(out, 1)


def _check_feet(steps, feet0, cfg):
    """Every landing within the stance foot's reach (never crossing it) and steps never overlapping in time."""
    feet = feet0.copy()
    for a, b in zip(steps, steps[1:]):
        assert b.t_lift >= a.t_land - 1e-9
    for s in steps:
        stance = feet[1 - s.side]
        rel = stepping._rot2(stance[2]).T @ (np.array(s.end[:2]) - stance[:2])
        sign = 1.0 if s.side == stepping.LEFT else -1.0
        assert cfg.min_width_m - 1e-9 <= sign * rel[1] <= cfg.max_width_m + 1e-9
        assert -cfg.max_backward_m - 1e-9 <= rel[0] <= cfg.max_forward_m + 1e-9
        feet[s.side] = s.end


def test_the_curve_probe_walks_the_whole_path_with_alternating_steps(start):
    feet0 = start[0]
    cfg = walking.walk_config()
    tp, _ = probe_targets("walk_curve", FPS)
    plan = walking.plan_walk(tp, FPS, stepping.stepping_config(), cfg)
    assert plan is not None
    steps = plan.footsteps
    assert all(a.side != b.side for a, b in zip(steps, steps[1:]))  # one continuous walk: alternating support
    _check_feet(steps, feet0, cfg)
    # At 1 m/s the period is the fast one and the feet pass each other by about the speed times it.
    cruise = [s for s in steps if 4.0 < s.t_lift < 9.0]
    assert all(abs((s.t_land - s.t_lift) - 0.75 * cfg.period_fast_s) < 0.01 for s in cruise)
    assert all(0.8 < s.length < 1.0 for s in cruise)
    # The walk ends with both feet at their places about the path's end (10 m away), turned with it.
    true_end = travel_path("walk_curve", FPS)[-1]
    c_end = plan.feet.centre[-1] - stepping.feet_centre(feet0)
    assert np.linalg.norm(c_end[:2] - true_end[:2]) < 0.04 and abs(c_end[2] - true_end[2]) < 0.06
    # Planted feet do not move; the COM is at rest on both ends.
    still = ~plan.feet.swing
    assert np.abs(np.diff(plan.feet.foot_pos, axis=0))[still[1:] & still[:-1]].max() < 1e-12
    assert np.linalg.norm(plan.feet.com_xy[0] - start[2]) < 1e-9


def test_a_turn_on_the_spot_turns_the_feet_and_stays(start):
    tp, _ = probe_targets("turn_spot", FPS)
    plan = walking.plan_walk(tp, FPS, stepping.stepping_config())
    assert plan is not None
    c = plan.feet.centre
    assert abs((c[-1, 2] - c[0, 2]) - math.pi) < 0.06
    assert np.linalg.norm(c[:, :2] - c[0, :2], axis=-1).max() < 0.06
    _check_feet(plan.footsteps, start[0], walking.walk_config())
    assert plan.footsteps[0].side == stepping.LEFT  # a left turn opens with the left foot


def test_a_side_step_keeps_the_heading_and_leads_with_the_foot_toward_it(start):
    t = np.arange(int(7.5 * FPS) + 1) / FPS
    y = -1.2 * min_jerk((t - 0.5) / 5.0)  # 1.2 m to the right in 5 s (0.24 m/s, up to 0.45 m/s)
    path = np.stack([np.zeros_like(t), y, np.zeros_like(t)], -1)
    plan = walking.plan_walk(_targets(path), FPS, stepping.stepping_config())
    assert plan is not None and plan.footsteps[0].side == stepping.RIGHT
    assert max(abs(s.turn) for s in plan.footsteps) < 0.02
    assert abs(plan.feet.centre[-1, 1] - plan.feet.centre[0, 1] + 1.2) < 0.03
    _check_feet(plan.footsteps, start[0], walking.walk_config())


def test_a_walk_that_stops_and_starts_again_stands_in_between(start):
    t = np.arange(int(9 * FPS) + 1) / FPS
    x = 1.2 * min_jerk((t - 0.5) / 2.0) + 1.2 * min_jerk((t - 5.0) / 2.0)
    path = np.stack([x, np.zeros_like(t), np.zeros_like(t)], -1)
    plan = walking.plan_walk(_targets(path), FPS, stepping.stepping_config())
    gaps = [b.t_lift - a.t_land for a, b in zip(plan.footsteps, plan.footsteps[1:])]
    assert max(gaps) > 0.5  # it stood between the walks (walking on, a double support is <= 0.2 s)
    i = int(np.argmax(gaps))
    feet = stepping.stand_feet()[0].copy()
    for s in plan.footsteps[: i + 1]:
        feet[s.side] = s.end
    assert abs(stepping.feet_centre(feet)[0] - stepping.feet_centre(stepping.stand_feet()[0])[0] - 1.2) < 0.03
    assert abs(plan.feet.centre[-1, 0] - plan.feet.centre[0, 0] - 2.4) < 0.03


def test_the_com_is_the_pendulum_of_the_zmp():
    rng = np.random.default_rng(0)
    zmp = np.cumsum(rng.normal(0, 0.01, (120, 2)), 0)
    zmp[:10] = zmp[10]
    zmp[-10:] = zmp[-11]
    z = 0.67
    com = walking.lipm_com(zmp, FPS, z)
    acc = (com[2:] - 2 * com[1:-1] + com[:-2]) * FPS * FPS
    assert np.abs(com[1:-1] - z / walking.GRAVITY * acc - zmp[1:-1]).max() < 1e-9
    assert np.allclose(com[[0, -1]], zmp[[0, -1]])


def test_table_top_targets_and_the_reach_probes_do_not_walk(start):
    cfg, scfg = walking.walk_config(), stepping.stepping_config()
    for name in ("tpose", "overhead", "side_reach"):
        assert not walking.targets_travel(probe_targets(name, FPS)[0], FPS, start[0], scfg, cfg)
    # A 0.9 m reach ahead in 4 s (the stepping tests': up to 0.36 m/s) shuffles, it does not walk.
    reach = _targets(np.zeros((300, 3)))
    p1 = np.array([[0.9, 0.2, 1.0], [0.9, -0.2, 1.0]])
    s = min_jerk(np.arange(300) / 120)
    reach = reach[:1] + s[:, None, None] * (p1 - reach[0])[None]
    assert not walking.targets_travel(reach, FPS, start[0], scfg, cfg)
    # A fast reach within reach (0.5 m/s) does not walk either.
    t = np.arange(60) / FPS
    tp = _targets(np.zeros((60, 3)))
    tp[:, :, 0] += 0.3 * min_jerk(t / 1.0)[:, None]
    assert not walking.targets_travel(tp, FPS, start[0], scfg, cfg)


def test_a_standing_twist_does_not_walk_a_turn_does(start):
    """A waist twist of the standing wrists to 1.3 rad and back keeps the feet planted (the library's torso-turn and
    table pick-and-place programs twist up to 1.53 rad with planted feet); facing 2.2 rad away turns on the spot."""
    cfg, scfg = walking.walk_config(), stepping.stepping_config()
    t = np.arange(150) / FPS  # 5 s
    for peak, held, walks in ((1.3, False, False), (-1.5, True, False), (2.2, True, True)):
        s = min_jerk(np.clip(t / 2.0, 0, 1)) if held else np.sin(np.pi * t / t[-1]) ** 2
        path = np.zeros((len(t), 3))
        path[:, 2] = peak * s
        assert walking.targets_travel(_targets(path), FPS, start[0], scfg, cfg) == walks, (peak, held)


def test_wrists_that_cross_are_no_turn(start):
    """Arms crossed in front of the body (each wrist ends where the other began, 10 cm further forward): the wrists'
    left-right line is reversed, the body has not turned, and the plan does not walk."""
    cfg, scfg = walking.walk_config(), stepping.stepping_config()
    tp = _targets(np.zeros((120, 3)))
    s = min_jerk(np.clip(np.arange(120) / FPS / 2.0, 0, 1))[:, None]  # 2 s, then held
    ahead = np.array([0.1, 0.0, 0.0])
    left, right = tp[0, stepping.LEFT].copy(), tp[0, stepping.RIGHT].copy()
    tp[:, stepping.LEFT] = left + s * (right + ahead - left)
    tp[:, stepping.RIGHT] = right + s * (left + ahead - right)
    path = walking.support_path(tp, FPS, start[0], cfg)
    assert np.abs(path[:, 2] - path[0, 2]).max() < 0.2
    assert not walking.targets_travel(tp, FPS, start[0], scfg, cfg)


def _library_targets(path: str) -> np.ndarray:
    """(T, 2, 3) a shipped clip's wrists in its own robot frame (as `wbm eval plan` plans them)."""
    from robots.g1_dex3 import constants as c
    from wbm.motion.format import load_motion
    from wbm.motion.kinematics import body_poses
    from wbm.motion.plan import motion_to_robot_frame, robot_frame_from_motion

    m = load_motion(REPO / path)
    return body_poses(motion_to_robot_frame(m, *robot_frame_from_motion(m)), c.WRIST_BODIES)[0]


def test_a_twisted_torso_is_in_reach_of_planted_feet(start):
    """Both hands on a box 80 deg to the side (`torso_turn`'s farthest): the waist twists to it with the feet planted
    (the IK there: waist yaw <= 0.88 rad, within 1 cm), so no shuffle and no walk. The arms' 60 deg alone read it
    as out of reach, and as its turning shuffle does not fit in the 2.2 s clip, the plan walked (20 of the
    library's 40 `torso_turn` clips; one of them here)."""
    from wbm.motion.synth import _box_grasp
    from wbm.motion.kinematics import stand_target_poses

    cfg, scfg = walking.walk_config(), stepping.stepping_config()
    p0, _ = stand_target_poses()
    phi = math.radians(80.0)
    p1, _ = _box_grasp(np.array([0.4 * math.cos(phi), 0.4 * math.sin(phi), 0.85]), 0.13, yaw=phi)
    t = np.arange(66) / FPS
    s = min_jerk(t / 1.2)[:, None, None]  # there in 1.2 s, held 1 s
    tp = p0[None] + s * (p1 - p0)[None]
    assert stepping.out_of_reach_frames(tp[..., :2], stepping.feet_centre(start[0]), scfg).sum() == 0
    assert stepping.plan_footsteps(tp, FPS, start[0], scfg) == []
    assert not walking.targets_travel(tp, FPS, start[0], scfg, cfg)
    assert not walking.targets_travel(_library_targets("data/motions/0256_torso_turn.npz"), FPS, start[0], scfg, cfg)
    # Behind the shoulder (130 deg off) the planted feet no longer reach: the robot turns toward it.
    phi = math.radians(130.0)
    tp_far = np.repeat(_box_grasp(np.array([0.4 * math.cos(phi), 0.4 * math.sin(phi), 0.85]), 0.13, yaw=phi)[0][None],
                       300, 0)
    steps = stepping.plan_footsteps(tp_far, FPS, start[0], scfg)
    assert steps and all(s.end[2] > 0.5 for s in steps[-2:])


def test_one_arm_reaching_across_is_no_turn_both_arms_turning_is(start):
    """The left hand reaches across to the right of the body while the right one waits: the wrists' line turns by
    1.7 rad (above `turn_trigger_rad`), the body does not (the other wrist's bearing stays), so no walk; the same
    targets carried by a 1.7 rad turn of the whole body (both wrists around the feet) still turn on the spot, and
    so does the `turn_spot` probe (pi) and a library `cross_reach` clip (line 2.08 rad) does not."""
    cfg, scfg = walking.walk_config(), stepping.stepping_config()
    tp = _targets(np.zeros((150, 3)))
    s = min_jerk(np.clip(np.arange(150) / FPS / 2.0, 0, 1))[:, None]  # 2 s, then held 3 s
    left = tp[0, stepping.LEFT].copy()
    tp[:, stepping.LEFT] = left + s * (np.array([0.35, -0.25, 1.0]) - left)
    path = walking.support_path(tp, FPS, start[0], cfg)
    assert np.abs(path[:, 2] - path[0, 2]).max() > cfg.turn_trigger_rad  # the line alone reads a turn
    assert not walking.targets_travel(tp, FPS, start[0], scfg, cfg)
    assert not walking.targets_travel(_library_targets("data/motions/0444_cross_reach.npz"), FPS, start[0], scfg, cfg)
    assert np.abs(walking.body_turn(tp, path, FPS, cfg)).max() < 0.05
    # A real turn: the whole body turns 1.8 rad (held) and both wrists go around with it.
    turn = np.zeros((150, 3))
    turn[:, 2] = -1.8 * s[:, 0]
    tp_turn = _targets(turn)
    path = walking.support_path(tp_turn, FPS, start[0], cfg)
    np.testing.assert_allclose(walking.body_turn(tp_turn, path, FPS, cfg), path[:, 2] - path[0, 2], atol=0.02)
    assert walking.targets_travel(tp_turn, FPS, start[0], scfg, cfg)
    spot, _ = probe_targets("turn_spot", FPS)
    path = walking.support_path(spot, FPS, start[0], cfg)
    assert abs(walking.body_turn(spot, path, FPS, cfg)[-1] - math.pi) < 0.06
    assert walking.targets_travel(spot, FPS, start[0], scfg, cfg)


def test_to_body_frame_undoes_carry_with_body():
    rng = np.random.default_rng(1)
    T = 50
    body = np.cumsum(rng.normal(0, 0.05, (T, 3)), 0)
    pos = rng.normal(0, 0.5, (T, 2, 3))
    quat = rng.normal(size=(T, 2, 4))
    quat /= np.linalg.norm(quat, axis=-1, keepdims=True)
    local_p, local_q = walking.to_body_frame(pos, quat, body)
    for k in range(2):
        p, q = stepping.carry_with_body(local_p[:, k], local_q[:, k], body)
        assert np.abs(p - pos[:, k]).max() < 1e-12
        assert np.abs(np.abs(np.sum(q * quat[:, k], -1)) - 1).max() < 1e-12


def test_faster_than_1_m_s_the_cadence_rises_and_the_steps_keep_up(start):
    """A straight 1.4 m/s walk: above `fast_speed_mps` the period shrinks as 1 / speed (to `period_min_s`), so the
    landings stay in the stance foot's reach and the feet keep up with the path (with the period held at 0.45 s the
    steps hit `max_forward_m` at 1.1 m/s and the IK's wrists trailed the plan by 0.3-1.5 m at 1.2-1.4 m/s)."""
    cfg = walking.walk_config()
    assert walking._period(1.0, 0.0, cfg) == pytest.approx(cfg.period_fast_s)
    assert walking._period(1.2, 0.0, cfg) == pytest.approx(cfg.period_fast_s / 1.2)  # 45 cm steps, quicker
    assert walking._period(2.0, 0.0, cfg) == cfg.period_min_s
    fps, speed = FPS, 1.4
    t = np.arange(int(10.0 * fps) + 1) / fps
    v = speed * (min_jerk((t - 1.0) / 1.5) - min_jerk((t - 7.5) / 1.5))  # 1 s still, up in 1.5 s, 5 s cruise, down
    x = np.concatenate([[0.0], np.cumsum(0.5 * (v[1:] + v[:-1]) / fps)])
    path = np.stack([x, np.zeros_like(x), np.zeros_like(x)], -1)
    plan = walking.plan_walk(_targets(path), fps, stepping.stepping_config(), cfg)
    assert plan is not None
    _check_feet(plan.footsteps, start[0], cfg)
    cruise = [s for s in plan.footsteps if 3.5 < s.t_lift < 7.0]
    assert cruise and all(s.t_land - s.t_lift < 0.75 * cfg.period_fast_s - 0.05 for s in cruise)
    # The feet keep up: mid-cruise their centre is within a step of the path (it would fall ~1 m behind).
    k = int(6.5 * fps)
    lag = x[k] - (plan.feet.centre[k, 0] - stepping.feet_centre(start[0])[0])
    assert abs(lag) < 0.35, lag
