"""The whole-body refinement (`wbm.motion.refine`): limits, held feet, ramps, reports, and a no-op on met targets."""

import dataclasses
import pathlib

import numpy as np
import pytest

from robots.g1_dex3 import constants as c
from wbm.motion.format import load_motion, standing_motion
from wbm.motion.kinematics import body_poses
from wbm.motion.metrics import body_joint_velocity_limits, motion_metrics
from wbm.motion.probes import probe_targets
from wbm.motion.refine import (
    GAUSSIAN_HALF_POWER,
    WholeBodyRefiner,
    frames_to_moving,
    gaussian_smooth_np,
    prior_smoothing_sigmas,
    target_frequency,
    varying_gaussian_smooth_np,
    contact_hold_poses,
    describe_residuals,
    fill_unknown_targets,
    frame_ranges,
    known_ramp_weights,
    refine_config,
)

MOTIONS = pathlib.Path(__file__).resolve().parents[2] / "data" / "motions"


@pytest.fixture(scope="module")
def refiner():
    return WholeBodyRefiner()


def test_known_ramp_weights_fall_off_from_the_known_frames_as_a_minimum_jerk_ramp():
    known = np.zeros((30, 3), dtype=bool)
    known[10:30, 0] = True  # starts at 10 and runs to the clip's end
    known[:, 1] = True  # all known: weight 1 everywhere
    known[::10, 2] = True  # keyframes
    w = known_ramp_weights(known, 4.0)
    assert np.all(w[10:, 0] == 1.0) and np.all(w[:7, 0] == 0.0) and np.all(w[:, 1] == 1.0)
    u = 1.0 - np.array([3, 2, 1]) / 4.0  # frames 7, 8, 9 are 3, 2, 1 frames before the first known frame
    np.testing.assert_allclose(w[7:10, 0], u**3 * (10 - 15 * u + 6 * u**2), atol=1e-12)
    assert np.all(w[::10, 2] == 1.0) and w[5, 2] == 0.0 and w[4, 2] == 0.0 and 0.0 < w[3, 2] < w[2, 2] < 1.0
    assert np.abs(np.diff(w, axis=0)).max() <= 1.875 / 4.0 + 1e-12
    assert np.all(known_ramp_weights(np.zeros((5, 2), dtype=bool), 4.0) == 0.0)


def test_unknown_targets_are_interpolated_between_known_ones():
    T = 11
    pos = np.zeros((T, 1, 3))
    pos[0, 0], pos[10, 0] = [0.0, 0.0, 0.0], [1.0, 2.0, 3.0]
    quat = np.tile([1.0, 0.0, 0.0, 0.0], (T, 1, 1))
    quat[10, 0] = [np.cos(0.5), 0.0, 0.0, np.sin(0.5)]  # 1 rad about z
    known = np.zeros((T, 1), dtype=bool)
    known[[0, 10]] = True
    p, q = fill_unknown_targets(pos, quat, known)
    np.testing.assert_allclose(p[4, 0], [0.4, 0.8, 1.2], atol=1e-12)
    np.testing.assert_allclose(q[4, 0], [np.cos(0.2), 0.0, 0.0, np.sin(0.2)], atol=1e-9)  # 0.4 rad
    known2 = np.zeros((T, 1), dtype=bool)
    known2[3] = True
    p2, _ = fill_unknown_targets(pos + 5.0, quat, known2)
    np.testing.assert_allclose(p2[:, 0], np.broadcast_to(pos[3, 0] + 5.0, (T, 3)))  # held before and after


def test_contact_hold_poses_hold_the_first_frame_of_each_contact_phase():
    T = 7
    foot_T = np.tile(np.eye(4), (T, 2, 1, 1))
    foot_T[:, :, 0, 3] = np.arange(T)[:, None] + np.array([0.0, 100.0])  # x = frame (+100 on the right foot)
    contact = np.array([[0, 1], [1, 1], [1, 1], [0, 0], [1, 0], [1, 1], [1, 1]], dtype=bool)
    held = contact_hold_poses(foot_T, contact)[..., 0, 3]
    np.testing.assert_array_equal(held[:, 0], [0, 1, 1, 3, 4, 4, 4])
    np.testing.assert_array_equal(held[:, 1], [100, 100, 100, 103, 104, 105, 105])


