"""The scripted G1 residual (`wbm.residual.scripted`) in MuJoCo C on the shipped plan and tracker.

* The adapter turns physical targets into a residual action of the env's own composition, inside the
  action bound (a target out of reach gives the bound, never a larger action).
* `FINGER_CLOSING` presses every fingertip onto the object of the plan's side grasp.
* Through the adapter, the scripted wrist correction brings the wrists onto the plan's where the tracker alone
  leaves them ~12 cm off (issue 25, feasibility (a) and (b); `docs/results.md`).
* The scripted residual lifts the box on the frozen tracker and completes the episode (feasibility (b)).
* Each hand closes the way its demo's contacts say (`grasp="auto"`): box_lift's face grasp, mug_pick_place's wrap
  (`WRAP_CLOSING` presses the mug's wrap-placed thumb and fingers onto it); the wrist step's lead looks ahead
  along the plan.
"""

from __future__ import annotations

import numpy as np
import pytest

from residual_data import ROOT, TRACKER_2026_12_21

PLAN = ROOT / "data" / "plans" / "box_lift.plan.npz"
TRACKER = TRACKER_2026_12_21  # the script's grasp and its measured lift were tuned on it.
DEMO = ROOT / "data" / "demos" / "box_lift.npz"
MUG_PLAN = ROOT / "data" / "plans" / "mug_pick_place.plan.npz"
MUG_DEMO = ROOT / "data" / "demos" / "mug_pick_place.npz"


@pytest.fixture(scope="module")
def shipped_env():
    from wbm.residual.g1_config import g1_residual_config
    from wbm.residual.g1_task import G1ResidualEnv

    return G1ResidualEnv(g1_residual_config(str(DEMO), str(PLAN), tracker=str(TRACKER)))


def test_adapter_inverts_the_env_composition_inside_the_bound(shipped_env):
    import jax

    from wbm.residual.scripted import ResidualActionAdapter
    from wbm.sim.mujoco_c import MujocoBackend

    env = shipped_env
    be = MujocoBackend(env)
    state = be.reset(jax.random.PRNGKey(0), env.eval_curriculum(0.0))
    # Two steps of some action, so that the smoothing carries a nonzero previous action.
    state = be.step(state, np.full(env.action_size, 0.3, np.float32))
    ad = ResidualActionAdapter(env, state, action_bound=1.0)
    np.testing.assert_array_equal(ad.actuator, np.concatenate([env.body_act, env.hand_act]))
    assert np.all(ad.sign > 0)
    zero = ad.targets(state, np.zeros(env.action_size))
    lo, hi = ad.targets(state, -np.ones(env.action_size)), ad.targets(state, np.ones(env.action_size))
    rng = np.random.default_rng(0)
    inside = lo + rng.uniform(0.05, 0.95, lo.shape) * (hi - lo)
    action = ad.action_for(state, inside)
    assert np.all(np.abs(action) <= 1.0)
    np.testing.assert_allclose(ad.targets(state, action), inside, atol=1e-5)
    # Out of reach: the bound, on the side of the target.
    far = zero + np.where(rng.uniform(size=zero.shape) < 0.5, -10.0, 10.0)
    action = ad.action_for(state, far)
    np.testing.assert_allclose(np.abs(action), 1.0, atol=1e-6)
    np.testing.assert_array_equal(np.sign(action), np.sign((far - zero)[ad.actuator]))


def test_scripted_correction_brings_the_wrists_onto_the_plan(shipped_env):
    import jax

    from robots.g1_dex3 import constants as c
    from wbm.residual.evaluate import run_mujoco_eval
    from wbm.residual.scripted import ScriptedGrasp, ScriptedGraspConfig

    env = shipped_env
    cur = env.eval_curriculum(0.0)
    steps = 90  # the hold and the approach to frame 65, before the human lifts the box
    zero = lambda obs: np.zeros(env.action_size, np.float32)  # noqa: E731
    script = ScriptedGrasp(env, ScriptedGraspConfig(ik_joints=c.WAIST_JOINTS + c.ARM_JOINTS, ik_gain=0.1, squeeze_depth=0.0, finger_squeeze=0.0))
    err = {}
    for name, policy in (("tracker", zero), ("scripted", script)):
        traj = run_mujoco_eval(env, policy, 1, jax.random.PRNGKey(0), cur, num_steps=steps, record_contacts=False)
        err[name] = traj.step_metrics["err/wrist_pos"][0, 70:].mean()  # frames 45-65: the hands at the box
        assert np.all(traj.valid)
    assert err["tracker"] > 0.10  # the tracker alone: 12-13 cm
    assert err["scripted"] < 0.6 * err["tracker"]


