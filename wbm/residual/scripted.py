"""A scripted residual for the G1 + Dex3 task: can this robot, tracker, plan and contact model lift the object?

Before any RL, the question is whether the task is solvable at all: a residual
exists that makes the frozen tracker lift the box from frame 0 at VOC 0 in
MuJoCo C. `ScriptedGrasp` is one, written by hand (issue 25, "Feasibility
first"):

* **Wrists onto the plan's.** The tracker leaves the wrists 10-15 cm behind
  the plan's (it does not follow the plan's forward lean, measured in
  `docs/results.md`). Each control step, a damped least-squares step on the
  arm joints (optionally the waist) toward the plan's wrist poses, from the
  current state with MuJoCo's body Jacobians (`mj_jacBody`), is added to a
  joint-space offset on top of the tracker's targets (an integral in joint
  space, so gravity sag and the tracker's pull are absorbed):
  `offset += gain * J^T (J J^T + lambda^2 I)^-1 e`, `e = [p* - p; w (q* q^-1)]`
  per wrist (`ik_lead` adds `lead (v* - v)` to the position error: a derivative
  term against the integral's ~1 Hz overshoot, measured on the mug's plan). `feet_weight > 0` adds the floating base with both feet held
  still, so that leg joints can lean the body.
* **Squeeze.** While the human holds the object (the demo's contacts of that
  hand, smoothed over `squeeze_ramp_frames`), the same least squares maps a
  shift of `squeeze_depth` toward the object (horizontally, from the plan's
  palm centre to the object's reference centre) to a joint offset that is
  added each step but not integrated (a target inside the object presses with
  the arm's stiffness instead of winding up). Off the object the wrists may
  keep `approach_clearance` away from it, and `align_tolerance` holds a
  lagging hand there until it is beside the object.
* **Fingers.** The retargeted Dex3 reference plus `finger_squeeze` rad in each
  joint's direction onto the object, with the same gate: `FINGER_CLOSING` for a
  hand whose demo contacts press a face (thumb and fingers on one side),
  `WRAP_CLOSING` for one that wraps the part (the thumb across it from the
  fingers), per hand from the demo (`grasp="auto"`).

The script writes **physical targets** (body and finger joint targets after
the env's composition) and turns them into a residual action with
`ResidualActionAdapter`, which inverts the env's own `begin_step` (the
`MjxEnv` entry point that composes an action into actuator targets) by
bisection inside the action bound. So the action is one a policy could output
(the bound clips it, exactly as a tanh-squashed policy is bounded), and the
script survives a change of the composition (scales, smoothing, a tanh in the
env) as long as each action element drives one actuator monotonically.

Entry points of the env used: `begin_step(state, action) -> (ctrl, info)`,
`tracker_targets(tracker_obs) -> (targets, raw)` with
`state.info.task.tracker_obs`, `eval_frames(n)`, `reference` (`wrist_pos_w`,
`wrist_quat_w`, `hand_joint_pos`, `part_pos_w`, `contact_mask`, `root_pos_w`,
`root_quat_w`, `joint_pos`), `body_act`, `hand_act`, `body_qadr`,
`wrist_body`, `part_body`, `mj_model`; and `MujocoBackend.model/data`.
"""

from __future__ import annotations

import dataclasses
from typing import Any

import jax
import jax.numpy as jnp
import mujoco
import numpy as np

from robots.g1_dex3 import constants as c
from wbm.demo.format import load_demo
from wbm.demo.retarget import hand_contact_kinds
from wbm.residual import metrics as M

# Direction of each Dex3 joint that presses its link onto an object held against the palm side (the
# side grasp of the demos' plans: thumb, index and middle all on one face), left hand; the right hand
# is mirrored (constants: "Dex3 fingers curl toward -y (left) / +y (right)"). Measured on box_lift's
# plan at frame 100 (the reference fingers touch the box): +0.3 rad along it puts the index and middle
# tips 2.0 cm and the thumb tip 3.7 cm into the box; -0.3 rad leaves them 3.2-3.6 cm off it. (The
# anatomical closing of thumb_1 / thumb_2 is the other sign: it turns the thumb tip 3.3 cm away from a
# face the fingers touch.) thumb_0 turns the thumb about the palm normal: 0.
_CLOSING_LEFT = {
    "thumb_0_joint": 0.0,
    "thumb_1_joint": -1.0,
    "thumb_2_joint": -1.0,
    "middle_0_joint": -1.0,
    "middle_1_joint": -1.0,
    "index_0_joint": -1.0,
    "index_1_joint": -1.0,
}
FINGER_CLOSING = np.array(
    [_CLOSING_LEFT[j.split("_hand_", 1)[1]] * (1.0 if j.startswith("left_") else -1.0) for j in c.HAND_JOINTS], np.float64
)
"""`(14,)` in `constants.HAND_JOINTS` order."""