def test_frame_ranges_and_the_residual_line():
    assert frame_ranges(np.array([3, 4, 5, 9, 12, 13])) == "3-5, 9, 12-13"
    err = np.zeros((10, 2))
    err[4:7, 1] = 0.05
    line = describe_residuals(err, np.zeros((10, 2)), None, 0.02, np.radians(10))
    assert "on 3 of 10 frames" in line and "frames 4-6" in line and "max 5.0 cm" in line


def test_varying_gaussian_is_the_gaussian_at_a_constant_std_and_a_convex_combination():
    rng = np.random.default_rng(0)
    x = rng.normal(size=(50, 3))
    np.testing.assert_allclose(varying_gaussian_smooth_np(x, np.full(50, 2.5)), gaussian_smooth_np(x, 2.5), atol=1e-12)
    sigma = np.linspace(0.0, 6.0, 50)
    y = varying_gaussian_smooth_np(x, sigma)
    np.testing.assert_array_equal(y[0], x[0])  # std 0: the frame itself
    assert (y <= x.max(0) + 1e-12).all() and (y >= x.min(0) - 1e-12).all()
    # Frame 40 by hand: its own std, cut at 3 std, reflected past the last frame.
    s, k = sigma[40], np.arange(-int(np.ceil(3 * sigma[40])), int(np.ceil(3 * sigma[40])) + 1)
    idx = 40 + k
    idx = np.where(idx > 49, 98 - idx, idx)
    w = np.exp(-0.5 * (k / s) ** 2)
    np.testing.assert_allclose(y[40], (w[:, None] * x[idx]).sum(0) / w.sum(), atol=1e-12)


def _targets(pos_fn, T=240, fps=30.0):
    """Targets (T, 2, 3) / (T, 2, 4) with the left wrist at `pos_fn(t (T,)) -> (T, 3)` and the right held."""
    t = np.arange(T) / fps
    pos = np.zeros((T, 2, 3))
    pos[:, 0] = pos_fn(t)
    pos[:, 1] = [0.3, -0.2, 1.0]
    quat = np.tile([1.0, 0.0, 0.0, 0.0], (T, 2, 1))
    return pos, quat, np.ones((T, 2), dtype=bool)


def test_target_frequency_of_a_sine_a_hold_and_a_turn():
    pos, quat, known = _targets(lambda t: np.stack([0.1 * np.sin(2 * np.pi * 0.5 * t), 0 * t, 0 * t + 1.0], -1))
    f = target_frequency(pos, quat, known, 30.0, 30.0, 0.2, 0.02)
    np.testing.assert_allclose(f[60:180], 0.5, rtol=0.01)  # the window spans the period: the sine's frequency
    still, quat, known = _targets(lambda t: np.broadcast_to([0.3, 0.2, 1.0], (len(t), 3)))
    assert np.all(target_frequency(still, quat, known, 30.0, 30.0, 0.2, 0.02) == 0.0)
    turn = quat.copy()  # a wrist turning in place at 1 Hz about z is moving
    ang = 0.3 * np.sin(2 * np.pi * np.arange(240) / 30.0)
    turn[:, 0] = np.stack([np.cos(ang / 2), 0 * ang, 0 * ang, np.sin(ang / 2)], -1)
    np.testing.assert_allclose(target_frequency(still, turn, known, 30.0, 30.0, 0.2, 0.02)[60:180], 1.0, rtol=0.02)
    unknown = np.zeros_like(known)
    assert np.all(target_frequency(pos, quat, unknown, 30.0, 30.0, 0.2, 0.02) == 0.0)


