"""The G1 + Dex3 whole-body residual task: a residual policy on the frozen tracker, following a demo's plan.

The task follows the CHORD release's G1 recipe (facts, "G1 + Dex3 residual of
the release": `runtime/actions/sonic.py`, `lifecycle/reset.py`,
`lifecycle/termination.py`, `objectives/recon_body.py`); each departure says why.

Scene (`wbm.sim.scene`, the demo's world): the G1 + Dex3 standing where the
plan put it (`wbm.residual.g1_reference`), the demo's objects at their first
reference pose and the demo's table. Candidate collision pairs are kept few
for MJX: the soles alone touch the floor; only the 14 Dex3 links touch the
objects (`body_object_collision` adds shins, torso and forearms); no robot
geom touches the table (`hand_table_collision` adds the hands); the objects
touch the table and the floor (`object_floor_collision`). box_lift: 30 pairs
(8 soles - floor, 20 Dex3 geoms - box, box - table, box - floor), each group
measured to touch except box - floor (docs/benchmarks.md "Contact pairs that
touch").

Control (50 Hz, 4 substeps of 5 ms). The learner gives `a = 10 tanh(u)` (43,)
(`g1_flashsac_config`: action scale 10) and the env applies it unfiltered
(the release has no action smoothing on the G1):

| action slice | joints | target |
|---|---|---|
| `[0:29]` | body (`constants.BODY_JOINTS`) | the frozen tracker's targets + 0.15 a x (0.25 effort / kp) |
| `[29:43]` | Dex3 (`constants.HAND_JOINTS`) | the finger reference (+ its reset offset) + 0.15 a (+-1.5 rad) |

`0.25 effort / kp` is the tracker's own action scale (`TrackerSpec.action_scale`),
so the body residual adds 0.15 a to the tracker's raw action (the release's
`(decoded + 0.15 r) x scale`). The tracker (`wbm.tracker.policy.TrackerPolicy`)
reads its own observation of the current state and the plan window at steps
`t + future_steps`, exactly as in its training, and its raw action is fed back
as its `last_action`: with `a = 0` the robot runs the tracker alone. The window
is the plan's, or with `tracker_command` a shaped command of the plan
(`wbm.residual.shaping`: body joints that put the tracker's wrists on the
plan's); either way the plan stays the target of the rewards, the
terminations and the residual's own observation. The
virtual object controller (`wbm.sim.voc`, the release's G1 gains) pulls the
objects toward their reference.

Resets (the release's ReconBody reset). A **held** reset restores the robot at
a random plan frame `f0` with the shoulder yaws spread (+0.2 rad left, -0.2
right) and the fingers fully open (q = 0); the reference is held at `f0` for
`N = hold_steps` (50) steps, control step `t` tracking frame
`f(t) = f0 + max(0, t - N)`; the reference offsets (spread and opening) decay
linearly to 0 over 40 steps, so the targets close the fingers onto the
reference; the VOC is 1 for 40 steps and ramps linearly to the curriculum's
scale over the next 10. An **immediate** reset (the release's deployment-exact
start: a share `frame0_prob` of resets late in training, and every evaluation
episode) starts at frame 0 with no hold, no offsets and the curriculum's VOC.
An episode runs at most `T - 1 + N` steps.

Observation "policy" (A = anchor = torso_link; K = the tracker's future steps):

| block | size |
|---|---|
| the tracker's observation (gravity, pelvis angular velocity, body joints, its last action, plan window) | 245 |
| Dex3 joint positions, velocities | 2 x 14 |
| wrist position error to the plan at t + K, in the anchor frame | K x 2 x 3 |
| wrist orientation error to the plan at t (6-D, wrist frame) | 2 x 6 |
| joint target deltas (plan / finger reference + offsets at t + K minus the state): body, Dex3 | K x (29 + 14) |
| object parts: position, orientation (6-D), linear and angular velocity relative to the anchor, pose delta to the next reference (anchor frame) | K_parts x 21 |
| object parts in each wrist's frame: position, orientation (6-D) | 2 x K_parts x 9 |
| contact state of each Dex3 link (1: touching an object part) | 2 x 7 |
| hinge angles and their delta to the next reference | 2 A |
| last action a | 43 |
| phase f(t) / (T - 1) | 1 |

The release's observation has the wrists' pose errors and the hands in the
object frame but no contact state; we add the links' contact flags because the
first GPU run's residual lost the box without seeing it (contacts 1.08 -> 0.13
per step) and its only other cue is a finger's servo error (the Dex3's
kp ~0.85 N m/rad, so a 1 N fingertip load shifts a joint by ~0.05 rad, inside
the reference's own motion); the Dex3-1 hand has tactile sensors, so the flag
is deployable. "critic" adds the VOC scale, the settling progress, the normal
contact force per Dex3 link and the unweighted contact terms.

Rewards (`G1RewardWeights`, each x dt as the release's): pelvis position and
orientation, body joints (+ offsets), object position (and, off by default,
its orientation), progress, wrist ("palm")
position and orientation, soft joint limits, the contact terms through
`wbm.residual.terms.contact_reward_terms` with contacts read per Dex3 link
(force closure gated by the human's contacts and averaged over hands, the
release's), action rate, action, termination. Terminations: the pelvis > 0.70 m
or > 1.5 rad off; after the first 50 steps also a wrist > 0.15 m or > 1.5 rad
off, or an object part > 0.10 m or > 1.5 rad off; the end of the reference
truncates. With `eval_mode`, episodes start at frame 0 (immediate), the VOC is
off and only a non-finite state ends them.
"""