_THUMB_BEND = np.array([j.endswith(("thumb_1_joint", "thumb_2_joint")) for j in c.HAND_JOINTS])
WRAP_CLOSING = np.where(_THUMB_BEND, -FINGER_CLOSING, FINGER_CLOSING)
"""`(14,)` the closing of a hand that wraps a part (`wbm.demo.retarget.dex3_wrap`: the straight thumb behind the
part, the fingers around its front): the thumb bends toward the fingers, the anatomical closing, the other sign
from the side grasp's. Measured on mug_pick_place's wrap placement (frame 100 of its plan, the nine thumb and
finger links 0-1.5 cm off the mug): +0.3 rad along it puts them 1.2-2.4 cm into the mug, -0.3 rad takes them
0.7-4.4 cm off it (`FINGER_CLOSING` would take the thumb off it)."""

GRASP_KINDS = ("auto", "face", "wrap")


# ---------------------------------------------------------------------------
# Physical targets -> residual action
# ---------------------------------------------------------------------------


class ResidualActionAdapter:
    """The residual action that makes the env command given actuator targets (the inverse of its composition).

    The env composes an action into actuator targets in `begin_step(state, action) -> (ctrl, info)`.
    At construction the adapter finds, from the Jacobian of that map at a state, which actuator each
    action element drives and in which direction (each element must drive exactly one actuator, and
    no actuator two elements); `action_for` then bisects every element at once inside
    `[-action_bound, action_bound]`. A target outside what the bound reaches gives the bound.

    Args:
      env: the residual env (`begin_step`, `action_size`).
      state: any state of it (a reset), to read the structure of the map.
      action_bound: the largest |action| a policy outputs (FlashSAC: its `action_scale`; the env's
        actions are `action_scale x tanh(u)`).
      iterations: bisection steps (the bracket shrinks by 2^-iterations).
    """

    def __init__(self, env, state, action_bound: float, iterations: int = 40):
        if not action_bound > 0.0:
            raise ValueError(f"ResidualActionAdapter: action_bound is {action_bound}; expected > 0")
        self.env = env
        self.action_bound = float(action_bound)
        A = int(env.action_size)
        compose = lambda s, a: env.begin_step(s, a)[0]  # noqa: E731  (A,) -> (nu,)
        jac = np.asarray(jax.jit(jax.jacfwd(compose, argnums=1))(state, jnp.zeros((A,), jnp.float32)))  # (nu, A)
        driven = np.abs(jac) > 1e-9
        per_action = driven.sum(0)
        if np.any(per_action != 1):
            raise ValueError(
                f"ResidualActionAdapter: action elements {np.flatnonzero(per_action != 1).tolist()} drive "
                f"{per_action[per_action != 1].tolist()} actuators; expected exactly one each"
            )
        per_actuator = driven.sum(1)
        if np.any(per_actuator > 1):
            raise ValueError(f"ResidualActionAdapter: actuators {np.flatnonzero(per_actuator > 1).tolist()} are driven by several action elements")
        self.actuator = np.argmax(driven, 0).astype(np.int32)  # (A,) actuator of each action element
        self.sign = np.sign(jac[self.actuator, np.arange(A)]).astype(np.float32)  # (A,) +1: target grows with the action
        actuator, sign, bound = jnp.asarray(self.actuator), jnp.asarray(self.sign), self.action_bound

        def solve(state, desired):  # desired (nu,) -> action (A,)
            want = sign * desired[actuator]

            def bisect(_, bracket):
                lo, hi = bracket
                mid = 0.5 * (lo + hi)
                below = sign * compose(state, mid)[actuator] < want
                return jnp.where(below, mid, lo), jnp.where(below, hi, mid)

            lo, hi = jax.lax.fori_loop(0, iterations, bisect, (jnp.full((A,), -bound), jnp.full((A,), bound)))
            return 0.5 * (lo + hi)

        self._solve = jax.jit(solve)
        self._compose = jax.jit(compose)

    def action_for(self, state, desired_ctrl) -> np.ndarray:
        """`(A,)` the action within the bound whose targets are nearest `desired_ctrl (nu,)` (per actuator)."""
        return np.asarray(self._solve(state, jnp.asarray(desired_ctrl, jnp.float32)))

    def targets(self, state, action) -> np.ndarray:
        """`(nu,)` the actuator targets the env commands for `action` in `state`."""
        return np.asarray(self._compose(state, jnp.asarray(action, jnp.float32)))


