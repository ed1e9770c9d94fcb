"""Retargeting to the Sharpa and Dex3 hands: fingertips follow the human, limits hold, files round trip.

Tolerances (measured on the synthetic demos, after the hand-size scale and
wrist alignment; see wbm/demo/retarget.py): Sharpa fingertips within 1 cm on
average and 2.5 cm at worst (measured 2-5 mm mean, 16 mm max; the residual is
finger-length mismatch: a human middle finger is 1 cm longer than its index,
the Sharpa's are equal); Dex3 (3 fingers, 5 -> 3 mapping, a thumb that
leaves the palm at a right angle, so the wrist is held up to 8 cm off the
surface to keep it out of the object) within 2.5 cm on average and 6 cm at
worst (measured 12-22 mm mean, 51 mm max). Recomputed tests use every 8th
frame to stay fast; the shipped full-rate references are checked too.
"""

import numpy as np
import pytest

from wbm.demo.retarget import (
    HandRefError,
    load_hand_ref,
    ref_path,
    retarget_demo,
    save_hand_ref,
)

from tests.demo.conftest import DEMO_DIR, TASKS

TOL = {"sharpa": (0.010, 0.025), "dex3": (0.025, 0.060)}  # (mean, max) fingertip error, m


def _limits(robot, ref):
    from wbm.demo.quality import hands_model

    hm = hands_model(robot, ref.joint_names)
    return hm.joint_range[..., 0], hm.joint_range[..., 1]


@pytest.mark.parametrize("robot", ["sharpa", "dex3"])
def test_shipped_references_track_and_respect_limits(shipped_demos, robot):
    for task in TASKS:
        demo = shipped_demos[task]
        ref = load_hand_ref(ref_path(DEMO_DIR / f"{task}.npz", robot))
        assert ref.joint_pos.shape[0] == demo.num_frames and ref.robot == robot
        err = ref.fingertip_error
        assert err.mean() < TOL[robot][0] and err.max() < TOL[robot][1], (task, err.mean(), err.max())
        assert ref.wrist_error.max() < 0.015, task  # against the target after the anti-penetration push
        push = np.linalg.norm(ref.wrist_push, axis=-1)
        assert push.max() < (0.015 if robot == "sharpa" else 0.10), (task, push.max())
        lo, hi = _limits(robot, ref)
        assert np.all(ref.joint_pos >= lo - 1e-5) and np.all(ref.joint_pos <= hi + 1e-5), task
        assert ref.iterations.max() <= 200


@pytest.mark.parametrize("robot", ["sharpa", "dex3"])
def test_recomputed_on_subsampled_frames(shipped_demos, robot):
    """Every 8th frame of every demo: tolerance, joint position and velocity limits."""
    from wbm.demo.retarget import ROBOTS, load_hand_model, measure_hand

    hands = ROBOTS[robot]()
    vmax = measure_hand(load_hand_model(robot, "right"), hands, "right").vmax
    for task in TASKS:
        demo = shipped_demos[task]
        frames = np.arange(0, demo.num_frames, 8)
        ref = retarget_demo(demo, robot, frames=frames)
        err = ref.fingertip_error
        assert err.mean() < TOL[robot][0] and err.max() < TOL[robot][1], (task, err.mean(), err.max())
        lo, hi = _limits(robot, ref)
        assert np.all(ref.joint_pos >= lo - 1e-9) and np.all(ref.joint_pos <= hi + 1e-9)
        step = np.abs(np.diff(ref.joint_pos[:, 1], axis=0))  # right hand, (T'-1, J)
        assert np.all(step <= vmax * 8 / demo.fps + 1e-9), task