from __future__ import annotations

import dataclasses
import re
from typing import Any

import jax
import jax.numpy as jnp
import mujoco
import numpy as np

from robots.g1_dex3 import constants as c
from robots.g1_dex3.model import build_spec, qpos_indices, qvel_indices
from wbm.math import quat_conj, quat_mul, quat_rotate_inv, quat_to_rotvec
from wbm.motion.plan import load_plan
from wbm.residual.config import CONTACT_TERMS
from wbm.residual.curriculum import evaluation_curriculum, task_curriculum
from wbm.residual.g1_config import G1_TERM_NAMES, G1ResidualConfig
from wbm.residual.g1_reference import G1Reference, load_g1_reference
from wbm.residual.terms import contact_reward_terms, contacts_in_frame, robot_support, rotation_6d, weighted_terms
from wbm.rewards.tracking import action_l2, action_rate_l2, pos_error, rot_error
from wbm.sim.contacts import scene_contact_layout
from wbm.sim.env import Applied, EnvError, EnvInfo, Evaluation, InitialState, MjxEnv, PhysicsConfig, SimView, SubstepView
from wbm.sim.scene import TABLE_BODY, SceneSpec, build_scene, exclude_body_pairs, part_body_name
from wbm.sim.voc import VocTarget, g1_voc_config, scene_voc_layout, voc_forces
from wbm.tracker.observations import frame_deltas
from wbm.tracker.policy import TrackerPolicy

Array = jax.Array

CONTROL_HZ = 50.0
NUM_BODY = c.NUM_BODY_JOINTS  # 29
NUM_FINGERS = c.NUM_HAND_JOINTS  # 14
ACTION_SIZE = NUM_BODY + NUM_FINGERS  # 43
CONTACT_FORCE_SCALE = 20.0  # N: the critic sees tanh(force / 20 N)
SHOULDER_YAW_JOINTS = ("left_shoulder_yaw_joint", "right_shoulder_yaw_joint")


def action_layout() -> dict[str, tuple[int, int]]:
    """Name -> [start, end) of each action slice (the table of the module docstring)."""
    return {"body": (0, NUM_BODY), "fingers": (NUM_BODY, ACTION_SIZE)}


def reference_frame(start_frame, step, hold, last_frame: int) -> Array:
    """`f0 + max(0, t - hold)`, clipped to `[0, last_frame]`: the frame control step `t` tracks (int32)."""
    t = jnp.asarray(step)
    return jnp.clip(jnp.asarray(start_frame) + jnp.maximum(0, t - jnp.asarray(hold)), 0, last_frame).astype(jnp.int32)


def offset_scale(step, decay_steps: int) -> Array:
    """`max(0, 1 - t / decay_steps)`: the share of the reset offsets still applied at step `t` (0 if no decay)."""
    if decay_steps <= 0:
        return jnp.zeros(jnp.shape(step), jnp.float32)
    return jnp.clip(1.0 - jnp.asarray(step, jnp.float32) / decay_steps, 0.0, 1.0)


def settling_voc_scale(step, hold, ramp_steps: int, curriculum_scale) -> Array:
    """VOC scale at step `t` of an episode: 1 until `hold - ramp_steps`, linear to the curriculum's at `hold`,
    then the curriculum's (with `hold = 0`, the curriculum's at once)."""
    t = jnp.asarray(step, jnp.float32)
    hold = jnp.asarray(hold, jnp.float32)
    w = jnp.clip((t - (hold - ramp_steps)) / ramp_steps, 0.0, 1.0) if ramp_steps > 0 else (t >= hold).astype(jnp.float32)
    w = jnp.where(hold <= 0, 1.0, w)
    return 1.0 + w * (jnp.asarray(curriculum_scale, jnp.float32) - 1.0)


# ---------------------------------------------------------------------------
# Per-env task state
# ---------------------------------------------------------------------------


@jax.tree_util.register_dataclass
@dataclasses.dataclass(frozen=True)
class G1TaskInfo:
    """The task's part of `EnvInfo` (unbatched).

    Attributes:
      start_frame: `()` int32 reference frame of the reset.
      hold: `()` int32 steps the reference is held after the reset (`hold_steps`, or 0 for an immediate start).
      offset: `(43,)` the reference offsets at the reset (body 29 in `BODY_JOINTS`, then Dex3 14), decaying
        with `offset_scale`: the shoulder-yaw spread and the open fingers (zeros for an immediate start).
      prev_action: `(43,)` action of the step before the current one.
      tracker_obs: `(245,)` the tracker's observation of the current state.
      tracker_action: `(29,)` the tracker's last raw action (its `last_action` input).
      voc_scale: `()` VOC scale applied during the running control step.
      contact: `(5,)` unweighted contact terms of the last step (`CONTACT_TERMS` order), for the critic.
    """

    start_frame: Array
    hold: Array
    offset: Array
    prev_action: Array
    tracker_obs: Array
    tracker_action: Array
    voc_scale: Array
    contact: Array


# ---------------------------------------------------------------------------
# Scene
# ---------------------------------------------------------------------------




