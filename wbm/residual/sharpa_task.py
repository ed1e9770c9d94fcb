"""The bimanual Sharpa residual task: track a demo's objects by correcting the retargeted hands.

Scene: `robots.sharpa` bimanual hands on floating wrists, the demo's objects
and a table at the demo's `table_height` (`wbm.sim.scene`), which the objects
collide with as a plane at its top (`table_collision`: MJX's box-box contacts
made the box table hold a tilted box 4x as hard as MuJoCo C, and let a box
pressed through the slab fly off). Hand-floor pairs
are excluded (the hands never reach the floor), and so are hand-table pairs
unless `hand_table_collision` (the retargeted references press the hands
into the table by up to 2.8 cm, lid_open_close; the pairs would double MJX's
candidate pairs, 48 -> 94 for box_lift). Under the plane table the
object-floor pairs are excluded too (nothing resting on an edgeless plane
reaches the floor; `object_floor_collision`). With `hand_self_collision` (the
default, as the release) the hands collide with each other through 49 explicit
pairs (palm capsules and fingertips) and neighbouring fingers through their
middle phalanges (2 x 5; `inter_finger_collision`), not their fingertips
(2 x 15 more with `inter_finger_tip_collision`: measured to touch in 3 of 3,863
noisy training states; `robots.sharpa.model.add_self_collision_pairs`). box_lift:
106 candidate pairs (137 with every switch as the shipped policy trained).
The reference is played at `playback_speed` (release 0.5x: `wbm.residual.reference`).

Control (20 Hz, 5 substeps of 10 ms; facts "Actions, control, termination"):
the raw action `a (56,)` is smoothed (`s = 0.3 s_prev + 0.7 a`, the release's
`filter_residual`: under one step of lag), scaled and
clipped into residuals over the reference at the frame being approached,
`f = start + step + 1`:

| action slice | meaning | scale | clip |
|---|---|---|---|
| `[0:3]`, `[6:9]` | left / right wrist position (world) | 0.05 m | 0.2 m |
| `[3:6]`, `[9:12]` | left / right wrist rotation vector (world, left-multiplied) | 0.15 rad | 1.0 rad (norm) |
| `[12:34]`, `[34:56]` | left / right finger joints | 0.15 rad | 1.0 rad |

The wrist targets go to the force/torque controller `wbm.sim.wrist.wrist_ctrl`,
evaluated at **every substep** (holding one wrench for 5 substeps diverges);
finger targets are the position servos' ctrl. The virtual object controller
(`wbm.sim.voc`, release gains) pulls each object root and hinge toward the
reference at frame `f` with the curriculum's scale (1.0 during the 20 steps
after a reset); perturbation wrenches are drawn from the human's wrench
matrix at frame `f` (`wbm.sim.perturb.wrench_matrix_sampler`).

Observation "policy" (all in each hand's wrist frame unless noted; H = 2
hands, K parts, A hinges, L = 22 contact links):

| block | size |
|---|---|
| wrist pose delta to the next reference frame (position, rotation vector) | 2 x 6 |
| wrist linear / angular velocity | 2 x 6 |
| gravity direction | 2 x 3 |
| finger joint positions, velocities, delta to the next reference | 3 x 44 |
| object parts: position in each wrist frame, orientation (6-D) and velocity (world), pose delta to the next reference (world) | K x 24 |
| hinge angles and their delta to the next reference | 2 A |
| action history: the smoothed action (the residual in effect) | 56 |
| contacts per hand and link: position and force direction (normal into the object) in the wrist frame, mask | 2 x 22 x 7 |
| phase: frame / (T - 1) | 1 |

"critic" adds the VOC scale actually applied, the warm-up fraction, the
normal contact force per link and the unweighted contact terms.

Rewards (weights in the curriculum, `config.RewardWeights`): the object task
(6 keypoints at +-1 m per part, Laplacian kernel, weight 20 as the release),
object part position and orientation (Gaussian kernels) and the relative pose
of object pairs gated by the demo's interaction mask (both weight 0 by
default), imitation of the wrists and fingers (0.25 + 0.25), the contact
terms (`cws`, `missed`, `unintended`, `force_closure`, `position`, all
computed for every variant), action rate, action, termination; each is
logged weighted (`reward/<term>`) and raw (`term/<term>`, what an off-policy
replay re-weights). Terminations:
a wrist > 0.15 m from its reference, a part > 0.10 m or > 0.5 rad; the end of
the reference truncates. With the curriculum's `eval_mode` set, episodes
start at frame 0 with the reference fingers, the VOC and perturbations are
off and only a non-finite state ends an episode (metrics decide failure).
"""

