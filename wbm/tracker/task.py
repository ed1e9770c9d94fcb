"""The whole-body tracking task: the G1 on a floor following a reference frame by frame.

Scene: the G1 + Dex3 (MJX variant) and the floor. Only the sole spheres of
`floor_contact_bodies` can touch the floor: every other body-world pair is
`<exclude>`d, which leaves 8 candidate collision pairs (the cost of MJX grows
with them, `facts/measurements.md`); a fall ends the episode through the
anchor / end-effector terminations before knees or hands would touch.

One control step (50 Hz) with reference frame index `f` (global, see
`wbm.tracker.reference`):

* `control`: `f <- min(f + 1, last frame of the clip)`; body targets
  `q_ref[f] + offset + scale * a` (`scale` = 0.25 effort / kp per joint, mjlab's
  `G1_ACTION_SCALE` rule), hands at their reference; pushes every 1-3 s as a
  generalized force on the root dofs for one control step,
  `M_root @ [dv_w; dw_b] / dt` (the velocity change the root would get if the
  joints were rigid; `M_root` is the free joint's 6x6 mass block at the standing
  pose);
* `evaluate`: rewards against frame `f` (`wbm.tracker.terms`), failure
  terminations, truncation at the clip's last frame, per-step metrics (MPJPE,
  anchor errors, the adaptive-sampling counters);
* `observe`: `wbm.tracker.observations` with frames `f + future_steps`.

Reset: a start (clip, frame) from the curriculum's sampling cdf
(`wbm.tracker.sampling`) or the forced clip, the robot on that reference frame
plus noise, raised so that no sole sphere starts under the floor. The reset's
physics data is computed with kinematics and COM velocities only (the next
`mjx.step` recomputes everything else from qpos/qvel), which makes the
autoreset's reset-every-step much cheaper than a full `mjx.forward`.
"""

from __future__ import annotations

import dataclasses
import functools
import re

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
from mujoco import mjx

from robots.g1_dex3 import constants as c
from robots.g1_dex3.model import qpos_indices, qvel_indices, stand_qpos
from wbm.math import euler_xyz_to_quat, quat_angle_between, quat_mul, quat_rotate_inv
from wbm.sim.env import Applied, EnvError, EnvInfo, Evaluation, InitialState, MjxEnv, PhysicsConfig, SimView
from wbm.sim.randomize import DomainRandomization, RandomizationConfig
from wbm.sim.scene import FLOOR_GEOM, SceneSpec, build_scene, exclude_body_pairs
from wbm.tracker.config import TrackerEnvConfig, validate_env_config
from wbm.tracker.observations import (
    critic_extra_layout,
    critic_extras,
    layout_size,
    policy_layout,
    policy_noise_scale,
    policy_observation,
)
from wbm.tracker.reference import ReferenceTable, window_indices
from wbm.tracker.sampling import BIN_METRIC, FAILED_METRIC, build_bins, initial_sampling_state, sample_start
from wbm.tracker.terms import FeetState, tracking_kernels, tracking_penalties, tracking_terminations, weighted_terms

Array = jax.Array


@jax.tree_util.register_dataclass
@dataclasses.dataclass(frozen=True)
class TrackerInfo:
    """The task's part of `EnvInfo` (unbatched).

    Attributes:
      clip: `()` int32 clip being tracked.
      frame: `()` int32 global frame of the reference the current state should match.
      prev_action: `(29,)` the action before the last one (the base's `last_action` is
        already the current action when `evaluate` runs).
      push_countdown: `()` int32 control steps until the next push.
      push_qfrc: `(6,)` generalized force on the root dofs during this control step.
    """

    clip: Array
    frame: Array
    prev_action: Array
    push_countdown: Array
    push_qfrc: Array


def tracker_scene(cfg: TrackerEnvConfig) -> mujoco.MjSpec:
    """G1 + floor with every robot-world pair excluded except those of `floor_contact_bodies`."""
    spec = build_scene(SceneSpec(robot="g1_dex3"), "mjx")
    keep = "|".join(re.escape(b) for b in cfg.floor_contact_bodies)
    exclude_body_pairs(spec, ((r"^world$", rf"^(?!({keep})$)"),))
    return spec