def collision_spec(
    scene: SceneSpec, hand_table_collision: bool, body_object_collision: bool, object_floor_collision: bool = True
) -> mujoco.MjSpec:
    """The MJX spec of the scene with the pairs of the module docstring excluded (uncompiled: benchmarks add
    numerics)."""
    mspec = build_scene(scene, "mjx")
    robot_names = [b.name for b in build_spec("mjx").bodies if b.name and b.name != "world"]
    any_of = lambda names: "^(" + "|".join(re.escape(n) for n in names) + ")$"  # noqa: E731
    hand = [n for n in robot_names if "_hand_" in n]
    not_feet = [n for n in robot_names if n not in c.FOOT_BODIES]
    not_hand = [n for n in robot_names if n not in hand]
    parts = [part_body_name(o, p) for o in scene.objects for p in o.parts]
    rules = [(r"^world$", any_of(not_feet)), (rf"^{TABLE_BODY}$", any_of(not_hand if hand_table_collision else robot_names))]
    if parts and not body_object_collision:
        rules.append((any_of(parts), any_of(not_hand)))
    if parts and not object_floor_collision:
        rules.append((any_of(parts), r"^world$"))
    exclude_body_pairs(mspec, tuple(rules))
    return mspec


def build_model(scene: SceneSpec, *switches: bool, **named_switches: bool) -> mujoco.MjModel:
    """The task's MJX model: `collision_spec` with the same arguments, compiled."""
    return collision_spec(scene, *switches, **named_switches).compile()


def physics_config(cfg: G1ResidualConfig) -> PhysicsConfig:
    return PhysicsConfig(substeps=cfg.substeps, solver=cfg.solver, iterations=cfg.iterations, ls_iterations=cfg.ls_iterations)


# ---------------------------------------------------------------------------
# The env
# ---------------------------------------------------------------------------