# ---------------------------------------------------------------------------
# The scripted grasp
# ---------------------------------------------------------------------------


@dataclasses.dataclass(frozen=True)
class ScriptedGraspConfig:
    """Gains of `ScriptedGrasp` (module docstring)."""

    ik_joints: tuple[str, ...] = c.ARM_JOINTS
    """Joints the wrist correction moves (the 14 arm joints; add `constants.WAIST_JOINTS` to lean)."""
    ik_gain: float = 0.1
    """Fraction of the damped least-squares step added to the joint offset per control step. 0.3 and 0.6
    diverge (wrists 17-37 cm off within 1 s, with the pelvis even held on the plan): the integral is then
    as fast as the joint servos (10 Hz, damping ratio 2); 0.1 holds the wrists 1-2 cm on the plan there."""
    ik_damping: float = 0.05
    """lambda of the damped least squares (m)."""
    rotation_weight: float = 0.2
    """m per rad: the wrist orientation error's weight against its position error."""
    ik_lead: float = 0.0
    """s: the wrist position error the step corrects is `e + ik_lead (v* - v)` (the plan's wrist velocity minus the
    wrist's): a derivative term against the integral's overshoot. 0: the error alone."""
    feet_weight: float = 0.0
    """> 0: the step also moves the floating base, with both feet held still by tasks of this weight (so leg
    joints can carry the wrists forward, a lean); 0: the base is fixed and only the listed joints move."""
    max_offset: float = 1.0
    """rad: |offset| per joint (the action bound usually clips first)."""
    squeeze_depth: float = 0.03
    """m: the wrist targets' shift toward the object while the hand holds it."""
    approach_clearance: float = 0.0
    """m: the wrist targets' shift away from the object while the hand does not hold it (approach and release
    from the side, like the release's shoulder-yaw opening at a reset)."""
    align_tolerance: float = 0.0
    """m: > 0 holds a hand at the clearance until its palm is within this distance of the plan's palm placement
    relative to the object (measured across the squeeze direction), then lets it squeeze (latched per episode):
    a hand that lags the plan does not close in behind the object and push it away."""
    grasp_shift: tuple[float, float, float] = (0.0, 0.0, 0.0)
    """m, in the object's reference frame: a shift of the plan's wrist targets over the whole episode (moves
    where the palms land on the object; e.g. the Dex3 thumb, which stands 3-5 cm out of the palm face at any
    posture, off the face's back edge so that the palm box lies on the face)."""
    squeeze_ramp_frames: int = 10
    """The demo's contact gate, smoothed over this many frames (a ramp in and out)."""
    finger_squeeze: float = 0.15
    """rad past the reference in each finger's closing direction, under the same gate."""
    grasp: str = "auto"
    """Which closing each hand uses: "face" (`FINGER_CLOSING`: thumb and fingers on one face), "wrap" (`WRAP_CLOSING`:
    the thumb across the part from the fingers), or "auto": per hand from the demo's contacts
    (`wbm.demo.retarget.hand_contact_kinds`: wrap where the human's contact normals face several ways)."""
    action_bound: float = 10.0
    """The largest |action| the env takes: FlashSAC's `action_scale` of the G1 recipe (`g1_flashsac_config`: 10,
    the release's a = 10 tanh(u))."""


def _horizontal_unit(v: np.ndarray) -> np.ndarray:
    v = np.array(v, np.float64)
    v[..., 2] = 0.0
    n = np.linalg.norm(v, axis=-1, keepdims=True)
    return np.where(n > 1e-9, v / np.maximum(n, 1e-9), 0.0)


def _quat_err_world(q_target: np.ndarray, q: np.ndarray) -> np.ndarray:
    """Rotation vector `(3,)` of `q_target q^-1` (world frame), wxyz."""
    err = np.zeros(3)
    qi = np.zeros(4)
    mujoco.mju_negQuat(qi, q)
    dq = np.zeros(4)
    mujoco.mju_mulQuat(dq, np.asarray(q_target, np.float64), qi)
    mujoco.mju_quat2Vel(err, dq, 1.0)
    return err