def test_frames_to_moving_counts_to_the_nearest_moving_target_frame():
    T = 20
    pos, quat, known = _targets(lambda t: np.broadcast_to([0.3, 0.2, 1.0], (len(t), 3)), T)
    pos[10:, 0, 0] += 0.1  # a 10 cm jump between frames 9 and 10: frames 9 and 10 move (central differences)
    d = frames_to_moving(pos, quat, known, 30.0, 0.02, 0.1)
    np.testing.assert_array_equal(d, np.abs(np.arange(T) - np.where(np.arange(T) < 10, 9, 10)))
    assert np.all(frames_to_moving(pos[:, 1:], quat[:, 1:], known[:, 1:], 30.0, 0.02, 0.1) == T)  # the held wrist


def test_the_prior_is_smoothed_widest_on_held_targets_and_narrowest_on_fast_ones_or_a_moving_body():
    cfg = refine_config()
    still, quat, known = _targets(lambda t: np.broadcast_to([0.3, 0.2, 1.0], (len(t), 3)))
    body = np.zeros((240, 29))
    np.testing.assert_allclose(prior_smoothing_sigmas(still, quat, known, body, 30.0, cfg), cfg.prior_smooth_max_sigma_frames)
    fast, quat, known = _targets(lambda t: np.stack([0.1 * np.sin(2 * np.pi * 3.0 * t), 0 * t, 0 * t + 1.0], -1))
    np.testing.assert_allclose(prior_smoothing_sigmas(fast, quat, known, body, 30.0, cfg)[30:210], cfg.prior_smooth_sigma_frames)
    slow, quat, known = _targets(lambda t: np.stack([0.1 * np.sin(2 * np.pi * 0.25 * t), 0 * t, 0 * t + 1.0], -1))
    sig = prior_smoothing_sigmas(slow, quat, known, body, 30.0, cfg)
    # 0.25 Hz targets, a still body: the half-power frequency is the targets' (0.1325 s Hz / 0.25 Hz = 15.9 frames).
    np.testing.assert_allclose(sig[60:180], GAUSSIAN_HALF_POWER * 30.0 / 0.25, rtol=0.03)
    crouch = np.zeros((240, 29))
    crouch[:, [c.BODY_JOINTS.index("left_knee_joint"), c.BODY_JOINTS.index("right_knee_joint")]] = (
        0.5 * np.sin(2 * np.pi * 0.25 * np.arange(240) / 30.0))[:, None]  # knees at 0.25 Hz, +-0.5 rad
    narrow = prior_smoothing_sigmas(slow, quat, known, crouch, 30.0, cfg)[60:180]
    assert (narrow <= sig[60:180] + 1e-9).all() and narrow.mean() < sig[60:180].mean() - 2.0
    fixed = refine_config(prior_smooth_max_sigma_frames=0.0)
    np.testing.assert_array_equal(prior_smoothing_sigmas(slow, quat, known, body, 30.0, fixed), 3.0)


