"""The scripted G1 residual (`wbm.residual.scripted`) in MuJoCo C on the shipped plan and tracker.

* The adapter turns physical targets into a residual action of the env's own composition, inside the
  action bound (a target out of reach gives the bound, never a larger action).
* `FINGER_CLOSING` presses every fingertip onto the object of the plan's side grasp.
* Through the adapter, the scripted wrist correction brings the wrists onto the plan's where the tracker alone
  leaves them ~12 cm off (issue 25, feasibility (a) and (b); `docs/results.md`).
* The scripted residual lifts the box on the frozen tracker and completes the episode (feasibility (b)).
"""

from __future__ import annotations

import numpy as np
import pytest

from residual_data import ROOT

PLAN = ROOT / "data" / "plans" / "box_lift.plan.npz"
TRACKER = ROOT / "data" / "checkpoints" / "tracker"
DEMO = ROOT / "data" / "demos" / "box_lift.npz"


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


def test_finger_closing_presses_every_fingertip_onto_the_box(shipped_env):
    import mujoco

    from wbm.residual.scripted import FINGER_CLOSING

    env, f = shipped_env, 100  # the box held, the reference fingers touching it
    m, r = env.mj_model, env.reference
    d = mujoco.MjData(m)
    box = next(g for g in range(m.ngeom) if m.geom_bodyid[g] == env.part_body[0])
    tips = [m.geom(f"{side}_hand_{finger}_tip_collision").id for side in ("left", "right") for finger in ("thumb", "index", "middle")]

    def distances(delta):
        d.qpos[:] = m.qpos0
        d.qpos[0:3], d.qpos[3:7] = r.root_pos_w[f], r.root_quat_w[f]
        d.qpos[env.body_qadr], d.qpos[env.hand_qadr] = r.joint_pos[f], r.hand_joint_pos[f] + delta
        ra = env.voc_layout.root_qpos_adr[0]
        d.qpos[ra : ra + 3], d.qpos[ra + 3 : ra + 7] = r.part_pos_w[f, 0], r.part_quat_w[f, 0]
        mujoco.mj_forward(m, d)
        return np.array([mujoco.mj_geomDistance(m, d, g, box, 0.3, np.zeros(6)) for g in tips])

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