def _quat_to_matrix(q: np.ndarray) -> np.ndarray:
    mat = np.zeros(9)
    mujoco.mju_quat2Mat(mat, q)
    return mat.reshape(3, 3)


def plan_palm_positions(env) -> np.ndarray:
    """`(T, 2, 3)` the palm centres (`constants.PALM_SITES`) of the plan at each reference frame (world)."""
    m = env.mj_model
    d = mujoco.MjData(m)
    r = env.reference
    sites = [m.site(s).id for s in c.PALM_SITES]
    out = np.zeros((env.num_frames, 2, 3))
    for f in range(env.num_frames):
        d.qpos[:] = m.qpos0
        d.qpos[0:3], d.qpos[3:7] = r.root_pos_w[f], r.root_quat_w[f]
        d.qpos[env.body_qadr] = r.joint_pos[f]
        mujoco.mj_kinematics(m, d)
        out[f] = d.site_xpos[sites]
    return out


def squeeze_gate(contact_mask: np.ndarray, ramp_frames: int) -> np.ndarray:
    """`(T, 2)` in [0, 1]: the demo's hand-object contact per frame (any part, any point), moving-averaged."""
    held = np.any(np.asarray(contact_mask, bool), axis=(2, 3)).astype(np.float64)  # (T, 2)
    if ramp_frames <= 1:
        return held
    kernel = np.ones(ramp_frames) / ramp_frames
    return np.stack([np.convolve(held[:, h], kernel, mode="same") for h in range(held.shape[1])], -1)


def grasp_kinds(env, grasp: str) -> tuple[str, str]:
    """`("face" | "wrap",) * 2`: the closing of each hand (`ScriptedGraspConfig.grasp`); "auto" reads the env's demo
    (`env.cfg.demo`) and takes "face" for a hand that never touches."""
    if grasp not in GRASP_KINDS:
        raise ValueError(f"ScriptedGraspConfig.grasp is {grasp!r}; expected one of {GRASP_KINDS}")
    if grasp != "auto":
        return grasp, grasp

    left, right = hand_contact_kinds(load_demo(env.cfg.demo))
    return left or "face", right or "face"