def _distances_at_reference(env, frame: int, geoms, part_geom: int, finger_delta) -> np.ndarray:
    """Signed distances (m, negative inside) of `geoms` to the part's geom with the robot, object and fingers
    at the reference's `frame`, the fingers moved by `finger_delta` (rad, per hand joint)."""
    import mujoco

    m, r = env.mj_model, env.reference
    d = mujoco.MjData(m)
    d.qpos[0:3], d.qpos[3:7] = r.root_pos_w[frame], r.root_quat_w[frame]
    d.qpos[env.body_qadr], d.qpos[env.hand_qadr] = r.joint_pos[frame], r.hand_joint_pos[frame] + finger_delta
    ra = env.voc_layout.root_qpos_adr[0]
    d.qpos[ra : ra + 3], d.qpos[ra + 3 : ra + 7] = r.part_pos_w[frame, 0], r.part_quat_w[frame, 0]
    mujoco.mj_forward(m, d)
    return np.array([mujoco.mj_geomDistance(m, d, g, part_geom, 0.3, np.zeros(6)) for g in geoms])


def test_finger_closing_presses_every_fingertip_onto_the_box(shipped_env):
    from wbm.residual.scripted import FINGER_CLOSING

    env, f = shipped_env, 100  # the box held, the reference fingers touching it
    m = env.mj_model
    box = next(g for g in range(m.ngeom) if m.geom_bodyid[g] == env.part_body[0])
    tips = [m.geom(f"{side}_hand_{finger}_tip_collision").id for side in ("left", "right") for finger in ("thumb", "index", "middle")]

    def distances(delta):
        return _distances_at_reference(env, f, tips, box, delta)

    at_ref = distances(0.0)
    # The reference fingertips touch the box: the `--contact-placement` ref targets the tip sites on the face,
    # so the tip geoms sink about their radius into it (measured 5.7-9.2 mm; the old ref: within 5 mm off it).
    assert np.all((at_ref < 0.005) & (at_ref > -0.012))
    assert np.all(distances(0.3 * FINGER_CLOSING) < at_ref - 0.015)  # into it
    assert np.all(distances(-0.3 * FINGER_CLOSING) > at_ref + 0.015)  # off it


def test_grasp_shift_moves_the_wrist_targets_in_the_object_frame(shipped_env):
    import mujoco

    from wbm.residual.scripted import ScriptedGrasp, ScriptedGraspConfig

    env, shift = shipped_env, np.array([-0.05, 0.0, 0.02])
    plain = ScriptedGrasp(env, ScriptedGraspConfig())
    moved = ScriptedGrasp(env, ScriptedGraspConfig(grasp_shift=tuple(shift)))
    r = env.reference
    for f in (0, 100, env.num_frames - 1):
        rot = np.zeros(9)
        mujoco.mju_quat2Mat(rot, np.asarray(r.part_quat_w[f, 0], np.float64))
        want = rot.reshape(3, 3) @ shift  # (3,) world
        np.testing.assert_allclose(moved.wrist_plan[f] - plain.wrist_plan[f], np.stack([want, want]), atol=1e-9)
        np.testing.assert_allclose(moved.plan_palm_from_object[f] - plain.plan_palm_from_object[f], np.stack([want, want]), atol=1e-9)


def test_scripted_residual_lifts_the_box_on_the_frozen_tracker(shipped_env):
    """Feasibility (b) of issue 25: on the shipped plan (retargeted with `--contact-placement`: each hand's
    fingertip tripod centred on its face) the scripted residual, inside the action bound, lifts the box from
    frame 0 at VOC 0 and never breaks the paper's 15 cm / 40 deg rule (measured 14.9 cm, 94 frames >= 5 cm up;
    the tracker alone: 0.0 cm, the box left on the table fails at frame 124; `docs/results.md`)."""
    import jax

    from wbm.residual.evaluate import run_mujoco_eval
    from wbm.residual.scripted import ScriptedGrasp, ScriptedGraspConfig, feasibility_row

    env = shipped_env
    script = ScriptedGrasp(env, ScriptedGraspConfig(squeeze_depth=0.16, finger_squeeze=0.3))
    traj = run_mujoco_eval(env, script, 1, jax.random.PRNGKey(0), env.eval_curriculum(0.0))
    row = feasibility_row(env, traj)
    assert row["max_lift_m"] > 0.10
    assert row["frames_lifted_5cm"] >= 50
    assert row["first_failure_frame"] is None and row["completed"]