from __future__ import annotations

import dataclasses
import re
from typing import Any

import jax
import jax.numpy as jnp
import mujoco
import numpy as np

from robots.sharpa import constants as sc
from robots.sharpa import model as sharpa_model
from wbm.math import quat_conj, quat_from_rotvec, quat_mul, quat_rotate, quat_rotate_inv, quat_to_rotvec
from wbm.residual.config import (
    CONTACT_TERMS,
    TERM_NAMES,
    SharpaResidualConfig,
)
from wbm.residual.curriculum import evaluation_curriculum, task_curriculum
from wbm.residual.reference import SharpaReference, load_sharpa_reference
from wbm.rewards.tracking import (
    action_l2,
    action_rate_l2,
    joint_pos_exp,
    object_keypoint_laplace,
    object_pos_exp,
    object_rot_exp,
    pos_error,
    relative_pose_exp,
    rot_error,
    wrist_pos_exp,
    wrist_rot_exp,
)
from wbm.residual.terms import contact_reward_terms, contacts_in_frame, robot_support, rotation_6d, weighted_terms
from wbm.rewards.wrench import primitive_wrenches
from wbm.sim.contacts import ContactReadout, scene_contact_layout
from wbm.sim.env import Applied, EnvInfo, Evaluation, InitialState, MjxEnv, PhysicsConfig, SimView, SubstepView
from wbm.sim.perturb import PerturbConfig, PerturbState, perturb_init, perturb_update, perturb_xfrc, wrench_matrix_sampler
from wbm.sim.scene import SceneSpec, build_scene, exclude_body_pairs, part_body_name
from wbm.sim.voc import VocTarget, effective_scale, scene_voc_layout, sharpa_voc_config, voc_forces
from wbm.sim.wrist import build_wrist_layout, wrist_ctrl

Array = jax.Array

CONTROL_HZ = sc.CONTROL_HZ
NUM_HANDS = 2
NUM_FINGER_JOINTS = sc.NUM_HAND_JOINTS  # 22 per hand
ACTION_SIZE = NUM_HANDS * 6 + NUM_HANDS * NUM_FINGER_JOINTS  # 56
CONTACT_FORCE_SCALE = 20.0  # N: critic sees tanh(force / 20 N)


def action_layout() -> dict[str, tuple[int, int]]:
    """Name -> [start, end) of each action slice (the table of the module docstring)."""
    return {
        "left_wrist_pos": (0, 3),
        "left_wrist_rot": (3, 6),
        "right_wrist_pos": (6, 9),
        "right_wrist_rot": (9, 12),
        "left_fingers": (12, 34),
        "right_fingers": (34, 56),
    }


# ---------------------------------------------------------------------------
# Pure kernels (also used by tests and the evaluation; the contact terms are `wbm.residual.terms`)
# ---------------------------------------------------------------------------

def residual_targets(cfg: SharpaResidualConfig, smoothed) -> tuple[Array, Array, Array]:
    """Scaled, clipped residuals from the smoothed action `(56,)`.

    Returns:
      pos `(2, 3)` m, rotvec `(2, 3)` rad (norm clipped), fingers `(2, 22)` rad.
    """
    s = jnp.asarray(smoothed)
    wrist = s[:12].reshape(NUM_HANDS, 6)
    pos = jnp.clip(cfg.wrist_pos_scale * wrist[:, :3], -cfg.wrist_pos_clip, cfg.wrist_pos_clip)
    rot = cfg.wrist_rot_scale * wrist[:, 3:]
    norm = jnp.linalg.norm(rot, axis=-1, keepdims=True)
    rot = rot * jnp.minimum(1.0, cfg.wrist_rot_clip / jnp.maximum(norm, 1e-9))
    fingers = jnp.clip(cfg.finger_scale * s[12:].reshape(NUM_HANDS, NUM_FINGER_JOINTS), -cfg.finger_clip, cfg.finger_clip)
    return pos, rot, fingers


# ---------------------------------------------------------------------------
# Per-env task state
# ---------------------------------------------------------------------------