class ScriptedGrasp:
    """The scripted residual of the module docstring, for one `G1ResidualEnv` in one `MujocoBackend`.

    Call `begin(backend, state)` after each reset, then `act(state) -> action (43,)` every step.
    """

    def __init__(self, env, cfg: ScriptedGraspConfig = ScriptedGraspConfig()):
        self.env = env
        self.cfg = cfg
        m = env.mj_model
        r = env.reference
        self.ik_dof = np.array([m.jnt_dofadr[m.joint(j).id] for j in cfg.ik_joints], np.int64)  # (n,)
        self.feet = np.array([m.body(b).id for b in c.FOOT_BODIES], np.int64)
        self.ik_body = np.array([c.BODY_JOINTS.index(j) for j in cfg.ik_joints], np.int64)  # (n,) into the 29
        self.frames = np.asarray(env.eval_frames(env.episode_steps + 1))  # record i -> reference frame
        gate = squeeze_gate(r.contact_mask, cfg.squeeze_ramp_frames)  # (T, 2)
        obj_rot = np.stack([_quat_to_matrix(q) for q in np.asarray(r.part_quat_w[:, 0], np.float64)])  # (T, 3, 3)
        shift = obj_rot @ np.asarray(cfg.grasp_shift, np.float64)  # (T, 3) world
        plan_palm = plan_palm_positions(env) + shift[:, None]  # (T, 2, 3)
        toward = _horizontal_unit(r.part_pos_w[:, None, 0] - plan_palm)  # (T, 2, 3) palm -> object
        self.toward = toward
        self.gate = gate
        self.plan_palm_from_object = plan_palm - r.part_pos_w[:, None, 0]  # (T, 2, 3) world axes
        self.wrist_plan = np.asarray(r.wrist_pos_w, np.float64) + shift[:, None]  # (T, 2, 3)
        self.wrist_quat = np.asarray(r.wrist_quat_w, np.float64)  # (T, 2, 4)
        self.wrist_plan_vel = np.gradient(self.wrist_plan, 1.0 / float(r.fps), axis=0)  # (T, 2, 3) m/s
        self.finger_ref = np.asarray(r.hand_joint_pos, np.float64)  # (T, 14)
        self._tracker = jax.jit(env.tracker_targets)
        self.backend = None
        self.adapter: ResidualActionAdapter | None = None
        self.offset = np.zeros(len(cfg.ik_joints))
        self.aligned = np.zeros(2, bool)
        self.palm_site = np.array([m.site(s_).id for s_ in c.PALM_SITES], np.int64)
        self.object_body = int(env.part_body[0])
        self.kinds = grasp_kinds(env, cfg.grasp)  # (2,) "face" / "wrap" per hand
        n = len(c.HAND_JOINTS_LEFT)
        self.closing = np.concatenate([(WRAP_CLOSING if k == "wrap" else FINGER_CLOSING)[n * h : n * (h + 1)] for h, k in enumerate(self.kinds)])  # (14,) left hand, then right

    def begin(self, backend, state) -> None:
        """A new episode in `backend` (its model and data are read every step)."""
        self.backend = backend
        if self.adapter is None:
            self.adapter = ResidualActionAdapter(self.env, state, self.cfg.action_bound)
        self.offset = np.zeros(len(self.cfg.ik_joints))
        self.aligned = np.zeros(2, bool) if self.cfg.align_tolerance > 0.0 else np.ones(2, bool)

    def wrist_targets(self, frame: int) -> tuple[np.ndarray, np.ndarray]:
        """`(2, 3)` the wrist targets of `frame` the offset integrates toward (the plan's, or moved away from the
        object by the clearance) and `(2, 3)` the squeeze on top of them (toward the object; not integrated,
        so that a target inside the object presses with the arm's stiffness instead of winding up)."""
        cfg, d = self.cfg, self.backend.data
        if not self.aligned.all():
            palm = d.site_xpos[self.palm_site]  # (2, 3)
            want = d.xpos[self.object_body] + self.plan_palm_from_object[frame]  # the plan's placement on the object as it is
            miss = palm - want
            miss -= np.sum(miss * self.toward[frame], -1, keepdims=True) * self.toward[frame]  # across the squeeze
            self.aligned |= (np.linalg.norm(miss, axis=-1) < cfg.align_tolerance) & (self.gate[frame] > 0.0)
        gate = self.gate[frame] * self.aligned  # (2,)
        toward = self.toward[frame]
        target = self.wrist_plan[frame] - (cfg.approach_clearance * (1.0 - gate))[:, None] * toward
        return target, (cfg.squeeze_depth * gate)[:, None] * toward

    def ik_step(self, frame: int) -> tuple[np.ndarray, np.ndarray]:
        """`(n,)` the damped least-squares joint steps toward the wrist targets of `frame` and `(n,)` of the squeeze,
        from the backend's state."""
        m, d, cfg = self.backend.model, self.backend.data, self.cfg
        base = cfg.feet_weight > 0.0
        cols = np.concatenate([np.arange(6), self.ik_dof]) if base else self.ik_dof  # free-joint dofs first
        rows, errs = [], []
        jacp, jacr = np.zeros((3, m.nv)), np.zeros((3, m.nv))
        target, squeeze = self.wrist_targets(frame)
        for h, body in enumerate(self.env.wrist_body):
            mujoco.mj_jacBody(m, d, jacp, jacr, int(body))
            rows += [jacp[:, cols].copy(), cfg.rotation_weight * jacr[:, cols]]
            e_pos = target[h] - d.xpos[body]
            if cfg.ik_lead > 0.0:
                e_pos = e_pos + cfg.ik_lead * (self.wrist_plan_vel[frame, h] - jacp @ d.qvel)
            errs += [e_pos, cfg.rotation_weight * _quat_err_world(self.wrist_quat[frame, h], d.xquat[body])]
        if base:
            for body in self.feet:
                mujoco.mj_jacBody(m, d, jacp, jacr, int(body))
                rows += [cfg.feet_weight * jacp[:, cols].copy(), cfg.feet_weight * jacr[:, cols]]
                errs += [np.zeros(3), np.zeros(3)]
        J, e = np.concatenate(rows), np.concatenate(errs)  # (12 [+ 12], n [+ 6]), (12 [+ 12],)
        e_squeeze = np.zeros_like(e)
        e_squeeze[0:3], e_squeeze[6:9] = squeeze
        steps = J.T @ np.linalg.solve(J @ J.T + cfg.ik_damping**2 * np.eye(J.shape[0]), np.stack([e, e_squeeze], -1))
        steps = steps[6:] if base else steps
        return steps[:, 0], steps[:, 1]

    def desired_targets(self, state) -> tuple[np.ndarray, np.ndarray]:
        """`(nu,)` physical actuator targets for this step and `(29,)` the tracker's body targets."""
        env = self.env
        frame = int(self.frames[min(int(state.info.step) + 1, len(self.frames) - 1)])
        tracker, _ = self._tracker(state.info.task.tracker_obs)
        tracker = np.asarray(tracker, np.float64)
        step, squeeze = self.ik_step(frame)
        self.offset = np.clip(self.offset + self.cfg.ik_gain * step, -self.cfg.max_offset, self.cfg.max_offset)
        body = tracker.copy()
        body[self.ik_body] += self.offset + squeeze
        desired = np.asarray(self.backend.data.ctrl, np.float64).copy()
        desired[env.body_act] = body
        close = np.repeat(self.gate[frame] * self.aligned, len(c.HAND_JOINTS_LEFT))  # (14,) left hand, then right
        desired[env.hand_act] = self.finger_ref[frame] + self.cfg.finger_squeeze * close * self.closing
        return desired, tracker

    def act(self, state) -> np.ndarray:
        """`(43,)` the residual action of this step (inside the action bound)."""
        desired, tracker = self.desired_targets(state)
        action = self.adapter.action_for(state, desired)
        applied = self.adapter.targets(state, action)
        squeeze = desired[self.env.body_act][self.ik_body] - tracker[self.ik_body] - self.offset
        # Anti-windup: keep of the offset what the bound let through.
        let_through = applied[self.env.body_act][self.ik_body] - tracker[self.ik_body] - squeeze
        self.offset = np.clip(let_through, -self.cfg.max_offset, self.cfg.max_offset)
        return action