def action_scale(cfg: TrackerEnvConfig) -> np.ndarray:
    """`(29,)` rad per unit action: factor x effort limit / kp (BODY_JOINTS order)."""
    return np.array(
        [cfg.action_scale_factor * c.JOINT_GAINS[j].effort_limit / c.JOINT_GAINS[j].kp for j in c.BODY_JOINTS],
        np.float32,
    )


def default_joint_pos() -> np.ndarray:
    """`(29,)` the standing keyframe's body joints: the default pose of observations."""
    return np.array([c.STAND_JOINT_POS.get(j, 0.0) for j in c.BODY_JOINTS], np.float32)


class TrackingEnv(MjxEnv):
    """The MJX tracking task over a `ReferenceTable` (see the module docstring).

    Args:
      table: the reference clips (training: the library's train split).
      cfg: the task config (`eval_env_config(cfg)` for evaluation).
    """

    def __init__(self, table: ReferenceTable, cfg: TrackerEnvConfig):
        validate_env_config(cfg)
        if abs(table.fps - cfg.fps) > 1e-6:
            raise EnvError(f"TrackingEnv: the reference table is at {table.fps:g} Hz, the task runs at {cfg.fps:g} Hz")
        if tuple(table.body_names) != tuple(cfg.tracked_bodies):
            raise EnvError(f"TrackingEnv: the table's bodies {table.body_names} differ from cfg.tracked_bodies")
        model = tracker_scene(cfg).compile()
        physics = PhysicsConfig(
            substeps=cfg.physics.substeps,
            timestep=cfg.physics.timestep,
            solver=cfg.physics.solver,
            iterations=cfg.physics.iterations,
            ls_iterations=cfg.physics.ls_iterations,
        )
        randomization = None
        contact_geoms = [
            model.geom(g).name
            for b in cfg.floor_contact_bodies
            for g in range(model.body_geomadr[model.body(b).id], model.body_geomadr[model.body(b).id] + model.body_geomnum[model.body(b).id])
            if model.geom_contype[g] or model.geom_conaffinity[g]
        ]
        r = cfg.randomization
        if r.enabled:
            randomization = DomainRandomization.create(
                model,
                RandomizationConfig(
                    friction_range=r.friction_range,
                    friction_per_geom=False,
                    mass_scale_range=r.torso_mass_scale,
                    com_shift=r.torso_com_shift,
                    kp_scale_range=None,
                    kd_scale_range=None,
                    joint_offset=r.joint_offset,
                ),
                geoms=tuple(contact_geoms) + (FLOOR_GEOM,),
                bodies=(c.ANCHOR_BODY,),
            )
        super().__init__(model, physics, action_size=c.NUM_BODY_JOINTS, episode_steps=cfg.episode_steps, randomization=randomization)
        m = self.mj_model
        self.cfg = cfg
        self.table = table
        if m.jnt_qposadr[m.joint(c.FREE_JOINT).id] != 0 or m.jnt_dofadr[m.joint(c.FREE_JOINT).id] != 0:
            raise EnvError("TrackingEnv: the G1 free joint must come first in qpos/qvel")
        self.body_qadr = qpos_indices(m, c.BODY_JOINTS)
        self.hand_qadr = qpos_indices(m, c.HAND_JOINTS)
        self.body_dadr = qvel_indices(m, c.BODY_JOINTS)
        self.hand_dadr = qvel_indices(m, c.HAND_JOINTS)
        self.body_act = np.array([m.actuator(j).id for j in c.BODY_JOINTS])
        self.hand_act = np.array([m.actuator(j).id for j in c.HAND_JOINTS])
        self.tracked_ids = np.array([m.body(b).id for b in cfg.tracked_bodies])
        self.anchor_index = cfg.tracked_bodies.index(cfg.anchor_body)
        self.root_index = cfg.tracked_bodies.index(c.ROOT_BODY)
        self.robot_body_id = m.body(c.ROOT_BODY).id  # the free body: its subtree COM is the whole robot's
        self.ee_index = np.array([cfg.tracked_bodies.index(b) for b in cfg.terminations.end_effector_bodies])
        self.wrist_index = np.array([cfg.tracked_bodies.index(b) for b in c.WRIST_BODIES])
        self.sole_geoms = np.array([m.geom(g).id for g in contact_geoms])
        self.sole_radius = np.asarray(m.geom_size[self.sole_geoms, 0], np.float32)
        # The feet and their sole spheres for the foot-slip penalty: (F,) tracked-body indices, (F, P, 3) sphere
        # centres in each foot's frame, (F, P) radii.
        self.foot_index = np.array([cfg.tracked_bodies.index(b) for b in c.FOOT_BODIES])
        foot_soles = [[g for g in self.sole_geoms if m.geom_bodyid[g] == m.body(b).id] for b in c.FOOT_BODIES]
        if len({len(g) for g in foot_soles}) != 1 or not foot_soles[0]:
            counts = [len(g) for g in foot_soles]
            raise EnvError(f"TrackingEnv: every foot needs the same number of sole spheres, got {counts}")
        self.foot_sole_points = np.asarray([m.geom_pos[g] for g in foot_soles], np.float32)
        self.foot_sole_radius = np.asarray([m.geom_size[g, 0] for g in foot_soles], np.float32)
        self.default_joint_pos = default_joint_pos()
        self.action_scale = action_scale(cfg)
        lo, hi = m.jnt_range[[m.joint(j).id for j in c.BODY_JOINTS]].T
        mid, half = 0.5 * (lo + hi), 0.5 * (hi - lo) * cfg.rewards.soft_limit_factor
        self.soft_lower, self.soft_upper = (mid - half).astype(np.float32), (mid + half).astype(np.float32)
        data = mujoco.MjData(m)
        data.qpos[:] = stand_qpos(m)
        mujoco.mj_forward(m, data)
        full = np.zeros((m.nv, m.nv))
        mujoco.mj_fullM(m, data, full)
        self.root_mass_matrix = full[:6, :6].astype(np.float32)  # free-joint block at the standing pose
        self.qpos0 = np.asarray(m.qpos0, np.float32)
        self.clip_start = table.clip_start
        self.clip_last = table.clip_last()
        self.bins = build_bins(table, cfg.sampling)
        self.policy_layout = policy_layout(len(cfg.future_steps))
        self.critic_layout = self.policy_layout + critic_extra_layout(len(cfg.tracked_bodies))
        n = cfg.obs_noise
        self.obs_noise_scale = policy_noise_scale(
            self.policy_layout,
            {
                "gravity_b": n.gravity,
                "base_ang_vel_b": n.ang_vel,
                "joint_pos": n.joint_pos,
                "joint_vel": n.joint_vel,
                "ref_anchor_pos_b": n.anchor_pos,
                "ref_anchor_rot6d_b": n.anchor_ori,
            },
        )
        self._curriculum0 = {k: np.asarray(v) for k, v in initial_sampling_state(self.bins, cfg.sampling).items()}
        # The reference frames as device constants (gathered per env, never transformed whole).
        self.ref = {k: jnp.asarray(v) for k, v in table.frames.items()}

    # ---- sizes ------------------------------------------------------------------

    @property
    def policy_obs_size(self) -> int:
        return layout_size(self.policy_layout)

    @property
    def critic_obs_size(self) -> int:
        return layout_size(self.critic_layout)

    # ---- hooks ------------------------------------------------------------------

    def default_curriculum(self):
        return {k: jnp.asarray(v) for k, v in self._curriculum0.items()}

    def make_data(self, model, qpos, qvel, ctrl):
        """Reset data with positions and velocities only: kinematics, COM frames, `cvel`.

        Everything observe/evaluate read is set; `mjx.step` recomputes the rest from
        qpos, qvel and ctrl, so skipping collision and the solver here changes nothing.
        """
        d = self._data_template.replace(
            qpos=jnp.asarray(qpos, jnp.float32), qvel=jnp.asarray(qvel, jnp.float32), ctrl=jnp.asarray(ctrl, jnp.float32)
        )
        d = mjx.kinematics(model, d)
        d = mjx.com_pos(model, d)
        return mjx.com_vel(model, d)

    def _uniform(self, key, half):
        half = jnp.asarray(half, jnp.float32)
        return jax.random.uniform(key, jnp.shape(half), minval=-half, maxval=half)

    def _push_interval(self, key) -> Array:
        lo, hi = self.cfg.push.interval_s
        steps = jax.random.uniform(key, minval=lo, maxval=hi) / self.ctrl_dt
        return jnp.maximum(jnp.round(steps), 1).astype(jnp.int32)

    def initial_state(self, key, curriculum) -> InitialState:
        cfg = self.cfg.reset
        ks = jax.random.split(key, 8)
        clip, frame = sample_start(self.bins, curriculum["sampling_cdf"], ks[0])
        forced = curriculum["forced_clip"]
        clip = jnp.where(forced >= 0, forced, clip).astype(jnp.int32)
        frame = jnp.where(forced >= 0, jnp.asarray(self.clip_start)[clip], frame).astype(jnp.int32)
        R = self.ref
        root_pos = R["root_pos_w"][frame] + self._uniform(ks[1], cfg.pos_noise)
        root_quat = quat_mul(euler_xyz_to_quat(self._uniform(ks[2], cfg.rot_noise)), R["root_quat_w"][frame])
        joints = R["joint_pos"][frame] + self._uniform(ks[3], jnp.full((c.NUM_BODY_JOINTS,), cfg.joint_pos_noise))
        joints = jnp.clip(joints, self.soft_lower, self.soft_upper)
        qpos = (
            jnp.asarray(self.qpos0)
            .at[0:3].set(root_pos)
            .at[3:7].set(root_quat)
            .at[self.body_qadr].set(joints)
            .at[self.hand_qadr].set(R["hand_joint_pos"][frame])
        )
        lin = R["root_lin_vel_w"][frame] + self._uniform(ks[4], cfg.lin_vel_noise)
        ang_b = R["root_ang_vel_b"][frame] + quat_rotate_inv(root_quat, self._uniform(ks[5], cfg.ang_vel_noise))
        qvel = (
            jnp.zeros((self.mj_model.nv,), jnp.float32)
            .at[0:3].set(lin)
            .at[3:6].set(ang_b)
            .at[self.body_dadr].set(R["joint_vel"][frame])
            .at[self.hand_dadr].set(R["hand_joint_vel"][frame])
        )
        if cfg.lift_to_floor:
            d = mjx.kinematics(self.model, self._data_template.replace(qpos=qpos))
            lowest = jnp.min(d.geom_xpos[self.sole_geoms, 2] - self.sole_radius)
            qpos = qpos.at[2].add(jnp.maximum(0.0, -lowest))
        ctrl = (
            jnp.zeros((self.mj_model.nu,), jnp.float32)
            .at[self.body_act].set(R["joint_pos"][frame])
            .at[self.hand_act].set(R["hand_joint_pos"][frame])
        )
        task = TrackerInfo(
            clip=clip,
            frame=frame,
            prev_action=jnp.zeros((c.NUM_BODY_JOINTS,), jnp.float32),
            push_countdown=self._push_interval(ks[6]),
            push_qfrc=jnp.zeros((6,), jnp.float32),
        )
        return InitialState(qpos=qpos, qvel=qvel, ctrl=ctrl, task=task)

    def _joint_offset(self, info: EnvInfo):
        if info.params is None:
            return jnp.zeros((c.NUM_BODY_JOINTS,), jnp.float32), jnp.zeros((c.NUM_HAND_JOINTS,), jnp.float32)
        return info.params.joint_offset[self.body_act], info.params.joint_offset[self.hand_act]

    def control(self, info: EnvInfo, action, curriculum, key):
        task = info.task
        frame = jnp.minimum(task.frame + 1, jnp.asarray(self.clip_last)[task.clip]).astype(jnp.int32)
        body_offset, hand_offset = self._joint_offset(info)
        R = self.ref
        body_target = R["joint_pos"][frame] + body_offset + jnp.asarray(self.action_scale) * action
        ctrl = (
            jnp.zeros((self.mj_model.nu,), jnp.float32)
            .at[self.body_act].set(body_target)
            .at[self.hand_act].set(R["hand_joint_pos"][frame] + hand_offset)
        )
        countdown = task.push_countdown - 1
        push_qfrc = jnp.zeros((6,), jnp.float32)
        if self.cfg.push.enabled:
            k_lin, k_ang, k_next = jax.random.split(key, 3)
            dv = jnp.concatenate([self._uniform(k_lin, self.cfg.push.lin_vel), self._uniform(k_ang, self.cfg.push.ang_vel)])
            fire = countdown <= 0
            push_qfrc = jnp.where(fire, jnp.asarray(self.root_mass_matrix) @ dv / self.ctrl_dt, push_qfrc)
            countdown = jnp.where(fire, self._push_interval(k_next), countdown)
        task = dataclasses.replace(
            task, frame=frame, prev_action=info.last_action, push_countdown=countdown.astype(jnp.int32), push_qfrc=push_qfrc
        )
        return ctrl, dataclasses.replace(info, task=task)

    def substep_control(self, sub, ctrl, info: EnvInfo, curriculum) -> Applied:
        return Applied(
            ctrl=ctrl,
            xfrc_applied=jnp.zeros((self.mj_model.nbody, 6), jnp.float32),
            qfrc_applied=jnp.zeros((self.mj_model.nv,), jnp.float32).at[0:6].set(info.task.push_qfrc),
        )

    def _robot(self, view: SimView):
        ids = self.tracked_ids
        return {
            "root_quat_w": view.qpos[3:7],
            "root_lin_vel_w": view.qvel[0:3],
            "root_ang_vel_b": view.qvel[3:6],
            "joint_pos": view.qpos[self.body_qadr],
            "joint_vel": view.qvel[self.body_dadr],
            "body_pos_w": view.xpos[ids],
            "body_quat_w": view.xquat[ids],
            "body_lin_vel_w": view.body_linvel_w[ids],
            "body_ang_vel_w": view.body_angvel_w[ids],
        }

    def observe(self, view: SimView, info: EnvInfo, curriculum):
        task = info.task
        a = self.anchor_index
        robot = self._robot(view)
        R = self.ref
        idx = window_indices(task.frame, jnp.asarray(self.clip_last)[task.clip], self.cfg.future_steps)  # (K,)
        body_offset, _ = self._joint_offset(info)
        policy = policy_observation(
            robot["root_quat_w"],
            robot["root_ang_vel_b"],
            robot["joint_pos"],
            robot["joint_vel"],
            info.last_action,
            robot["body_pos_w"][a],
            robot["body_quat_w"][a],
            R["joint_pos"][idx],
            R["body_pos_w"][idx, a],
            R["body_quat_w"][idx, a],
            self.default_joint_pos,
            body_offset,
        )
        nxt = idx[0]
        extras = critic_extras(
            robot["body_pos_w"][a],
            robot["body_quat_w"][a],
            robot["body_pos_w"],
            robot["body_quat_w"],
            robot["root_quat_w"],
            robot["root_lin_vel_w"],
            R["joint_vel"][nxt],
            R["body_lin_vel_w"][nxt, a],
            R["body_ang_vel_w"][nxt, a],
            R["body_pos_w"][task.frame, a],
            R["body_quat_w"][task.frame, a],
            R["body_pos_w"][task.frame],
        )
        critic = jnp.concatenate([policy, extras])
        if self.cfg.obs_noise.enabled:
            noise = jax.random.uniform(jax.random.fold_in(info.rng, 1), policy.shape, minval=-1.0, maxval=1.0)
            policy = policy + noise * jnp.asarray(self.obs_noise_scale)
        return {"policy": policy, "critic": critic}

    def evaluate(self, view: SimView, info: EnvInfo, action, curriculum) -> Evaluation:
        task = info.task
        f, a = task.frame, self.anchor_index
        robot = self._robot(view)
        R = self.ref
        ref_pos, ref_quat = R["body_pos_w"][f], R["body_quat_w"][f]  # (L, 3), (L, 4)
        raw = tracking_kernels(
            self.cfg.rewards,
            robot["body_pos_w"][a],
            robot["body_quat_w"][a],
            ref_pos[a],
            ref_quat[a],
            robot["body_pos_w"],
            robot["body_quat_w"],
            robot["body_lin_vel_w"],
            robot["body_ang_vel_w"],
            ref_pos,
            ref_quat,
            R["body_lin_vel_w"][f],
            R["body_ang_vel_w"][f],
            self.foot_index,
            self.wrist_index,
            view.subtree_com[self.robot_body_id],
            R["com_pos_w"][f],
        )
        feet = FeetState(
            robot["body_pos_w"][self.foot_index],
            robot["body_quat_w"][self.foot_index],
            robot["body_lin_vel_w"][self.foot_index],
            jnp.asarray(self.foot_sole_points),
            jnp.asarray(self.foot_sole_radius),
        )
        raw.update(
            tracking_penalties(
                self.cfg.rewards, action, task.prev_action, robot["joint_pos"], self.soft_lower, self.soft_upper, feet
            )
        )
        terms = weighted_terms(self.cfg.rewards, raw, self.ctrl_dt)
        flags = tracking_terminations(
            self.cfg.terminations,
            robot["body_pos_w"][a],
            robot["body_quat_w"][a],
            ref_pos[a],
            ref_quat[a],
            robot["body_pos_w"][self.ee_index, 2],
            ref_pos[self.ee_index, 2],
        )
        terminated = functools.reduce(jnp.logical_or, flags.values())
        truncated = f >= jnp.asarray(self.clip_last)[task.clip]
        p, pr = robot["body_pos_w"], ref_pos
        r = self.root_index
        local = (p - p[r]) - (pr - pr[r])
        metrics = {
            "mpjpe_global_mm": 1000.0 * jnp.mean(jnp.linalg.norm(p - pr, axis=-1)),
            "mpjpe_local_mm": 1000.0 * jnp.mean(jnp.linalg.norm(local, axis=-1)),
            "anchor_pos_err_m": jnp.linalg.norm(p[a] - pr[a]),
            # What manipulation on top of the tracker needs: the hands where the plan put them, world frame.
            "wrist_err_global_mm": 1000.0 * jnp.mean(jnp.linalg.norm(p[self.wrist_index] - pr[self.wrist_index], axis=-1)),
            "anchor_ori_err_rad": quat_angle_between(robot["body_quat_w"][a], ref_quat[a]),
            "joint_pos_err_rad": jnp.mean(jnp.abs(robot["joint_pos"] - R["joint_pos"][f])),
            **{f"termination/{k}": v.astype(jnp.float32) for k, v in flags.items()},
            **{f"kernel/{k}": raw[k] for k in ("anchor_pos", "body_pos", "body_ori")},
            BIN_METRIC: (jnp.asarray(self.bins.frame_bin)[f] + 1).astype(jnp.float32),
            FAILED_METRIC: terminated.astype(jnp.float32),
        }
        reward = sum(terms.values())
        return Evaluation(reward=reward, terms=terms, terminated=terminated, truncated=truncated, info=info, metrics=metrics)

    # ---- host-side helpers --------------------------------------------------------

    def forced_curriculum(self, clip: int) -> dict[str, Array]:
        """The default curriculum with `forced_clip = clip`: a reset starts that clip at frame 0."""
        if not 0 <= clip < self.table.num_clips:
            raise EnvError(f"forced_curriculum: clip {clip} is not in [0, {self.table.num_clips})")
        cur = self.default_curriculum()
        cur["forced_clip"] = jnp.asarray(clip, jnp.int32)
        return cur

    def reference_qpos(self, clip: int) -> np.ndarray:
        """`(T, nq)` MuJoCo qpos of the clip's reference frames (for rollouts and viewers)."""
        sl = self.table.clip_slice(clip)
        fr = self.table.frames
        q = np.tile(np.asarray(self.mj_model.qpos0, np.float64), (sl.stop - sl.start, 1))
        q[:, 0:3] = fr["root_pos_w"][sl]
        q[:, 3:7] = fr["root_quat_w"][sl]
        q[:, self.body_qadr] = fr["joint_pos"][sl]
        q[:, self.hand_qadr] = fr["hand_joint_pos"][sl]
        return q

    def reference_qvel(self, clip: int) -> np.ndarray:
        """`(T, nv)` MuJoCo qvel of the clip's reference frames (free joint: world linear, body angular)."""
        sl = self.table.clip_slice(clip)
        fr = self.table.frames
        v = np.zeros((sl.stop - sl.start, self.mj_model.nv))
        v[:, 0:3] = fr["root_lin_vel_w"][sl]
        v[:, 3:6] = fr["root_ang_vel_b"][sl]
        v[:, self.body_dadr] = fr["joint_vel"][sl]
        v[:, self.hand_dadr] = fr["hand_joint_vel"][sl]
        return v