@jax.tree_util.register_dataclass
@dataclasses.dataclass(frozen=True)
class SharpaTaskInfo:
    """The task's part of `EnvInfo` (unbatched).

    Attributes:
      start_frame: `()` int32 reference frame of the reset; the state after
        `EnvInfo.step` control steps is at frame `start_frame + step`.
      smoothed: `(56,)` EMA of the raw actions (the residual in effect, unscaled).
      prev_action: `(56,)` raw action of the step before the current one (the
        base class overwrites `EnvInfo.last_action` before `evaluate`).
      wrist_target: `(2, 7)` wrist targets of the running control step (position, wxyz).
      voc_scale: `()` VOC scale applied during the running control step.
      perturb: the perturbation wrench per part.
      contact: `(5,)` unweighted contact terms of the last step (`CONTACT_TERMS` order), for the critic.
    """

    start_frame: Array
    smoothed: Array
    prev_action: Array
    wrist_target: Array
    voc_scale: Array
    perturb: PerturbState
    contact: Array


# ---------------------------------------------------------------------------
# Scene
# ---------------------------------------------------------------------------




def robot_body_regex() -> str:
    """A regex matching exactly the bimanual Sharpa's bodies (never an object part)."""
    names = [b.name for b in sharpa_model.build_bimanual_spec().bodies if b.name and b.name != "world"]
    return "^(" + "|".join(re.escape(n) for n in names) + ")$"


def collision_spec(
    scene: SceneSpec,
    hand_table_collision: bool,
    hand_self_collision: bool = True,
    inter_finger_collision: bool = True,
    object_floor_collision: bool = True,
    inter_finger_tip_collision: bool = True,
) -> mujoco.MjSpec:
    """The MJX spec of the scene with the pairs of the module docstring (uncompiled: benchmarks add numerics):
    hand-floor (and unless asked, hand-table) pairs excluded, object-floor pairs too under a "plane" table unless
    `object_floor_collision`, and if asked the hand-hand and (with `inter_finger_collision`) the inter-finger
    pairs of `robots.sharpa.model.add_self_collision_pairs`, their fingertips with `inter_finger_tip_collision`.
    The defaults prune nothing beyond the fixed rules; the task's config holds the measured choices."""
    mspec = build_scene(scene, "mjx")
    robot = robot_body_regex()
    rules = [(robot, r"^world$")]
    if not hand_table_collision:
        rules.append((robot, r"^table$"))
    if not object_floor_collision and scene.table is not None and scene.table.collision == "plane" and scene.objects:
        # The plane has no edge and no far side: nothing that collides with it ever reaches the floor below, so
        # the object-floor pairs (box_lift: 1 pair, 4 MJX contact slots, 16 rows) can never touch.
        parts = [part_body_name(o, p) for o in scene.objects for p in o.parts]
        rules.append(("^(" + "|".join(re.escape(n) for n in parts) + ")$", r"^world$"))
    exclude_body_pairs(mspec, tuple(rules))
    if hand_self_collision:
        sharpa_model.add_self_collision_pairs(mspec, True, inter_finger_collision, inter_finger_tip_collision)
    return mspec


def build_model(scene: SceneSpec, *switches: bool, **named_switches: bool) -> mujoco.MjModel:
    """The task's MJX model: `collision_spec` with the same arguments, compiled."""
    return collision_spec(scene, *switches, **named_switches).compile()


def task_scene(reference: SharpaReference, cfg: SharpaResidualConfig) -> SceneSpec:
    """The scene of the task: the reference's objects and table, the table colliding as `cfg.table_collision`."""
    scene = reference.scene_spec("sharpa_bimanual")
    if scene.table is None:
        return scene
    return dataclasses.replace(scene, table=dataclasses.replace(scene.table, collision=cfg.table_collision))


def physics_config(cfg: SharpaResidualConfig) -> PhysicsConfig:
    """Substeps and solver settings of the task (timestep, integrator, cone, impratio are the robot model's)."""
    return PhysicsConfig(
        substeps=cfg.substeps, solver=cfg.solver, iterations=cfg.iterations, ls_iterations=cfg.ls_iterations
    )


# ---------------------------------------------------------------------------
# The env
# ---------------------------------------------------------------------------