# ---------------------------------------------------------------------------
# What a feasibility run shows
# ---------------------------------------------------------------------------


def feasibility_row(env, traj, fps: float | None = None) -> dict[str, Any]:
    """The numbers of one MuJoCo C episode (`wbm.residual.evaluate.EvalTrajectory`, episode 0) against the reference.

    Keys: `max_lift_m` (object height above its start, best frame), `frames_lifted_5cm`, `first_failure_frame`
    (reference frame of the first object failure, 15 cm / 40 deg; None: none) and `first_failure_s`,
    `contacts_left` / `contacts_right` (hand links touching the object, mean over the frames the human holds it),
    `wrist_err_cm` (mean over the episode), `object_err_cm` (mean), `completed` (the paper's rollout success).
    """
    r = env.reference
    fps = float(r.fps) if fps is None else fps
    frames = np.asarray(env.eval_frames(traj.num_frames))  # (T,) record -> reference frame
    pos, quat = traj.part_pos[:1], traj.part_quat[:1]
    pos_err, rot_err = M.object_errors(pos, quat, r.part_pos_w[frames][None], r.part_quat_w[frames][None])
    failed = M.frame_failed(pos_err, rot_err, traj.valid[:1])[0]
    first = int(frames[np.argmax(failed)]) if failed.any() else None
    lift = pos[0, :, 0, 2] - pos[0, 0, 0, 2]  # (T,) the first part (the object's root)
    held = np.any(np.asarray(r.contact_mask, bool), axis=(2, 3))[frames]  # (T, 2) the human holds it
    out: dict[str, Any] = {
        "max_lift_m": float(lift.max()),
        "frames_lifted_5cm": int(np.sum(lift > 0.05)),
        "first_failure_frame": first,
        "first_failure_s": None if first is None else first / fps,
        "wrist_err_cm": 100.0 * float(np.mean(traj.step_metrics["err/wrist_pos"][0, 1:])),
        "object_err_cm": 100.0 * float(np.mean(pos_err)),
        "completed": bool(not failed.any() and traj.num_frames >= env.num_frames),
    }
    if traj.contact_mask is not None:
        links = traj.contact_mask[0].any(axis=2).sum(-1)  # (T, 2, K, L) -> (T, 2): links of each hand touching any part
        for h, side in enumerate(("left", "right")):
            out[f"contacts_{side}"] = float(np.mean(links[held[:, h], h])) if held[:, h].any() else 0.0
    return out