def test_grasp_kinds_follow_the_demo_contacts(shipped_env):
    """box_lift's hands press faces: "auto" gives both the side grasp's closing (the test above is unchanged by it);
    "wrap" forces the thumb's other sign; an unknown kind is refused."""
    from wbm.residual.scripted import FINGER_CLOSING, WRAP_CLOSING, ScriptedGrasp, ScriptedGraspConfig

    auto = ScriptedGrasp(shipped_env, ScriptedGraspConfig())
    assert auto.kinds == ("face", "face")
    np.testing.assert_array_equal(auto.closing, FINGER_CLOSING)
    wrap = ScriptedGrasp(shipped_env, ScriptedGraspConfig(grasp="wrap"))
    np.testing.assert_array_equal(wrap.closing, WRAP_CLOSING)
    assert np.sum(WRAP_CLOSING != FINGER_CLOSING) == 4  # thumb_1 and thumb_2 of each hand
    with pytest.raises(ValueError, match="grasp"):
        ScriptedGrasp(shipped_env, ScriptedGraspConfig(grasp="pinch"))


def test_wrap_closing_presses_the_thumb_and_fingers_onto_the_mug():
    """mug_pick_place's plan (retargeted with `--contact-placement`: its right hand wraps the mug) at frame 100:
    the nine thumb and finger links touch the mug (measured 0-1.5 cm off); 0.3 rad of `WRAP_CLOSING` puts every one
    into it (1.2-2.4 cm), -0.3 rad takes every one off, and the side grasp's `FINGER_CLOSING` would lift the thumb
    off it. "auto" picks the wrap for the right hand."""
    from wbm.residual.g1_config import g1_residual_config
    from wbm.residual.g1_task import G1ResidualEnv
    from wbm.residual.scripted import FINGER_CLOSING, WRAP_CLOSING, grasp_kinds

    env = G1ResidualEnv(g1_residual_config(str(MUG_DEMO), str(MUG_PLAN), tracker=str(TRACKER)))
    assert grasp_kinds(env, "auto") == ("face", "wrap")  # the left hand never touches
    m, f = env.mj_model, 100
    mug = next(g for g in range(m.ngeom) if m.geom_bodyid[g] == env.part_body[0])
    names = ("thumb_1", "thumb_2", "thumb_tip", "index_0", "index_1", "index_tip", "middle_0", "middle_1", "middle_tip")
    links = [m.geom(f"right_hand_{n}_collision").id for n in names]

    def distances(delta):
        return _distances_at_reference(env, f, links, mug, delta)

    at_ref = distances(0.0)
    assert np.all((at_ref > -0.003) & (at_ref < 0.02))
    assert np.all(distances(0.3 * WRAP_CLOSING) < -0.008)  # into it
    assert np.all(distances(-0.3 * WRAP_CLOSING) > at_ref + 0.005)  # off it
    assert np.all(distances(0.3 * FINGER_CLOSING)[:3] > at_ref[:3] + 0.005)  # the side grasp's thumb leaves it


def test_wrist_step_lead_looks_ahead_along_the_plan(shipped_env):
    """With the robot at rest, the wrist step with `ik_lead` L is the step toward the plan's wrists moved L x their
    velocity: a derivative term on the wrist error (it damps the integral's overshoot)."""
    import dataclasses
    import types

    import mujoco

    from wbm.residual.scripted import ScriptedGrasp, ScriptedGraspConfig

    env, f, lead = shipped_env, 60, 0.1
    m, r = env.mj_model, env.reference
    d = mujoco.MjData(m)
    d.qpos[:] = m.qpos0
    d.qpos[0:3], d.qpos[3:7] = r.root_pos_w[f], r.root_quat_w[f]
    d.qpos[env.body_qadr] = r.joint_pos[f]
    mujoco.mj_forward(m, d)
    cfg = ScriptedGraspConfig(squeeze_depth=0.0)
    plain, led = ScriptedGrasp(env, cfg), ScriptedGrasp(env, dataclasses.replace(cfg, ik_lead=lead))
    for g in (plain, led):
        g.backend = types.SimpleNamespace(model=m, data=d)
        g.aligned[:] = True
    speed = np.linalg.norm(led.wrist_plan_vel[f], axis=-1)
    assert np.all(speed > 0.01)  # the plan's wrists move here (measured 0.018 m/s)
    plain.wrist_plan = plain.wrist_plan.copy()
    plain.wrist_plan[f] += lead * led.wrist_plan_vel[f]
    np.testing.assert_allclose(led.ik_step(f)[0], plain.ik_step(f)[0], atol=1e-9)