class SharpaResidualEnv(MjxEnv):
    """Bimanual Sharpa residual task of one demo (see the module docstring).

    Args:
      cfg: the task config.
      reference: the demo on the control grid (default: loaded from `cfg.demo`).
      physics: overrides `physics_config(cfg)` (benchmarks, tests).
    """

    reward_terms = TERM_NAMES
    """reward = sum_k curriculum["w/<k>"] x metrics["term/<k>"] (FlashSAC's replay stores the raw terms)."""

    def __init__(self, cfg: SharpaResidualConfig, reference: SharpaReference | None = None, physics: PhysicsConfig | None = None):
        if reference is None:
            reference = load_sharpa_reference(
                cfg.demo,
                CONTROL_HZ,
                playback_speed=cfg.playback_speed,
                num_directions=cfg.num_directions,
                mu=cfg.cone_mu,
                num_edges=cfg.cone_edges,
                basis_seed=cfg.basis_seed,
            )
        if abs(reference.fps - CONTROL_HZ) > 1e-6:
            raise ValueError(f"SharpaResidualEnv: the reference is at {reference.fps} fps, expected the control rate {CONTROL_HZ}")
        if abs(reference.playback_speed - cfg.playback_speed) > 1e-9:
            raise ValueError(
                f"SharpaResidualEnv: the reference of {cfg.demo} plays at {reference.playback_speed}x, the config asks for "
                f"playback_speed {cfg.playback_speed}"
            )
        scene = task_scene(reference, cfg)
        model = build_model(
            scene, cfg.hand_table_collision, cfg.hand_self_collision, cfg.inter_finger_collision,
            cfg.object_floor_collision, cfg.inter_finger_tip_collision,
        )
        physics = physics_config(cfg) if physics is None else physics
        layout = scene_contact_layout(model, scene)
        T = reference.num_frames
        super().__init__(model, physics, ACTION_SIZE, episode_steps=T - 1, contact_layout=layout)
        m = self.mj_model
        self.cfg = cfg
        self.reference = reference
        self.scene = scene
        self.num_frames = T
        self.num_parts = reference.num_parts
        self.num_objects = reference.num_objects
        self.num_hinges = reference.num_hinges
        self.wrist_layout = build_wrist_layout(m)
        self.voc_layout = scene_voc_layout(m, scene)
        self.voc_cfg = sharpa_voc_config()
        self.perturb_cfg = PerturbConfig(
            probability=cfg.perturb_probability, min_steps=cfg.perturb_min_steps, max_steps=cfg.perturb_max_steps
        )
        if self.voc_layout.num_hinges != self.num_hinges:
            raise ValueError(f"{cfg.demo}: the scene has {self.voc_layout.num_hinges} hinges, the demo's articulation {self.num_hinges}")
        # Indices (numpy: constants of the compiled program).
        self.finger_qpos = np.stack([sharpa_model.joint_qpos_ids(m, sc.JOINT_NAMES[s]) for s in sc.SIDES]).astype(np.int32)
        self.finger_dof = np.stack([sharpa_model.joint_dof_ids(m, sc.JOINT_NAMES[s]) for s in sc.SIDES]).astype(np.int32)
        self.finger_act = np.stack([sharpa_model.actuator_ids(m, sc.FINGER_ACTUATORS[s]) for s in sc.SIDES]).astype(np.int32)
        self.part_body = np.asarray(layout.part_body_id, np.int32)  # (K,)
        self.qpos0 = np.asarray(m.qpos0, np.float32)
        self.open_pose = np.stack([np.asarray(sc.DEFAULT_OPEN_JOINT_POS[s], np.float32) for s in sc.SIDES])  # (2, 22)
        # Reference (device arrays, built once).
        f32 = lambda x: jnp.asarray(np.asarray(x, np.float32))  # noqa: E731
        r = reference
        self.ref_part_pos = f32(r.part_pos_w)  # (T, K, 3)
        self.ref_part_quat = f32(r.part_quat_w)  # (T, K, 4)
        self.ref_articulation = f32(r.articulation)  # (T, A)
        self.ref_wrist_pos = f32(r.wrist_pos_w)  # (T, 2, 3)
        self.ref_wrist_quat = f32(r.wrist_quat_w)  # (T, 2, 4)
        self.ref_joint_pos = f32(r.joint_pos)  # (T, 2, 22)
        self.ref_interaction = jnp.asarray(r.interaction, bool)  # (T,)
        self.human_points = f32(r.contact_pos_p)  # (T, 2, K, Ch, 3)
        self.human_normals = f32(r.contact_normal_p)
        self.human_mask = jnp.asarray(r.contact_mask, bool)  # (T, 2, K, Ch)
        self.sigma_h = f32(r.sigma_h)  # (T, 2, K, B) the human support, precomputed per frame
        self.basis = f32(r.basis)  # (K, B, 6)
        self.part_rc = np.asarray(r.part_rc, np.float32)  # (K,)
        weight_n = np.asarray(r.part_mass, np.float32) * float(np.linalg.norm(m.opt.gravity))
        self.perturb_force_range = (
            jnp.asarray(weight_n * cfg.perturb_force_frac[0])[:, None],
            jnp.asarray(weight_n * cfg.perturb_force_frac[1])[:, None],
        )  # (K, 1) N each

    # ---- curriculum --------------------------------------------------------------------

    def default_curriculum(self) -> dict[str, Array]:
        """VOC schedule state, the reward weights of `cfg` and the run/eval switches (all scalars)."""
        return task_curriculum(self.cfg.weights)

    def eval_curriculum(self, init_object_noise: float = 0.0) -> dict[str, Array]:
        """The curriculum of evaluation episodes (frame 0, no VOC, no perturbations, no deviation terminations)."""
        return evaluation_curriculum(self.default_curriculum(), init_object_noise)

    # ---- helpers -----------------------------------------------------------------------

    def _frame(self, start, step, ahead: int = 0) -> Array:
        return jnp.clip(start + step + ahead, 0, self.num_frames - 1)

    def _voc_target(self, f) -> VocTarget:
        roots = self.reference.root_parts
        return VocTarget(
            root_pos_w=self.ref_part_pos[f][roots], root_quat_w=self.ref_part_quat[f][roots], joint_pos=self.ref_articulation[f]
        )

    def robot_state(self, qpos, qvel) -> dict[str, Array]:
        """Wrist and finger state from qpos/qvel: pos_w `(2, 3)`, quat_w `(2, 4)`, linvel_w, angvel_w `(2, 3)`, q, qd `(2, 22)`."""
        qa = self.wrist_layout.qpos_adr[:, None]
        da = self.wrist_layout.dof_adr[:, None]
        quat = qpos[qa + 3 + np.arange(4)]
        return {
            "pos_w": qpos[qa + np.arange(3)],
            "quat_w": quat,
            "linvel_w": qvel[da + np.arange(3)],
            "angvel_w": quat_rotate(quat, qvel[da + 3 + np.arange(3)]),
            "q": qpos[self.finger_qpos],
            "qd": qvel[self.finger_dof],
        }

    def hinge_angles(self, qpos) -> Array:
        """`(A,)` the objects' hinge angles in demo order."""
        return qpos[self.voc_layout.hinge_qpos_adr]

    # ---- hooks -------------------------------------------------------------------------

    def initial_state(self, key: Array, curriculum: Any) -> InitialState:
        k_frame, k_late, k_close, k_noise = jax.random.split(key, 4)
        T = self.num_frames
        evaluating = curriculum["eval_mode"] > 0.5
        f_rand = jax.random.randint(k_frame, (), 0, T - 1)  # [0, T - 2]: at least one step to go
        late = jax.random.uniform(k_late) < curriculum["frame0_prob"]
        f0 = jnp.where(evaluating | late, 0, f_rand).astype(jnp.int32)
        # Release: q = u q_ref, u ~ U[0, 0.7) (0 = the open pose, which is q = 0); evaluation: the reference (u = 1).
        close_u = jax.random.uniform(k_close, (NUM_HANDS, 1), maxval=self.cfg.max_close_factor)
        close_u = jnp.where(evaluating, 1.0, close_u)
        open_q = jnp.asarray(self.open_pose)
        fingers = open_q + close_u * (self.ref_joint_pos[f0] - open_q)  # (2, 22)
        wrist_pose = jnp.concatenate([self.ref_wrist_pos[f0], self.ref_wrist_quat[f0]], axis=-1)  # (2, 7)
        qpos = jnp.asarray(self.qpos0)
        qa = self.wrist_layout.qpos_adr[:, None] + np.arange(7)
        qpos = qpos.at[qa].set(wrist_pose).at[self.finger_qpos].set(fingers)
        roots = self.reference.root_parts
        noise_xy = jax.random.uniform(k_noise, (self.num_objects, 2), minval=-1.0, maxval=1.0) * curriculum["init_object_noise"]
        root_pos = self.ref_part_pos[f0][roots].at[:, :2].add(noise_xy)
        ra = self.voc_layout.root_qpos_adr[:, None]
        qpos = qpos.at[ra + np.arange(3)].set(root_pos).at[ra + 3 + np.arange(4)].set(self.ref_part_quat[f0][roots])
        qpos = qpos.at[self.voc_layout.hinge_qpos_adr].set(self.ref_articulation[f0])
        ctrl = jnp.zeros((self.mj_model.nu,), jnp.float32).at[self.finger_act].set(fingers)
        task = SharpaTaskInfo(
            start_frame=f0,
            smoothed=jnp.zeros((ACTION_SIZE,), jnp.float32),
            prev_action=jnp.zeros((ACTION_SIZE,), jnp.float32),
            wrist_target=wrist_pose,
            voc_scale=jnp.where(evaluating, 0.0, 1.0).astype(jnp.float32),
            perturb=perturb_init(self.num_parts),
            contact=jnp.zeros((len(CONTACT_TERMS),), jnp.float32),
        )
        return InitialState(qpos=qpos, qvel=jnp.zeros((self.mj_model.nv,), jnp.float32), ctrl=ctrl, task=task)

    def control(self, info: EnvInfo, action: Array, curriculum: Any, key: Array) -> tuple[Array, EnvInfo]:
        t: SharpaTaskInfo = info.task
        cfg = self.cfg
        evaluating = curriculum["eval_mode"] > 0.5
        smoothed = cfg.action_smoothing * t.smoothed + (1.0 - cfg.action_smoothing) * action  # release filter_residual
        d_pos, d_rot, d_fingers = residual_targets(cfg, smoothed)
        f = self._frame(t.start_frame, info.step, 1)  # the frame this control step heads for
        target_pos = self.ref_wrist_pos[f] + d_pos
        target_quat = quat_mul(quat_from_rotvec(d_rot), self.ref_wrist_quat[f])
        fingers = self.ref_joint_pos[f] + d_fingers  # the servos' ctrlrange clamps to the joint range
        ctrl = jnp.zeros((self.mj_model.nu,), jnp.float32).at[self.finger_act].set(fingers)
        scale = jnp.where(evaluating, 0.0, effective_scale(self.voc_cfg, curriculum["voc_scale"], info.step))
        # Perturbations: a disturbance the human's grasp at frame f could resist (none while evaluating).
        cols, cmask = primitive_wrenches(
            self.human_points[f], self.human_normals[f], self.human_mask[f], cfg.cone_mu, cfg.cone_edges, self.part_rc
        )  # (2, K, Ch*E, 6)
        cols = jnp.moveaxis(cols, 0, 1).reshape(self.num_parts, -1, 6)  # (K, 2*Ch*E, 6): both hands
        cmask = jnp.moveaxis(cmask, 0, 1).reshape(self.num_parts, -1)
        sampler = wrench_matrix_sampler(cols, cmask, self.part_rc, self.perturb_force_range)
        perturb = perturb_update(self.perturb_cfg, t.perturb, key, sampler)
        perturb = jax.tree_util.tree_map(lambda a, b: jnp.where(evaluating, a, b), perturb_init(self.num_parts), perturb)
        task = dataclasses.replace(
            t,
            smoothed=smoothed,
            prev_action=info.last_action,
            wrist_target=jnp.concatenate([target_pos, target_quat], axis=-1),
            voc_scale=scale,
            perturb=perturb,
        )
        return ctrl, dataclasses.replace(info, task=task)

    def substep_control(self, sub: SubstepView, ctrl: Array, info: EnvInfo, curriculum: Any) -> Applied:
        t: SharpaTaskInfo = info.task
        ctrl = wrist_ctrl(
            self.wrist_layout, sub.qpos, sub.qvel, ctrl, t.wrist_target[:, :3], t.wrist_target[:, 3:], sub.xpos, sub.xquat
        )  # the hand's inertia at its current finger pose (wbm.sim.wrist: the open pose's blows up a curled hand)
        f = self._frame(t.start_frame, info.step, 1)
        xfrc, qfrc = voc_forces(self.voc_layout, self.voc_cfg, sub.qpos, sub.qvel, self._voc_target(f), t.voc_scale)
        xfrc = xfrc + perturb_xfrc(t.perturb, self.part_body, sub.xquat[self.part_body], self.mj_model.nbody)
        return Applied(ctrl=ctrl, xfrc_applied=xfrc, qfrc_applied=qfrc)

    def _contacts_in_wrist(self, c: ContactReadout, part_pos_w, part_quat_w, wrist_pos_w, wrist_quat_w):
        """Per hand and link, the deepest contact over parts: pos, normal `(2, L, 3)` in the wrist frame, mask, force `(2, L)`."""
        return contacts_in_frame(c, part_pos_w, part_quat_w, wrist_pos_w, wrist_quat_w)

    def observe(self, view: SimView, info: EnvInfo, curriculum: Any):
        t: SharpaTaskInfo = info.task
        f = self._frame(t.start_frame, info.step)
        fn = self._frame(t.start_frame, info.step, 1)
        rs = self.robot_state(view.qpos, view.qvel)
        wq = rs["quat_w"][:, None, :]  # (2, 1, 4)
        inv = lambda v: quat_rotate_inv(rs["quat_w"], v)  # noqa: E731  (2, 3) world -> each wrist frame
        wrist_dp = inv(self.ref_wrist_pos[fn] - rs["pos_w"])
        wrist_dr = quat_to_rotvec(quat_mul(quat_conj(rs["quat_w"]), self.ref_wrist_quat[fn]))  # in the wrist frame
        wrist_v = inv(rs["linvel_w"])
        wrist_w = inv(rs["angvel_w"])
        gravity = inv(jnp.broadcast_to(jnp.asarray([0.0, 0.0, -1.0]), (NUM_HANDS, 3)))
        q, qd = rs["q"], rs["qd"]
        dq = self.ref_joint_pos[fn] - q
        part_pos = view.xpos[self.part_body]  # (K, 3)
        part_quat = view.xquat[self.part_body]
        part_in_wrist = quat_rotate_inv(wq, part_pos[None] - rs["pos_w"][:, None, :])  # (2, K, 3)
        part_vel = jnp.concatenate([view.body_linvel_w[self.part_body], view.body_angvel_w[self.part_body]], -1)  # (K, 6)
        part_dp = self.ref_part_pos[fn] - part_pos
        part_dr = quat_to_rotvec(quat_mul(self.ref_part_quat[fn], quat_conj(part_quat)))  # world frame
        objects = jnp.concatenate(
            [jnp.moveaxis(part_in_wrist, 0, 1).reshape(self.num_parts, -1), rotation_6d(part_quat), part_vel, part_dp, part_dr], -1
        )  # (K, 24)
        hinge = self.hinge_angles(view.qpos)
        hinge_obs = jnp.concatenate([hinge, self.ref_articulation[fn] - hinge])
        c_pos, c_nrm, c_mask, c_force = self._contacts_in_wrist(view.contacts, part_pos, part_quat, rs["pos_w"], rs["quat_w"])
        contacts = jnp.concatenate([c_pos, c_nrm, c_mask[..., None].astype(jnp.float32)], -1)  # (2, L, 7)
        phase = (f.astype(jnp.float32) / (self.num_frames - 1))[None]
        policy = jnp.concatenate(
            [
                wrist_dp.reshape(-1),
                wrist_dr.reshape(-1),
                wrist_v.reshape(-1),
                wrist_w.reshape(-1),
                gravity.reshape(-1),
                q.reshape(-1),
                qd.reshape(-1),
                dq.reshape(-1),
                objects.reshape(-1),
                hinge_obs,
                t.smoothed,
                contacts.reshape(-1),
                phase,
            ]
        )
        warmup = jnp.clip(info.step.astype(jnp.float32) / self.voc_cfg.warmup_steps, 0.0, 1.0)
        critic = jnp.concatenate(
            [
                policy,
                t.voc_scale[None],
                warmup[None],
                jnp.tanh(c_force / CONTACT_FORCE_SCALE).reshape(-1),
                t.contact,
            ]
        )
        return {"policy": policy, "critic": critic}

    def _contact_terms(self, view: SimView, f):
        c = view.contacts
        sigma_r = robot_support(c.points_p, c.normals_p, c.mask, self.basis, self.part_rc, self.cfg.cone_mu, self.cfg.cone_edges)
        terms = contact_reward_terms(
            self.cfg, self.sigma_h[f], sigma_r, self.human_points[f], self.human_mask[f], c.points_p, c.mask
        )
        return terms, sigma_r

    def evaluate(self, view: SimView, info: EnvInfo, action: Array, curriculum: Any) -> Evaluation:
        cfg = self.cfg
        t: SharpaTaskInfo = info.task
        f = self._frame(t.start_frame, info.step)  # the frame this step reached
        rs = self.robot_state(view.qpos, view.qvel)
        part_pos = view.xpos[self.part_body]
        part_quat = view.xquat[self.part_body]
        ref_pos, ref_quat = self.ref_part_pos[f], self.ref_part_quat[f]
        pos_err = pos_error(part_pos, ref_pos)  # (K,)
        rot_err = rot_error(part_quat, ref_quat)
        wrist_err = pos_error(rs["pos_w"], self.ref_wrist_pos[f])  # (2,)
        roots = self.reference.root_parts
        n_obj = self.num_objects
        interact = self.ref_interaction[f] & ~jnp.eye(n_obj, dtype=bool)  # (O, O)
        contact, _ = self._contact_terms(view, f)
        evaluating = curriculum["eval_mode"] > 0.5
        deviated = (
            jnp.any(wrist_err > cfg.max_wrist_pos_err)
            | jnp.any(pos_err > cfg.max_object_pos_err)
            | jnp.any(rot_err > cfg.max_object_rot_err)
        )
        terminated = deviated & ~evaluating
        unweighted = {
            "object_keypoints": jnp.mean(
                object_keypoint_laplace(part_pos, part_quat, ref_pos, ref_quat, cfg.object_keypoint_offset, cfg.object_keypoint_scale)
            ),
            "object_pos": jnp.mean(object_pos_exp(part_pos, ref_pos, cfg.object_pos_sigma)),
            "object_rot": jnp.mean(object_rot_exp(part_quat, ref_quat, cfg.object_rot_sigma)),
            "relative": relative_pose_exp(
                part_pos[roots], part_quat[roots], ref_pos[roots], ref_quat[roots], interact,
                cfg.relative_pos_sigma, cfg.relative_rot_sigma,
            ),
            "wrist_pos": wrist_pos_exp(rs["pos_w"], self.ref_wrist_pos[f], cfg.wrist_pos_sigma),
            "wrist_rot": wrist_rot_exp(rs["quat_w"], self.ref_wrist_quat[f], cfg.wrist_rot_sigma),
            "fingers": joint_pos_exp(rs["q"].reshape(-1), self.ref_joint_pos[f].reshape(-1), cfg.finger_sigma),
            **contact,
            "action_rate": action_rate_l2(action, t.prev_action),
            "action": action_l2(action),
            "termination": terminated.astype(jnp.float32),
        }
        terms = weighted_terms(curriculum, {k: unweighted[k] for k in TERM_NAMES})
        reward = sum(terms.values())
        contact_reward = sum(terms[k] for k in CONTACT_TERMS)
        hinge_err = jnp.abs(self.hinge_angles(view.qpos) - self.ref_articulation[f])
        metrics = {f"contact/{k}": v for k, v in contact.items()}
        metrics.update({f"term/{k}": jnp.asarray(unweighted[k], jnp.float32) for k in TERM_NAMES})  # raw, for replay
        metrics.update(
            {
                "contact_reward": contact_reward,  # the VOC gate's metric: the variant's own contact objective
                "err/object_pos": jnp.mean(pos_err),
                "err/object_rot": jnp.mean(rot_err),
                "err/wrist_pos": jnp.mean(wrist_err),
                "err/hinge": jnp.mean(hinge_err) if self.num_hinges else jnp.zeros(()),
                "voc_scale": t.voc_scale,
                "deviated": deviated.astype(jnp.float32),
                "robot_contacts": jnp.sum(view.contacts.mask.astype(jnp.float32)),
            }
        )
        truncated = f >= self.num_frames - 1
        info = dataclasses.replace(info, task=dataclasses.replace(t, contact=jnp.stack([contact[k] for k in CONTACT_TERMS])))
        return Evaluation(reward=reward, terms=terms, terminated=terminated, truncated=truncated, info=info, metrics=metrics)


    # ---- the residual-task protocol of training and evaluation (`wbm.residual.tasks`) -------

    robot_name = "sharpa_bimanual"

    def action_layout(self) -> dict[str, tuple[int, int]]:
        return action_layout()

    def rollout_names(self) -> tuple[tuple[str, ...], tuple[str, ...]]:
        """(base names, joint names) of rollout files: the two palms, then 44 finger joints."""
        return (sc.PALM_BODIES["left"], sc.PALM_BODIES["right"]), tuple(sc.JOINT_NAMES["left"]) + tuple(sc.JOINT_NAMES["right"])

    def record_robot(self, qpos) -> dict[str, Array]:
        """The robot of one state for rollouts: base_pos `(2, 3)`, base_quat `(2, 4)` (the wrists), joint_pos `(44,)`."""
        rs = self.robot_state(qpos, jnp.zeros((self.mj_model.nv,), jnp.float32))
        return {"base_pos": rs["pos_w"], "base_quat": rs["quat_w"], "joint_pos": rs["q"].reshape(-1)}

    def eval_frames(self, num_records: int) -> np.ndarray:
        """`(num_records,)` reference frame of each recorded state of an evaluation episode (frame 0 first)."""
        return np.minimum(np.arange(num_records), self.num_frames - 1)

    def reference_robot(self, frames) -> dict[str, np.ndarray]:
        """The reference robot at `frames (T,)`: base_pos, base_quat `(T, 2, ...)`, joint_pos `(T, 44)`."""
        r = self.reference
        return {"base_pos": r.wrist_pos_w[frames], "base_quat": r.wrist_quat_w[frames], "joint_pos": r.joint_pos[frames].reshape(len(frames), -1)}


def build_sharpa_task(cfg: SharpaResidualConfig, physics: PhysicsConfig | None = None) -> SharpaResidualEnv:
    """The env of `cfg` (loads the demo and its Sharpa reference)."""
    return SharpaResidualEnv(cfg, physics=physics)