def test_wrist_alignment_matches_the_documented_frames():
    from wbm.demo.retarget import dex3_hands, load_hand_model, measure_hand, sharpa_hands

    # Sharpa: canonical x (to the fingers) = +z of the palm, canonical z (dorsal) = -x (palm faces +x).
    g = measure_hand(load_hand_model("sharpa", "right"), sharpa_hands(), "right")
    np.testing.assert_allclose(g.canon_in_base[:, 0], [0, 0, 1], atol=0.05)
    np.testing.assert_allclose(g.canon_in_base[:, 2], [-1, 0, 0], atol=0.05)
    # Dex3 right: fingers along +x of the wrist yaw link, palm toward +y.
    g = measure_hand(load_hand_model("dex3", "right"), dex3_hands(), "right")
    np.testing.assert_allclose(g.canon_in_base[:, 0], [1, 0, 0], atol=0.05)
    np.testing.assert_allclose(g.canon_in_base[:, 2], [0, -1, 0], atol=0.05)
    assert np.allclose(g.canon_in_base.T @ g.canon_in_base, np.eye(3), atol=1e-9)


def test_dex3_mapping_averages_the_ulnar_fingers(shipped_demos):
    from wbm.demo.retarget import dex3_hands, measure_hand, load_hand_model, retarget_targets

    demo = shipped_demos["mug_pick_place"]
    hands = dex3_hands()
    geoms = [measure_hand(load_hand_model("dex3", s), hands, s) for s in ("left", "right")]
    _, _, tips = retarget_targets(demo, hands, geoms, scale=1.0)
    kp = demo.keypoints.astype(np.float64)
    np.testing.assert_allclose(tips[:, :, 2], kp[:, :, [12, 16, 20]].mean(axis=2), atol=1e-9)
    np.testing.assert_allclose(tips[:, :, 0], kp[:, :, 4], atol=1e-9)


def test_dex3_contact_placement_centres_the_tips_on_the_contacted_face(shipped_demos):
    """box_lift: each hand flat on a 24 x 16 cm side face (contact centroid 2.6 cm ahead of and 1.6 cm below
    the face's centre, patch radius ~5 cm). With `contact_placement` the fingertip targets' centroid sits on
    the face's centre while held, the wrist moves with them rigidly, and far from contact nothing moves."""
    from wbm.demo.retarget import dex3_hands, load_hand_model, measure_hand, retarget_targets
    from wbm.math import quat_to_matrix

    demo = shipped_demos["box_lift"]
    hands = dex3_hands()
    geoms = [measure_hand(load_hand_model("dex3", s), hands, s) for s in ("left", "right")]
    wrist0, quat0, tips0 = retarget_targets(demo, hands, geoms, scale=1.0)
    wrist1, quat1, tips1 = retarget_targets(demo, hands, geoms, scale=1.0, contact_placement=True)
    held = demo.contact_mask.any(axis=(2, 3))  # (T, 2)
    f = 100
    assert held[f - 10 : f + 10].all()
    rot = np.asarray(quat_to_matrix(np.asarray(demo.object_quat[f, 0], np.float64)))
    centroid = (tips1[f].mean(axis=1) - demo.object_pos[f, 0]) @ rot  # (2, 3) part frame
    np.testing.assert_allclose(centroid, [[0.0, 0.12, 0.0], [0.0, -0.12, 0.0]], atol=2e-3)
    np.testing.assert_allclose(wrist1[f] - wrist0[f], (tips1[f] - tips0[f]).mean(axis=1), atol=1e-9)
    np.testing.assert_allclose(quat1, quat0)
    assert not held[:10].any()
    np.testing.assert_allclose(tips1[:10], tips0[:10])
    np.testing.assert_allclose(wrist1[:10], wrist0[:10])


def test_hand_contact_kinds_of_the_shipped_demos(shipped_demos):
    """box_lift's hands press the box's side faces (mean contact normal 1.00 long); mug_pick_place's right hand
    wraps the mug (0.77: palm and fingers around the cylinder), its left never touches; bowl_handover's hands
    wrap the bowl (0.63)."""
    from wbm.demo.retarget import hand_contact_kinds

    assert hand_contact_kinds(shipped_demos["box_lift"]) == ("face", "face")
    assert hand_contact_kinds(shipped_demos["mug_pick_place"]) == (None, "wrap")
    assert hand_contact_kinds(shipped_demos["bowl_handover"]) == ("wrap", "wrap")