def test_a_prior_that_meets_its_targets_is_left_as_it_is(refiner):
    """No-op: a library clip (IK-solved, feet planted) refined toward its own wrists. Measured: joints within 0.011 rad
    (pelvis 3 mm) of the clip's with a fixed 3-frame prior smoothing, 0.050 rad (right elbow; pelvis 11 mm) with the
    default's, which widens where the reach slows (the wrists met either way: 0.3 mm), 3e-6 rad without any; wrists
    within 0.5 mm. (Before the refinement carried the prior's own step, the step damping made it lag the clip by
    0.15 rad and 2.4 cm.)"""
    clip = load_motion(MOTIONS / "0000_reach.npz")
    pos, quat = body_poses(clip, c.WRIST_BODIES)
    out, report = refiner.refine(clip, pos, quat)
    assert np.abs(out.joint_pos - clip.joint_pos).max() < 0.07
    assert np.abs(out.root_pos - clip.root_pos).max() < 0.015
    # The clip's IK kept its COM 2 cm inside the soles; the refinement's wider default margin (6 cm, both feet held)
    # moves a leaning clip back by design, so the no-op is checked at the clip's own margin.
    fixed, _ = WholeBodyRefiner(refine_config(prior_smooth_max_sigma_frames=0.0, com_margin=0.02)).refine(clip, pos, quat)
    assert np.abs(fixed.joint_pos - clip.joint_pos).max() < 0.02
    assert np.abs(fixed.root_pos - clip.root_pos).max() < 5e-3
    assert report.pos_err.max() < 1e-3 and not report.unreachable.any() and not report.qp_failed.any()
    exact, _ = WholeBodyRefiner(refine_config(prior_smooth_sigma_frames=0.0, prior_smooth_max_sigma_frames=0.0,
                                              com_margin=0.02)).refine(clip, pos, quat)
    assert np.abs(exact.joint_pos - clip.joint_pos).max() < 1e-4
    assert np.abs(exact.root_pos - clip.root_pos).max() < 1e-5


def test_a_standing_prior_reaches_the_tpose_probe_with_its_feet_held(refiner):
    """The prior never raises its arms (a standing motion, 36 cm off at the T-pose); the refinement reaches every frame
    (measured: < 0.5 cm), within the velocity limits, with the feet where they stood."""
    pos, quat = probe_targets("tpose")
    prior = standing_motion(len(pos))
    raw = motion_metrics(prior, pos, quat)
    out, report = refiner.refine(prior, pos, quat)
    m = motion_metrics(out, pos, quat)
    assert raw["wrist_pos_err_mean_m"] > 0.10
    assert m["wrist_pos_err_mean_m"] < 0.01 and m["wrist_pos_err_max_m"] < 0.02 and not report.unreachable.any()
    assert m["joint_vel_violations"] == 0 and m["joint_limit_violation_frac"] == 0.0
    feet, _ = body_poses(out, c.FOOT_BODIES)
    feet0, _ = body_poses(prior, c.FOOT_BODIES)
    assert np.abs(feet - feet0).max() < 1e-3 and m["foot_slide_max_cm_per_frame"] < 0.01
    assert m["com_outside_frac"] == 0.0


def test_a_target_step_is_followed_at_the_velocity_limits_only(refiner):
    """Targets that jump to the T-pose on frame 1: the refined joints never exceed the URDF velocity limits (the
    metric of `wbm eval plan`); without the limits the same problem exceeds them."""
    final_pos, final_quat = probe_targets("tpose")
    T = 40
    pos = np.repeat(final_pos[-1:], T, 0)
    quat = np.repeat(final_quat[-1:], T, 0)
    stand_pos, stand_quat = body_poses(standing_motion(1), c.WRIST_BODIES)
    pos[0], quat[0] = stand_pos[0], stand_quat[0]
    prior = standing_motion(T)
    unclamped = dict(max_target_step_m=1.0, max_target_step_rad=3.0, self_collisions=False)  # the wrists may leap
    out, _ = WholeBodyRefiner(refine_config(**unclamped)).refine(prior, pos, quat)
    assert motion_metrics(out)["joint_vel_violations"] == 0
    speed = np.abs(np.diff(out.joint_pos, axis=0)) * out.fps / body_joint_velocity_limits()
    # It is a test of the limit: some joint runs at the QP's share of it (the prior's step may take the other half,
    # `prior_step_fraction`; this prior stands still).
    assert speed.max() > 0.45
    free = WholeBodyRefiner(refine_config(velocity_limits=False, **unclamped))
    assert motion_metrics(free.refine(prior, pos, quat)[0])["joint_vel_violations"] > 0
    # The default (wrist targets clamped to 5 cm / 0.3 rad per step) is within the limits too.
    assert motion_metrics(refiner.refine(prior, pos, quat)[0])["joint_vel_violations"] == 0