class G1ResidualEnv(MjxEnv):
    """G1 + Dex3 residual task of one demo and its plan (see the module docstring).

    Args:
      cfg: the task config.
      tracker: the frozen tracker (default: `TrackerPolicy.load(cfg.tracker)`).
      reference: the reference on the control grid (default: loaded from `cfg.demo` and `cfg.plan`).
      physics: overrides `physics_config(cfg)` (benchmarks, tests).
    """

    robot_name = "g1_dex3"
    reward_terms = G1_TERM_NAMES
    """reward = sum_k curriculum["w/<k>"] x metrics["term/<k>"] (FlashSAC's replay stores the raw terms)."""

    def __init__(
        self,
        cfg: G1ResidualConfig,
        tracker: TrackerPolicy | None = None,
        reference: G1Reference | None = None,
        physics: PhysicsConfig | None = None,
    ):
        if reference is None:
            reference = load_g1_reference(
                cfg.demo, cfg.plan, CONTROL_HZ, num_directions=cfg.num_directions, mu=cfg.cone_mu,
                num_edges=cfg.cone_edges, basis_seed=cfg.basis_seed, tracker_command=cfg.tracker_command,
            )
        tracker = TrackerPolicy.load(cfg.tracker) if tracker is None else tracker
        if not cfg.human_contacts:
            needs_human = [k for k in ("cws", "missed", "unintended", "position") if getattr(cfg.weights, k) != 0.0]
            if needs_human:
                raise EnvError(
                    f"G1ResidualConfig: human_contacts is off (--g1.no-human-contacts) but the weights of "
                    f"{needs_human} are not 0: those terms score the human's contacts; run the force_closure or "
                    f"none variant"
                )
            reference = dataclasses.replace(  # the video-reference case: the task knows no human contact
                reference, contact_mask=np.zeros_like(reference.contact_mask), sigma_h=np.zeros_like(reference.sigma_h)
            )
        if abs(reference.fps - CONTROL_HZ) > 1e-6:
            raise EnvError(f"G1ResidualEnv: the reference is at {reference.fps} fps, expected the control rate {CONTROL_HZ}")
        if cfg.hold_steps < 0 or not 0 <= cfg.voc_ramp_steps <= cfg.hold_steps or cfg.offset_decay_steps < 0:
            raise EnvError(
                f"G1ResidualConfig: hold_steps={cfg.hold_steps}, voc_ramp_steps={cfg.voc_ramp_steps}, offset_decay_steps="
                f"{cfg.offset_decay_steps}; expected 0 <= voc_ramp_steps <= hold_steps and offset_decay_steps >= 0"
            )
        scene = reference.scene_spec("g1_dex3")
        model = build_model(scene, cfg.hand_table_collision, cfg.body_object_collision, cfg.object_floor_collision)
        physics = physics_config(cfg) if physics is None else physics
        layout = scene_contact_layout(model, scene)
        T = reference.num_frames
        super().__init__(model, physics, ACTION_SIZE, episode_steps=T - 1 + cfg.hold_steps, contact_layout=layout)  # a held start
        self.eval_episode_steps = T - 1  # evaluation starts are immediate: frame 0 to the last frame
        if abs(tracker.spec.ctrl_dt - self.ctrl_dt) > 1e-9:
            raise EnvError(f"{cfg.tracker}: the tracker runs at dt {tracker.spec.ctrl_dt} s, this task at {self.ctrl_dt} s")
        if tracker.spec.anchor_body != c.ANCHOR_BODY:
            raise EnvError(f"{cfg.tracker}: the tracker's anchor is {tracker.spec.anchor_body!r}, expected {c.ANCHOR_BODY!r}")
        if cfg.tracker_command is not None:
            shaped_on = dict(load_plan(cfg.tracker_command).motion.meta).get("tracker_command", {}).get("tracker_sha256")
            if shaped_on is not None and shaped_on != tracker.weights_sha256:
                raise EnvError(
                    f"{cfg.tracker_command}: meta tracker_command.tracker_sha256 {shaped_on[:12]}... is not the fingerprint "
                    f"of {cfg.tracker} ({tracker.weights_sha256[:12]}...): the command was shaped on another tracker's "
                    "response; pass that tracker (--tracker) or shape the command again (benchmarks/g1_shaping.py)"
                )
        m = self.mj_model
        self.cfg = cfg
        self.tracker = tracker
        self.reference = reference
        self.scene = scene
        self.num_frames = T
        self.num_parts = reference.num_parts
        self.num_objects = reference.num_objects
        self.num_hinges = reference.num_hinges
        self.voc_layout = scene_voc_layout(m, scene)
        self.voc_cfg = g1_voc_config()
        if self.voc_layout.num_hinges != self.num_hinges:
            raise EnvError(f"{cfg.demo}: the scene has {self.voc_layout.num_hinges} hinges, the demo's articulation {self.num_hinges}")
        if m.jnt_qposadr[m.joint(c.FREE_JOINT).id] != 0 or m.jnt_dofadr[m.joint(c.FREE_JOINT).id] != 0:
            raise EnvError("G1ResidualEnv: the G1 free joint must come first in qpos/qvel")
        # Indices (numpy: constants of the compiled program).
        self.body_qadr = qpos_indices(m, c.BODY_JOINTS)
        self.hand_qadr = qpos_indices(m, c.HAND_JOINTS)
        self.body_dadr = qvel_indices(m, c.BODY_JOINTS)
        self.hand_dadr = qvel_indices(m, c.HAND_JOINTS)
        self.body_act = np.array([m.actuator(j).id for j in c.BODY_JOINTS], np.int32)
        self.hand_act = np.array([m.actuator(j).id for j in c.HAND_JOINTS], np.int32)
        self.anchor_body = int(m.body(c.ANCHOR_BODY).id)
        self.wrist_body = np.array([m.body(b).id for b in c.WRIST_BODIES], np.int32)
        self.part_body = np.asarray(layout.part_body_id, np.int32)  # (K,)
        self.shoulder_yaw = np.array([c.BODY_JOINTS.index(j) for j in SHOULDER_YAW_JOINTS], np.int32)
        self.qpos0 = np.asarray(m.qpos0, np.float32)
        self.future_steps = np.asarray(tracker.future_steps, np.int32)  # (K,)
        # Body residual per unit action: 0.15 x the tracker's own scale 0.25 effort / kp (release; g1_config).
        self.body_residual_scale = cfg.body_residual_scale * np.asarray(tracker.spec.action_scale, np.float32)  # (29,)
        # Soft joint limits of the 43 joints (body, then Dex3): the central 90 % of each range (release).
        ranges = np.array([m.joint(j).range for j in (*c.BODY_JOINTS, *c.HAND_JOINTS)], np.float32)  # (43, 2)
        centre, half = ranges.mean(-1), 0.5 * cfg.soft_limit_factor * (ranges[:, 1] - ranges[:, 0])
        self.soft_lower, self.soft_upper = centre - half, centre + half
        spread = np.zeros(NUM_BODY, np.float32)
        spread[self.shoulder_yaw] = (cfg.shoulder_yaw_spread, -cfg.shoulder_yaw_spread)  # left out, right out (release)
        self.shoulder_spread = spread
        # Reference (device arrays, built once).
        f32 = lambda x: jnp.asarray(np.asarray(x, np.float32))  # noqa: E731
        r = reference
        self.ref_part_pos = f32(r.part_pos_w)  # (T, K, 3)
        self.ref_part_quat = f32(r.part_quat_w)  # (T, K, 4)
        self.ref_articulation = f32(r.articulation)  # (T, A)
        self.ref_root_pos = f32(r.root_pos_w)  # (T, 3)
        self.ref_root_quat = f32(r.root_quat_w)  # (T, 4)
        self.ref_joint_pos = f32(r.joint_pos)  # (T, 29)
        self.ref_hand = f32(r.hand_joint_pos)  # (T, 14)
        # What the tracker is fed (`cfg.tracker_command`, else the plan): its window and the reset's body joints;
        # every reward term and the residual's own observation keep the plan.
        cmd_joint_pos, cmd_anchor_pos, cmd_anchor_quat = r.tracker_command()
        self.cmd_joint_pos = f32(cmd_joint_pos)  # (T, 29)
        self.cmd_anchor_pos = f32(cmd_anchor_pos)  # (T, 3)
        self.cmd_anchor_quat = f32(cmd_anchor_quat)  # (T, 4)
        self.ref_wrist_pos = f32(r.wrist_pos_w)  # (T, 2, 3)
        self.ref_wrist_quat = f32(r.wrist_quat_w)  # (T, 2, 4)
        self.human_points = f32(r.contact_pos_p)  # (T, 2, K, Ch, 3)
        self.human_mask = jnp.asarray(r.contact_mask, bool)  # (T, 2, K, Ch)
        self.sigma_h = f32(r.sigma_h)  # (T, 2, K, B)
        self.basis = f32(r.basis)  # (K, B, 6)
        self.part_rc = np.asarray(r.part_rc, np.float32)  # (K,)

    # ---- curriculum --------------------------------------------------------------------

    def default_curriculum(self) -> dict[str, Array]:
        return task_curriculum(self.cfg.weights)

    def eval_curriculum(self, init_object_noise: float = 0.0) -> dict[str, Array]:
        return evaluation_curriculum(self.default_curriculum(), init_object_noise)

    # ---- the reference at a step --------------------------------------------------------

    def frame(self, task: G1TaskInfo, step) -> Array:
        """The reference frame control step `step` tracks (`reference_frame`)."""
        return reference_frame(task.start_frame, step, task.hold, self.num_frames - 1)

    def reference_offset(self, task: G1TaskInfo, step) -> tuple[Array, Array]:
        """The decaying reset offsets at `step`: body `(29,)`, Dex3 `(14,)`."""
        o = task.offset * offset_scale(step, self.cfg.offset_decay_steps)
        return o[:NUM_BODY], o[NUM_BODY:]

    def ref_body_joints(self, task: G1TaskInfo, step) -> Array:
        """`(29,)` body joint reference at `step`: the plan at its frame plus the reset offset. The plan, not the
        tracker's command (`cfg.tracker_command`): a shaped command over-asks for the tracker's under-response, so
        on the shaped box_lift rollout the robot's joints sit as far from the command's as from the plan's (body
        term 0.59 / 0.60) and, on the robot's own pelvis, the command's joints would put the wrists 8.0 cm from the
        plan's, the plan's joints 4.9 cm (frames 50-200; docs/results.md, "Shaping the tracker's command"): a body
        term on the command would pay the residual to push the wrists past the plan's."""
        return self.ref_joint_pos[self.frame(task, step)] + self.reference_offset(task, step)[0]

    def ref_fingers(self, task: G1TaskInfo, step) -> Array:
        """`(14,)` Dex3 reference at `step`: the retargeted fingers at its frame plus the reset offset."""
        return self.ref_hand[self.frame(task, step)] + self.reference_offset(task, step)[1]

    def tracker_window(self, task: G1TaskInfo, step) -> tuple[Array, Array, Array]:
        """The tracker's reference window at steps `step + future_steps`: joints `(K, 29)`, anchor pos `(K, 3)`,
        quat `(K, 4)`; the current offset is added to every future frame (as the release's SONIC input)."""
        frames = self.frame(task, jnp.asarray(step) + jnp.asarray(self.future_steps))  # (K,)
        joints = self.cmd_joint_pos[frames] + self.reference_offset(task, step)[0][None]
        return joints, self.cmd_anchor_pos[frames], self.cmd_anchor_quat[frames]

    def _voc_target(self, f) -> VocTarget:
        roots = self.reference.root_parts
        return VocTarget(root_pos_w=self.ref_part_pos[f][roots], root_quat_w=self.ref_part_quat[f][roots], joint_pos=self.ref_articulation[f])

    def hinge_angles(self, qpos) -> Array:
        return qpos[self.voc_layout.hinge_qpos_adr]

    def robot_state(self, view: SimView) -> dict[str, Array]:
        """Pelvis, anchor, wrists and joints of a state."""
        qpos, qvel = view.qpos, view.qvel
        return {
            "root_pos_w": qpos[0:3],
            "root_quat_w": qpos[3:7],
            "root_ang_vel_b": qvel[3:6],
            "q": qpos[self.body_qadr],
            "qd": qvel[self.body_dadr],
            "q_hand": qpos[self.hand_qadr],
            "qd_hand": qvel[self.hand_dadr],
            "anchor_pos_w": view.xpos[self.anchor_body],
            "anchor_quat_w": view.xquat[self.anchor_body],
            "wrist_pos_w": view.xpos[self.wrist_body],  # (2, 3)
            "wrist_quat_w": view.xquat[self.wrist_body],  # (2, 4)
        }

    def tracker_observation(self, view: SimView, task: G1TaskInfo, step) -> Array:
        """`(245,)` the tracker's observation of a state at control step `step`."""
        rs = self.robot_state(view)
        joints, anchor_pos, anchor_quat = self.tracker_window(task, step)
        return self.tracker.build_obs(
            rs["root_quat_w"], rs["root_ang_vel_b"], rs["q"], rs["qd"], task.tracker_action,
            rs["anchor_pos_w"], rs["anchor_quat_w"], joints, anchor_pos, anchor_quat,
        )

    def tracker_targets(self, tracker_obs) -> tuple[Array, Array]:
        """The frozen tracker on its observation: joint targets `(29,)` and its raw action `(29,)`."""
        raw = self.tracker.apply(self.tracker.params, self.tracker.normalizer, tracker_obs)
        return self.tracker.targets_from_action(tracker_obs, raw), raw

    # ---- hooks -------------------------------------------------------------------------

    def initial_state(self, key: Array, curriculum: Any) -> InitialState:
        k_frame, k_late, k_noise = jax.random.split(key, 3)
        cfg = self.cfg
        T = self.num_frames
        evaluating = curriculum["eval_mode"] > 0.5
        f_rand = jax.random.randint(k_frame, (), 0, T - 1)  # [0, T - 2]: at least one frame to go
        immediate = evaluating | (jax.random.uniform(k_late) < curriculum["frame0_prob"])  # deployment-exact start
        f0 = jnp.where(immediate, 0, f_rand).astype(jnp.int32)
        held = (~immediate).astype(jnp.float32)
        fingers_open = -self.ref_hand[f0] if cfg.open_fingers else jnp.zeros((NUM_FINGERS,), jnp.float32)  # q = 0
        offset = held * jnp.concatenate([jnp.asarray(self.shoulder_spread), fingers_open])  # (43,)
        body = self.cmd_joint_pos[f0] + offset[:NUM_BODY]
        fingers = self.ref_hand[f0] + offset[NUM_BODY:]
        qpos = (
            jnp.asarray(self.qpos0)
            .at[0:3].set(self.ref_root_pos[f0])
            .at[3:7].set(self.ref_root_quat[f0])
            .at[self.body_qadr].set(body)
            .at[self.hand_qadr].set(fingers)
        )
        roots = self.reference.root_parts
        noise_xy = jax.random.uniform(k_noise, (self.num_objects, 2), minval=-1.0, maxval=1.0) * curriculum["init_object_noise"]
        ra = self.voc_layout.root_qpos_adr[:, None]
        qpos = qpos.at[ra + np.arange(3)].set(self.ref_part_pos[f0][roots].at[:, :2].add(noise_xy))
        qpos = qpos.at[ra + 3 + np.arange(4)].set(self.ref_part_quat[f0][roots])
        qpos = qpos.at[self.voc_layout.hinge_qpos_adr].set(self.ref_articulation[f0])
        ctrl = jnp.zeros((self.mj_model.nu,), jnp.float32).at[self.body_act].set(body).at[self.hand_act].set(fingers)
        hold = jnp.where(immediate, 0, cfg.hold_steps).astype(jnp.int32)
        voc = jnp.where(evaluating, 0.0, settling_voc_scale(0, hold, cfg.voc_ramp_steps, curriculum["voc_scale"]))
        task = G1TaskInfo(
            start_frame=f0,
            hold=hold,
            offset=offset,
            prev_action=jnp.zeros((ACTION_SIZE,), jnp.float32),
            tracker_obs=jnp.zeros((self.tracker.obs_size,), jnp.float32),  # set by finish_reset from the first view
            tracker_action=jnp.zeros((NUM_BODY,), jnp.float32),
            voc_scale=voc.astype(jnp.float32),
            contact=jnp.zeros((len(CONTACT_TERMS),), jnp.float32),
        )
        return InitialState(qpos=qpos, qvel=jnp.zeros((self.mj_model.nv,), jnp.float32), ctrl=ctrl, task=task)

    def finish_reset(self, data, view: SimView, info: EnvInfo, curriculum: Any):
        """The base's, after the tracker has observed the reset state (it needs the state's kinematics)."""
        obs = self.tracker_observation(view, info.task, info.step)
        info = dataclasses.replace(info, task=dataclasses.replace(info.task, tracker_obs=obs))
        return super().finish_reset(data, view, info, curriculum)

    def control(self, info: EnvInfo, action: Array, curriculum: Any, key: Array) -> tuple[Array, EnvInfo]:
        t: G1TaskInfo = info.task
        cfg = self.cfg
        evaluating = curriculum["eval_mode"] > 0.5
        body_targets, raw = self.tracker_targets(t.tracker_obs)
        body = body_targets + jnp.asarray(self.body_residual_scale) * action[:NUM_BODY]
        fingers = self.ref_fingers(t, info.step + 1) + cfg.finger_scale * action[NUM_BODY:]  # the servos' ctrlrange clamps
        ctrl = jnp.zeros((self.mj_model.nu,), jnp.float32).at[self.body_act].set(body).at[self.hand_act].set(fingers)
        scale = jnp.where(evaluating, 0.0, settling_voc_scale(info.step, t.hold, cfg.voc_ramp_steps, curriculum["voc_scale"]))
        task = dataclasses.replace(t, prev_action=info.last_action, tracker_action=raw, voc_scale=scale)
        return ctrl, dataclasses.replace(info, task=task)

    def substep_control(self, sub: SubstepView, ctrl: Array, info: EnvInfo, curriculum: Any) -> Applied:
        t: G1TaskInfo = info.task
        f_next = self.frame(t, info.step + 1)
        xfrc, qfrc = voc_forces(self.voc_layout, self.voc_cfg, sub.qpos, sub.qvel, self._voc_target(f_next), t.voc_scale)
        return Applied(ctrl=ctrl, xfrc_applied=xfrc, qfrc_applied=qfrc)

    def observe(self, view: SimView, info: EnvInfo, curriculum: Any):
        t: G1TaskInfo = info.task
        rs = self.robot_state(view)
        f = self.frame(t, info.step)
        frames = self.frame(t, info.step + jnp.asarray(self.future_steps))  # (K,)
        ap, aq = rs["anchor_pos_w"], rs["anchor_quat_w"]
        to_anchor = lambda v: quat_rotate_inv(jnp.broadcast_to(aq, (*v.shape[:-1], 4)), v)  # noqa: E731  world vector -> anchor frame
        wrist_b = to_anchor(rs["wrist_pos_w"] - ap)  # (2, 3)
        ref_wrist_b = to_anchor(self.ref_wrist_pos[frames] - ap)  # (K, 2, 3)
        ee_delta = ref_wrist_b - wrist_b[None]
        wq = rs["wrist_quat_w"]  # (2, 4)
        wrist_rot = rotation_6d(quat_mul(quat_conj(wq), self.ref_wrist_quat[f]))  # (2, 6) plan's wrist in the wrist frame
        body_off = self.reference_offset(t, info.step)[0]
        body_delta = self.ref_joint_pos[frames] + body_off[None] - rs["q"][None]  # (K, 29) to the plan (the tracker's observation has its command)
        hand_off = self.reference_offset(t, info.step)[1]
        hand_delta = self.ref_hand[frames] + hand_off[None] - rs["q_hand"][None]  # (K, 14)
        part_pos = view.xpos[self.part_body]  # (K_parts, 3)
        part_quat = view.xquat[self.part_body]
        pos_b, rot_b = frame_deltas(ap, aq, part_pos, part_quat)  # (K_parts, 3), (K_parts, 6)
        lin_b = to_anchor(view.body_linvel_w[self.part_body])
        ang_b = to_anchor(view.body_angvel_w[self.part_body])
        fn = frames[0]
        dp_b = to_anchor(self.ref_part_pos[fn] - part_pos)
        dr_b = to_anchor(quat_to_rotvec(quat_mul(self.ref_part_quat[fn], quat_conj(part_quat))))
        objects = jnp.concatenate([pos_b, rot_b, lin_b, ang_b, dp_b, dr_b], -1)  # (K_parts, 21)
        in_hand = jax.vmap(lambda p, q: jnp.concatenate(frame_deltas(p, q, part_pos, part_quat), -1))(rs["wrist_pos_w"], wq)  # (2, K_parts, 9)
        touching = jnp.any(view.contacts.mask, axis=1).astype(jnp.float32)  # (2, 7): link touches any part
        hinge = self.hinge_angles(view.qpos)
        hinge_obs = jnp.concatenate([hinge, self.ref_articulation[fn] - hinge])
        phase = (f.astype(jnp.float32) / (self.num_frames - 1))[None]
        policy = jnp.concatenate(
            [
                t.tracker_obs,
                rs["q_hand"],
                rs["qd_hand"],
                ee_delta.reshape(-1),
                wrist_rot.reshape(-1),
                body_delta.reshape(-1),
                hand_delta.reshape(-1),
                objects.reshape(-1),
                in_hand.reshape(-1),
                touching.reshape(-1),
                hinge_obs,
                info.last_action,
                phase,
            ]
        )
        c_force = contacts_in_frame(
            view.contacts, part_pos, part_quat, jnp.broadcast_to(ap, (2, 3)), jnp.broadcast_to(aq, (2, 4))
        )[3]  # (2, 7)
        settling = jnp.clip(info.step.astype(jnp.float32) / jnp.maximum(t.hold, 1), 0.0, 1.0)
        critic = jnp.concatenate([policy, t.voc_scale[None], settling[None], jnp.tanh(c_force / CONTACT_FORCE_SCALE).reshape(-1), t.contact])
        return {"policy": policy, "critic": critic}

    def contact_terms(self, view: SimView, f) -> dict[str, Array]:
        """Unweighted contact terms of a state against the human's frame `f`."""
        c_ = view.contacts
        cfg = self.cfg
        sigma_r = robot_support(c_.points_p, c_.normals_p, c_.mask, self.basis, self.part_rc, cfg.cone_mu, cfg.cone_edges)
        return contact_reward_terms(
            cfg, self.sigma_h[f], sigma_r, self.human_points[f], self.human_mask[f], c_.points_p, c_.mask,
            force_closure="human_gated" if cfg.human_contacts else "per_hand",
        )

    def evaluate(self, view: SimView, info: EnvInfo, action: Array, curriculum: Any) -> Evaluation:
        cfg = self.cfg
        t: G1TaskInfo = info.task
        f = self.frame(t, info.step)  # the frame this step reached
        rs = self.robot_state(view)
        part_pos = view.xpos[self.part_body]
        part_quat = view.xquat[self.part_body]
        ref_pos, ref_quat = self.ref_part_pos[f], self.ref_part_quat[f]
        pos_err = pos_error(part_pos, ref_pos)  # (K,)
        rot_err = rot_error(part_quat, ref_quat)
        pelvis_dp = rs["root_pos_w"] - self.ref_root_pos[f]
        pelvis_rot = rot_error(rs["root_quat_w"], self.ref_root_quat[f])
        wrist_dp = rs["wrist_pos_w"] - self.ref_wrist_pos[f]  # (2, 3)
        wrist_err = jnp.sqrt(jnp.sum(wrist_dp * wrist_dp, -1))  # (2,)
        wrist_rot = rot_error(rs["wrist_quat_w"], self.ref_wrist_quat[f])  # (2,)
        contact = self.contact_terms(view, f)
        masked = info.step <= cfg.termination_mask_steps  # the settling steps after a reset (release)
        flags = {
            "pelvis": (jnp.sqrt(jnp.sum(pelvis_dp * pelvis_dp)) > cfg.max_pelvis_pos_err) | (pelvis_rot > cfg.max_pelvis_rot_err),
            "palm": ~masked & (jnp.any(wrist_err > cfg.max_palm_pos_err) | jnp.any(wrist_rot > cfg.max_palm_rot_err)),
            "object": ~masked & (jnp.any(pos_err > cfg.max_object_pos_err) | jnp.any(rot_err > cfg.max_object_rot_err)),
        }
        evaluating = curriculum["eval_mode"] > 0.5
        deviated = flags["pelvis"] | flags["palm"] | flags["object"]
        terminated = deviated & ~evaluating
        q_all = jnp.concatenate([rs["q"], rs["q_hand"]])
        limit = jnp.sum(jnp.maximum(jnp.asarray(self.soft_lower) - q_all, 0.0) + jnp.maximum(q_all - jnp.asarray(self.soft_upper), 0.0))
        body_err = rs["q"] - self.ref_body_joints(t, info.step)
        denom = self.num_frames - 1 - t.start_frame
        progress = jnp.where(denom > 0, jnp.clip((f - t.start_frame) / jnp.maximum(denom, 1), 0.0, 1.0), 1.0)
        gauss = lambda sq, sigma: jnp.exp(-sq / (sigma * sigma))  # noqa: E731
        unweighted = {
            "pelvis_pos": gauss(jnp.sum(pelvis_dp * pelvis_dp), cfg.pelvis_pos_sigma),
            "pelvis_rot": gauss(pelvis_rot**2, cfg.pelvis_rot_sigma),
            "body": gauss(jnp.sum(body_err * body_err), cfg.body_sigma),
            "object_pos": jnp.mean(gauss(pos_err**2, cfg.object_pos_sigma)),
            "object_rot": jnp.mean(gauss(rot_err**2, cfg.object_rot_sigma)),
            "progress": progress.astype(jnp.float32),
            "palm_pos": gauss(jnp.sum(wrist_err**2), cfg.palm_pos_sigma),
            "palm_rot": gauss(jnp.sum(wrist_rot**2), cfg.palm_rot_sigma),
            **contact,
            "soft_joint_limit": limit,
            "action_rate": action_rate_l2(action, t.prev_action),
            "action": action_l2(action),
            "termination": terminated.astype(jnp.float32),
        }
        # Every term x dt (release: score = frame_dt x sum(w x term)); the replay stores these dt-scaled terms.
        scaled = {k: self.ctrl_dt * jnp.asarray(unweighted[k], jnp.float32) for k in G1_TERM_NAMES}
        terms = weighted_terms(curriculum, scaled)
        reward = sum(terms.values())
        hinge_err = jnp.abs(self.hinge_angles(view.qpos) - self.ref_articulation[f])
        touching = jnp.any(view.contacts.mask, axis=1)  # (2, 7)
        body_res = jnp.asarray(self.body_residual_scale) * action[:NUM_BODY]  # rad
        finger_res = cfg.finger_scale * action[NUM_BODY:]
        rms = lambda x: jnp.sqrt(jnp.mean(x * x))  # noqa: E731
        roots = self.reference.root_parts
        metrics = {f"contact/{k}": v for k, v in contact.items()}
        metrics.update({f"term/{k}": v for k, v in scaled.items()})  # dt x raw, for the replay
        metrics.update(
            {
                "contact_reward": sum(terms[k] for k in CONTACT_TERMS),  # the VOC gate's metric
                "err/object_pos": jnp.mean(pos_err),
                "err/object_rot": jnp.mean(rot_err),
                "err/wrist_pos": jnp.mean(wrist_err),
                "err/wrist_rot": jnp.mean(wrist_rot),
                "err/pelvis_pos": jnp.sqrt(jnp.sum(pelvis_dp * pelvis_dp)),
                "err/hinge": jnp.mean(hinge_err) if self.num_hinges else jnp.zeros(()),
                "object/lift": jnp.mean(part_pos[roots, 2] - self.ref_part_pos[0][roots, 2]),  # m above its start
                "contacts/left": jnp.sum(touching[0].astype(jnp.float32)),  # Dex3 links touching an object
                "contacts/right": jnp.sum(touching[1].astype(jnp.float32)),
                "residual/body": rms(body_res),  # rad, RMS over the 29 body joints
                "residual/fingers": rms(finger_res),  # rad, RMS over the 14 Dex3 joints
                "voc_scale": t.voc_scale,
                "deviated": deviated.astype(jnp.float32),
                "robot_contacts": jnp.sum(view.contacts.mask.astype(jnp.float32)),
                **{f"termination/{k}": v.astype(jnp.float32) for k, v in flags.items()},
            }
        )
        truncated = f >= self.num_frames - 1
        task = dataclasses.replace(
            t, contact=jnp.stack([contact[k] for k in CONTACT_TERMS]), tracker_obs=self.tracker_observation(view, t, info.step)
        )
        return Evaluation(reward=reward, terms=terms, terminated=terminated, truncated=truncated, info=dataclasses.replace(info, task=task), metrics=metrics)

    # ---- the residual-task protocol of training and evaluation (`wbm.residual.tasks`) -------

    def action_layout(self) -> dict[str, tuple[int, int]]:
        return action_layout()

    def rollout_names(self) -> tuple[tuple[str, ...], tuple[str, ...]]:
        """(base names, joint names) of rollout files: the pelvis, then the 43 joints (`constants.ALL_JOINTS`)."""
        return (c.ROOT_BODY,), tuple(c.ALL_JOINTS)

    def record_robot(self, qpos) -> dict[str, Array]:
        """The robot of one state for rollouts: base_pos `(1, 3)`, base_quat `(1, 4)` (the pelvis), joint_pos `(43,)`."""
        qpos = jnp.asarray(qpos)
        return {"base_pos": qpos[None, 0:3], "base_quat": qpos[None, 3:7], "joint_pos": jnp.concatenate([qpos[self.body_qadr], qpos[self.hand_qadr]])}

    def eval_frames(self, num_records: int) -> np.ndarray:
        """`(num_records,)` reference frame of each recorded state of an evaluation episode (immediate starts: no hold)."""
        return np.clip(np.arange(num_records), 0, self.num_frames - 1)

    def reference_robot(self, frames) -> dict[str, np.ndarray]:
        """The plan at `frames (T,)`: base_pos `(T, 1, 3)`, base_quat `(T, 1, 4)`, joint_pos `(T, 43)`."""
        r = self.reference
        return {
            "base_pos": r.root_pos_w[frames][:, None],
            "base_quat": r.root_quat_w[frames][:, None],
            "joint_pos": np.concatenate([r.joint_pos[frames], r.hand_joint_pos[frames]], -1),
        }


def build_g1_task(cfg: G1ResidualConfig, tracker: TrackerPolicy | None = None, physics: PhysicsConfig | None = None) -> G1ResidualEnv:
    """The env of `cfg` (loads the demo, the plan, the Dex3 reference and the tracker)."""
    return G1ResidualEnv(cfg, tracker=tracker, physics=physics)