def test_dex3_wrap_placement_puts_the_mug_in_the_pocket(shipped_demos):
    """mug_pick_place's right hand wraps the mug (r 4 cm): with `contact_placement` its wrist target puts the mug's
    axis in the Dex3 pocket while held (the palm face and the thumb's inner side 4 cm from the axis, the tips at
    the wrap posture), comes in from `WRAP_APPROACH_CLEARANCE` out along the palm normal before the contact, and
    is the unplaced target far from it; the left hand (never touching) does not move."""
    from wbm.demo import retarget as rt
    from wbm.math import quat_to_matrix

    demo = shipped_demos["mug_pick_place"]
    hands = rt.dex3_hands()
    geoms = [rt.measure_hand(rt.load_hand_model("dex3", s), hands, s) for s in ("left", "right")]
    wrist0, quat0, tips0 = rt.retarget_targets(demo, hands, geoms, scale=1.0)
    wrist1, quat1, tips1 = rt.retarget_targets(demo, hands, geoms, scale=1.0, contact_placement=True)
    held = demo.contact_mask[:, 1].any(axis=(1, 2))
    first = int(np.flatnonzero(held)[0])
    wrap = hands.wrap
    pocket = np.asarray(wrap.corner["right"]) + 0.04 * np.asarray(wrap.diagonal["right"])  # base frame, r = 4 cm
    for f in (first + rt.CONTACT_RAMP_FRAMES, 60):
        assert held[f - rt.CONTACT_RAMP_FRAMES // 2 : f + rt.CONTACT_RAMP_FRAMES // 2 + 1].all()
        R = np.asarray(quat_to_matrix(quat1[f, 1]))
        rel = R.T @ (demo.object_pos[f, 0] - wrist1[f, 1])  # the mug's centre in the base frame
        np.testing.assert_allclose(rel[:2], pocket[:2], atol=2e-3)  # its axis through the pocket (base z: ~ the axis)
        np.testing.assert_allclose((tips1[f, 1] - wrist1[f, 1]) @ R, geoms[1].wrap_tips_base, atol=1e-6)
    # Before the contact ramp: the same placement, out along the palm normal.
    f = first - rt.CONTACT_RAMP_FRAMES
    R = np.asarray(quat_to_matrix(quat1[f, 1]))
    rel = R.T @ (demo.object_pos[f, 0] - wrist1[f, 1])
    np.testing.assert_allclose(rel[:2], pocket[:2] + rt.WRAP_APPROACH_CLEARANCE * np.asarray(wrap.palm_normal["right"])[:2], atol=2e-3)
    far = first - rt.WRAP_APPROACH_FRAMES - rt.CONTACT_RAMP_FRAMES
    np.testing.assert_allclose(wrist1[: far + 1, 1], wrist0[: far + 1, 1])
    np.testing.assert_allclose(tips1[: far + 1, 1], tips0[: far + 1, 1])
    np.testing.assert_allclose(wrist1[:, 0], wrist0[:, 0])
    np.testing.assert_allclose(quat1, quat0)


def test_ref_file_round_trip_and_errors(shipped_demos, tmp_path):
    demo = shipped_demos["pour"]
    ref = retarget_demo(demo, "dex3", frames=np.arange(0, 20, 5))
    path = tmp_path / "pour.dex3_ref.npz"
    save_hand_ref(ref, path)
    back = load_hand_ref(path)
    np.testing.assert_allclose(back.joint_pos, ref.joint_pos, atol=1e-6)
    np.testing.assert_allclose(back.fingertip_error, ref.fingertip_error, atol=1e-5)
    assert back.joint_names == ref.joint_names and back.robot == "dex3"
    with np.load(path) as z:
        raw = {k: z[k] for k in z.files}
    raw["joint_pos"] = raw["joint_pos"][:, :, :3]
    bad = tmp_path / "bad.npz"
    np.savez(bad, **raw)
    with pytest.raises(HandRefError, match=r"bad.npz: field 'joint_pos' has shape"):
        load_hand_ref(bad)
    assert ref_path("data/demos/box_lift.npz", "sharpa").name == "box_lift.sharpa_ref.npz"