def test_planted_feet_of_a_sliding_prior_are_held(refiner):
    """A prior whose planted feet slide 3 mm per frame: the refined feet stay at the contact's first pose."""
    T = 45
    prior = standing_motion(T)
    root = prior.root_pos.copy()
    root[:, 0] += 0.003 * np.arange(T)
    prior = dataclasses.replace(prior, root_pos=root)
    pos, quat = body_poses(prior, c.WRIST_BODIES)
    out, report = refiner.refine(prior, pos, quat, foot_contact=np.ones((T, 2), dtype=bool))
    assert motion_metrics(prior)["foot_slide_mean_cm_per_frame"] == pytest.approx(0.3, abs=1e-6)
    assert motion_metrics(out)["foot_slide_max_cm_per_frame"] < 0.01
    assert report.foot_err.max() < 1e-3


def test_a_target_starting_and_ending_midway_gives_no_step(refiner):
    """Known wrists only on frames 20-39 (the T-pose, far from the standing prior): with the ramped weights the
    largest frame-to-frame joint change is a fraction of the move; the unknown frames go back to the prior."""
    pos, quat = probe_targets("tpose")
    T = 80
    hold_p, hold_q = np.repeat(pos[-1:], T, 0), np.repeat(quat[-1:], T, 0)
    known = np.zeros((T, 2), dtype=bool)
    known[20:40] = True
    prior = standing_motion(T)
    out, report = refiner.refine(prior, hold_p, hold_q, known)
    step = np.abs(np.diff(out.joint_pos, axis=0)).max()
    move = np.abs(out.joint_pos[30] - prior.joint_pos[30]).max()
    assert move > 1.0 and step < 0.35 * move, (step, move)
    assert np.abs(out.joint_pos[:5] - prior.joint_pos[:5]).max() < 1e-3  # before the ramp: the prior
    assert not report.unreachable[~known.any(1)].any()  # unknown frames are never reported


def test_an_unreachable_target_is_reported_on_every_frame(refiner):
    """Wrist targets 1.5 m in front of the robot: each frame is reported (none hidden), the motion stays valid."""
    motion = standing_motion(20)
    pos, quat = body_poses(motion, c.WRIST_BODIES)
    pos = pos + np.array([1.5, 0.0, 0.0])
    out, report = refiner.refine(motion, pos, quat)
    assert report.unreachable.all() and report.pos_err.min() > 0.5
    assert "on 20 of 20 frames" in report.describe()
    m = motion_metrics(out)
    assert m["joint_vel_violations"] == 0 and m["joint_limit_violation_frac"] == 0.0


def test_frames_without_a_foot_in_contact_shift_nothing_and_warn_nothing():
    """`wbm eval plan` on a real clip printed "RuntimeWarning: invalid value encountered in subtract"
    (refine.py): a frame with both feet in the air has inf lowest-contact heights in and out."""
    import warnings

    from wbm.motion.refine import sole_height_shift

    z_in = np.array([0.010, np.inf, 0.002])
    z_out = np.array([0.0099, np.inf, 0.0025])
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        dz = sole_height_shift(z_in, z_out)
    np.testing.assert_allclose(dz, [0.0001, 0.0, -0.0005], atol=1e-15)


def test_the_first_frame_stops_iterating_at_the_first_step_within_the_tolerance():
    """`first_frame_tolerance`: the first frame (a library clip toward its own wrists moved 1 cm, as the network's
    first frame is a few cm off) stops after fewer than `first_frame_iterations` QP iterations, exactly where the
    same refinement with that many iterations and no tolerance ends, and its last step moved the joints by no more
    than the tolerance."""
    prior = load_motion(MOTIONS / "0000_reach.npz")
    pos, quat = body_poses(prior, c.WRIST_BODIES)
    pos = pos + np.array([0.01, 0.0, 0.0])  # measured: 9 iterations (3 cm: 19)
    tol = 1e-3
    out, report = WholeBodyRefiner(refine_config(first_frame_tolerance=tol)).refine(prior, pos, quat, solve_frames=1)
    n = int(report.qp_iterations[0])
    assert 2 < n < refine_config().first_frame_iterations

    def first_frame(iterations):
        cfg = refine_config(first_frame_tolerance=0.0, first_frame_iterations=iterations)
        o, r = WholeBodyRefiner(cfg).refine(prior, pos, quat, solve_frames=1)
        assert r.qp_iterations[0] == iterations
        return o.joint_pos[0]

    np.testing.assert_array_equal(out.joint_pos[0], first_frame(n))
    assert np.abs(first_frame(n) - first_frame(n - 1)).max() <= tol


def test_solve_frames_solves_the_head_as_the_whole_refinement_and_holds_the_tail(refiner):
    """The loop runs forward in time: refining only the first frames (the planner's lead-out is dropped) gives them
    exactly as refining all; the tail holds the last solved configuration and runs no QP."""
    pos, quat = probe_targets("tpose")
    prior = standing_motion(len(pos))
    n = len(pos) - 12
    full, _ = refiner.refine(prior, pos, quat)
    head, report = refiner.refine(prior, pos, quat, solve_frames=n)
    np.testing.assert_array_equal(head.joint_pos[:n], full.joint_pos[:n])
    np.testing.assert_array_equal(head.root_pos[:n], full.root_pos[:n])
    assert (head.joint_pos[n:] == head.joint_pos[n - 1]).all()
    assert (report.qp_iterations[1:n] == 1).all() and (report.qp_iterations[n:] == 0).all()
    with pytest.raises(ValueError, match="solve_frames"):
        refiner.refine(prior, pos, quat, solve_frames=0)


def test_start_frame_solves_from_it_as_a_first_frame_and_holds_the_head():
    """`start_frame` (the planner's lead-in is not solved): on a fresh refiner (nothing set by an earlier plan),
    a library clip toward its own wrists moved 1 cm, started at frame 40: the head runs no QP and holds frame 40's
    configuration, frame 40 iterates as a first frame, and from there the wrists are met (measured 0.3 mm), the
    planted feet held at their pose of the contact's first frame (in the head) and the velocity limits kept."""
    clip = load_motion(MOTIONS / "0000_reach.npz")
    pos, quat = body_poses(clip, c.WRIST_BODIES)
    pos = pos + np.array([0.01, 0.0, 0.0])
    k = 40
    out, report = WholeBodyRefiner().refine(clip, pos, quat, start_frame=k)
    assert (report.qp_iterations[:k] == 0).all() and report.qp_iterations[k] > 1
    assert (report.qp_iterations[k + 1:] == 1).all()
    assert (out.joint_pos[:k] == out.joint_pos[k]).all() and (out.root_pos[:k, :2] == out.root_pos[k, :2]).all()
    assert report.pos_err[k:].max() < 2e-3 and not report.unreachable[k:].any()
    feet, _ = body_poses(out, c.FOOT_BODIES)
    feet0, _ = body_poses(clip, c.FOOT_BODIES)
    assert np.abs(feet[k:] - feet0[0]).max() < 1e-3  # the clip's feet stay planted where they start
    lim = body_joint_velocity_limits()
    assert (np.abs(np.diff(out.joint_pos[k:], axis=0)) * clip.fps <= lim).all()
    for bad in (-1, len(pos)):
        with pytest.raises(ValueError, match="start_frame"):
            WholeBodyRefiner().refine(clip, pos, quat, start_frame=bad)


def test_gaussian_smooth_np_is_the_reflected_sum_of_shifted_frames():
    """The scipy correlation equals the Gaussian-weighted sum of the frames reflected about the ends (x[1] before
    x[0]), the window cut at 3 std or the clip's length."""
    rng = np.random.default_rng(1)
    for T, sigma in ((40, 2.0), (9, 5.0), (2, 1.0)):
        x = rng.normal(size=(T, 3))
        r = min(int(np.ceil(3 * sigma)), T - 1)
        k = np.exp(-0.5 * (np.arange(-r, r + 1) / sigma) ** 2)
        k /= k.sum()
        i = np.abs(np.arange(T)[:, None] + np.arange(-r, r + 1)[None, :])
        i = np.where(i > T - 1, 2 * (T - 1) - i, i)
        np.testing.assert_allclose(gaussian_smooth_np(x, sigma), np.einsum("k,tkd->td", k, x[i]), atol=1e-14)


class _FailingSolver:
    """A placo solver whose `fail_at`-th solve raises, as placo does on an infeasible QP."""

    def __init__(self, solver, fail_at: int):
        object.__setattr__(self, "_solver", solver)
        object.__setattr__(self, "_calls", 0)
        object.__setattr__(self, "_fail_at", fail_at)

    def __getattr__(self, name):
        return getattr(self._solver, name)

    def __setattr__(self, name, value):
        setattr(self._solver, name, value)

    def solve(self, apply):
        object.__setattr__(self, "_calls", self._calls + 1)
        if self._calls == self._fail_at:
            raise RuntimeError("QPError: infeasible (injected)")
        return self._solver.solve(apply)


def test_a_failed_qp_keeps_the_previous_frame_with_its_own_hands():
    """A frame whose QP fails keeps the previous frame's body configuration with its own hand joints, is reported,
    and the next frames go on from it (the T-pose probe from a standing prior, hands moving)."""
    pos, quat = probe_targets("tpose")
    prior = standing_motion(len(pos))
    hand = np.asarray(prior.hand_joint_pos) + 0.02 * np.sin(np.arange(len(pos)) / 5.0)[:, None]
    prior = dataclasses.replace(prior, hand_joint_pos=hand)
    ok, _ = WholeBodyRefiner().refine(prior, pos, quat)
    refiner = WholeBodyRefiner()
    refiner.solver = _FailingSolver(refiner.solver, fail_at=60)
    out, report = refiner.refine(prior, pos, quat)
    k = int(np.flatnonzero(report.qp_failed)[0])
    assert report.qp_failed.sum() == 1 and k > 1 and "failed QPs" in report.describe()
    np.testing.assert_array_equal(out.joint_pos[k], out.joint_pos[k - 1])
    np.testing.assert_array_equal(out.hand_joint_pos[k], ok.hand_joint_pos[k])
    assert not np.array_equal(out.hand_joint_pos[k], out.hand_joint_pos[k - 1])
    assert np.abs(out.joint_pos[k + 1] - out.joint_pos[k]).max() > 1e-4  # the next frames move on
    np.testing.assert_array_equal(out.joint_pos[: k], ok.joint_pos[: k])


def test_the_self_collision_gate_never_leaves_out_a_near_pair():
    """`ik.SelfCollisionGate` on 400 configurations (joints drawn about the standing pose and across their
    limits): every pair placo measures within the trigger is loaded, in the list's order (pairs out of it only
    where some pair is within 1 mm more), and where no pair is near placo measures nothing."""
    from wbm.motion.ik import SelfCollisionGate, load_ik_robot

    robot = load_ik_robot(True)
    trigger = refine_config().collision_trigger
    gate = SelfCollisionGate(robot, trigger)
    q0 = robot.state.q.copy()
    lo, hi = np.clip(robot.model.lowerPositionLimit[7:], -3, 3), np.clip(robot.model.upperPositionLimit[7:], -3, 3)
    rng = np.random.default_rng(0)
    kept = 0
    for i in range(400):
        q = q0.copy()
        q[7:] = rng.uniform(lo, hi) if i % 2 else np.clip(q0[7:] + rng.normal(0.0, 0.3, lo.shape), lo, hi)
        robot.state.q = q
        robot.update_kinematics()
        gate.restore()
        every = robot.distances()
        within = {(d.objA, d.objB) for d in every if d.min_distance < trigger}
        near = gate.update(q)
        kept += near
        loaded = [(d.objA, d.objB) for d in robot.distances()]
        assert within <= set(loaded), (i, within, loaded)  # no pair within the trigger is left out
        assert loaded == [(d.objA, d.objB) for d in every if (d.objA, d.objB) in set(loaded)]  # in their order
        assert near == bool(loaded)
        if near:
            assert min(d.min_distance for d in every) < trigger + 1e-3 + 1e-6
    assert 50 < kept < 390  # both cases drawn


def test_the_self_collision_gate_changes_no_plan():
    """A one-hand reach across the body (the hand passes the torso): the refinement with the gate equals the one
    that measures every pair on every solve, bit for bit, and the robot has its full pair list afterwards."""
    clip = load_motion(MOTIONS / "0424_cross_reach.npz")
    pos, quat = body_poses(clip, c.WRIST_BODIES)
    gated, ungated = WholeBodyRefiner(), WholeBodyRefiner()
    ungated._collision_gate = None
    calls = []
    update = gated._collision_gate.update
    gated._collision_gate.update = lambda q: calls.append(update(q)) or calls[-1]
    a, _ = gated.refine(clip, pos, quat)
    b, _ = ungated.refine(clip, pos, quat)
    assert any(calls) and not all(calls)  # some solves had a pair near, some none
    np.testing.assert_array_equal(a.joint_pos, b.joint_pos)
    np.testing.assert_array_equal(a.root_pos, b.root_pos)
    assert len(gated.robot.collision_model.collisionPairs) == 45


def _forward_reach(T: int = 45, reach_m: float = 0.30):
    """A standing prior and wrist targets that move `reach_m` straight ahead of the standing wrists (minimum jerk
    over the first 30 frames, then held): beyond the arms' reach, so the body must lean."""
    prior = standing_motion(T)
    pos, quat = body_poses(prior, c.WRIST_BODIES)  # (T, 2, 3), (T, 2, 4)
    u = np.clip(np.arange(T) / 30.0, 0.0, 1.0)
    s = 10 * u**3 - 15 * u**4 + 6 * u**5
    pos = pos.copy()
    pos[..., 0] += reach_m * s[:, None]
    return prior, pos, quat


def test_the_com_margin_holds_a_leaning_reach_back_from_the_toes():
    """A 30 cm forward reach leans the body: with a 2 cm margin the COM ends near the toes, with 6 cm it stays 6 cm
    behind them (soft: within 1 cm of it); the wrists still reach (the arms and waist give the rest)."""
    prior, pos, quat = _forward_reach()
    margins = {}
    for margin in (0.02, 0.06):
        out, report = WholeBodyRefiner(refine_config(com_margin=margin)).refine(prior, pos, quat)
        m = motion_metrics(out, pos, quat)
        margins[margin] = m["com_margin_min_m"]
        assert m["wrist_pos_err_max_m"] < 0.03
    assert margins[0.02] < 0.04  # the lean uses the room the small margin leaves
    assert margins[0.06] > 0.045  # measured 0.051 (2 cm: 0.013)


def test_one_held_foot_keeps_the_stepping_margin():
    """The wide margin is for both feet held; on one foot (a sole is 5.2 cm wide) the COM keeps `com_margin_stepping`."""
    prior, pos, quat = _forward_reach(T=12)
    cfg = refine_config(com_margin=0.06, com_margin_stepping=0.02)
    refiner = WholeBodyRefiner(cfg)
    both = np.ones((12, 2), dtype=bool)
    refiner.refine(prior, pos, quat, foot_contact=both)
    assert refiner.com_constraint.margin == pytest.approx(0.06)
    left_only = both.copy()
    left_only[:, 1] = False
    refiner.refine(prior, pos, quat, foot_contact=left_only)
    assert refiner.com_constraint.margin == pytest.approx(0.02)
