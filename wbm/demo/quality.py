"""Quality checks of a retargeted demo (paper appendix D).

* **hand–object penetration**: the robot hands as capsules (their collision
  geoms from `robots/`, boxes split into capsules) against each object part's
  convex hull; reject when any capsule sinks more than 2 cm into a part in any
  frame. Parts whose convex-hull-to-volume ratio exceeds 3 are skipped (their
  hull would be a poor stand-in for a concave shape). Every part here is a
  convex primitive, so its hull is the primitive itself and the exact
  primitive signed distance is used (ratio about 1: never skipped).
* **human hand–object penetration**: the same 2 cm limit on the human finger
  bones (skin radii of `wbm.demo.hand_model`), since retargeting may hold a
  robot hand off a surface that the recorded hand went through.
* **hand–hand penetration**: segment-to-segment distance between the left and
  right capsules; reject when they overlap by more than 2 cm.
* **replay**: MuJoCo C replays the reference for 300 control steps with the
  robot's own tracking controllers (Sharpa: the bimanual model's floating-wrist
  wrench controller and finger servos; Dex3: the two Dex3 hands cut from the G1
  model, wrists welded to mocap targets, finger servos); reject on NaN,
  instability (joint speed > 50 rad/s, wrist speed > 5 m/s or wrist > 0.15 m
  from its reference: the release's termination distance) or joint-limit
  violation (> 0.05 rad past a limit in simulation; any violation in the
  reference itself).

Each `Rejection` names the check, the frame (or step) and the amount.
"""

from __future__ import annotations

import dataclasses

import numpy as np

from wbm.demo.format import Demo
from wbm.demo.retarget import HandRef
from wbm.demo.robot_hands import SEGMENT_SAMPLES, SIDES, HandsModel, geom_capsules, hands_model
from wbm.demo.synth import human_penetration
from wbm.geometry.distance import part_hull_volume_ratio, part_surface_query
from wbm.math import transform_point_inv

PENETRATION_LIMIT = 0.02  # m (facts: appendix D)
HULL_RATIO_LIMIT = 3.0  # facts: appendix D
REPLAY_STEPS = 300  # facts: appendix D
REPLAY_JOINT_SPEED_LIMIT = 50.0  # rad/s
REPLAY_WRIST_SPEED_LIMIT = 5.0  # m/s
REPLAY_WRIST_DISTANCE_LIMIT = 0.15  # m (release termination distance of the wrist)
REPLAY_JOINT_LIMIT_SLACK = 0.05  # rad past a limit tolerated in simulation (soft constraints)


@dataclasses.dataclass(frozen=True)
class Rejection:
    """Why a demo was rejected: `check` at `frame` by `value` (limit `limit`), plus where."""

    check: str
    frame: int
    value: float
    limit: float
    detail: str

    def __str__(self) -> str:
        return f"{self.check}: frame {self.frame}: {self.detail} ({self.value:.4g} > {self.limit:.4g})"


@dataclasses.dataclass(frozen=True)
class QualityReport:
    """Result of `check_demo`.

    Attributes:
      rejections: every failed check (empty = accepted).
      hand_object_penetration: `(T, 2, K)` deepest capsule penetration per hand and part (m).
      hand_hand_penetration: `(T,)` deepest left/right capsule overlap (m).
      skipped_parts: parts whose hull ratio exceeds the limit.
      replay_steps: control steps replayed (0 when the replay was not run).
    """

    rejections: tuple[Rejection, ...]
    hand_object_penetration: np.ndarray
    hand_hand_penetration: np.ndarray
    skipped_parts: tuple[str, ...]
    replay_steps: int

    @property
    def ok(self) -> bool:
        return not self.rejections


# ---------------------------------------------------------------------------
# Capsules over a reference (the hands' models and capsules: `wbm.demo.robot_hands`)


def _set_ref_qpos(hm: HandsModel, qpos: np.ndarray, ref: HandRef, t: int) -> None:
    for h in range(2):
        a = hm.wrist_qpos[h]
        qpos[a : a + 3] = ref.wrist_pos[t, h]
        qpos[a + 3 : a + 7] = ref.wrist_quat[t, h]
        qpos[hm.joint_qpos[h]] = ref.joint_pos[t, h]


def hand_capsules(hm: HandsModel, ref: HandRef) -> tuple[np.ndarray, np.ndarray]:
    """Robot hand capsules over the reference: ends `(T, 2, G, 2, 3)` world, radii `(2, G)`."""
    import mujoco

    data = mujoco.MjData(hm.model)
    T = ref.joint_pos.shape[0]
    ends, radii = None, None
    for t in range(T):
        _set_ref_qpos(hm, data.qpos, ref, t)
        mujoco.mj_kinematics(hm.model, data)
        per_hand = [[c for g in hm.geoms[h] for c in geom_capsules(hm.model, data, g)] for h in range(2)]
        if ends is None:
            G = max(len(c) for c in per_hand)
            ends = np.zeros((T, 2, G, 2, 3))
            radii = np.zeros((2, G))
            for h in range(2):
                radii[h, : len(per_hand[h])] = [c[2] for c in per_hand[h]]
        for h in range(2):
            for i, (a, b, _) in enumerate(per_hand[h]):
                ends[t, h, i, 0], ends[t, h, i, 1] = a, b
    return ends, radii


# ---------------------------------------------------------------------------
# Penetration


def capsule_part_penetration(ends_w, radii, part, part_pos_w, part_quat_w) -> np.ndarray:
    """Depth `(N,)` (m, >= 0) by which capsules `ends_w (N, 2, 3)`, `radii (N,)` sink into a part.

    The capsule axis is sampled at `SEGMENT_SAMPLES` points; depth = radius - signed
    distance of the nearest sample (the part's signed distance is convex, so the
    samples bound the minimum to within the sample spacing).
    """
    u = np.linspace(0.0, 1.0, SEGMENT_SAMPLES)[:, None]
    pts = ends_w[:, None, 0] + u * (ends_w[:, None, 1] - ends_w[:, None, 0])  # (N, S, 3)
    x_p = np.asarray(transform_point_inv(part_pos_w, part_quat_w, pts))
    d = part_surface_query(part, x_p).distance.min(axis=1)  # (N,)
    return np.maximum(radii - d, 0.0)


def segment_distance(p0, p1, q0, q1) -> np.ndarray:
    """Closest distance between segments `[p0, p1]` and `[q0, q1]` (`(..., 3)` each) -> `(...)`."""
    d1, d2, r = p1 - p0, q1 - q0, p0 - q0
    a = np.sum(d1 * d1, -1)
    e = np.sum(d2 * d2, -1)
    f = np.sum(d2 * r, -1)
    c = np.sum(d1 * r, -1)
    b = np.sum(d1 * d2, -1)
    denom = a * e - b * b
    eps = 1e-12
    s = np.where(denom > eps, np.clip((b * f - c * e) / np.maximum(denom, eps), 0.0, 1.0), 0.0)
    s = np.where(a > eps, s, 0.0)
    t = np.where(e > eps, (b * s + f) / np.maximum(e, eps), 0.0)
    # Clamp t and recompute s where t left [0, 1].
    t_c = np.clip(t, 0.0, 1.0)
    s = np.where(t != t_c, np.where(a > eps, np.clip((t_c * b - c) / np.maximum(a, eps), 0.0, 1.0), 0.0), s)
    diff = (p0 + s[..., None] * d1) - (q0 + t_c[..., None] * d2)
    return np.linalg.norm(diff, axis=-1)


def penetration_checks(demo: Demo, ref: HandRef, ends, radii, frames=None, limit: float = PENETRATION_LIMIT):
    """Hand–object `(T', 2, K)` and hand–hand `(T',)` penetration (m), the rejections, skipped parts.

    `frames` maps the reference's frames to demo frames (default: the same index).
    """
    T = ref.joint_pos.shape[0]
    frames = np.arange(T) if frames is None else np.asarray(frames)
    parts = demo.parts()
    skipped = tuple(p.name for p in parts if part_hull_volume_ratio(p) > HULL_RATIO_LIMIT)
    ho = np.zeros((T, 2, len(parts)))
    valid = radii > 0.0  # (2, G) padding slots have radius 0
    for i, t in enumerate(frames):
        for h in range(2):
            for k, part in enumerate(parts):
                if part.name in skipped:
                    continue
                pen = capsule_part_penetration(ends[i, h][valid[h]], radii[h][valid[h]], part, demo.object_pos[t, k], demo.object_quat[t, k])
                ho[i, h, k] = pen.max()
    left = ends[:, 0][:, valid[0]]  # (T, G0, 2, 3)
    right = ends[:, 1][:, valid[1]]
    d = segment_distance(
        left[:, :, None, 0], left[:, :, None, 1], right[:, None, :, 0], right[:, None, :, 1]
    )  # (T, G0, G1)
    hh = np.maximum(radii[0][valid[0]][:, None] + radii[1][valid[1]][None, :] - d, 0.0).max(axis=(1, 2))
    rejections = []
    worst = ho.max(axis=1)  # (T, K)
    if worst.size and worst.max() > limit:
        i, k = np.unravel_index(int(np.argmax(worst)), worst.shape)
        h = int(np.argmax(ho[i, :, k]))
        rejections.append(
            Rejection("hand_object_penetration", int(frames[i]), float(worst[i, k]), limit,
                      f"{SIDES[h]} hand {worst[i, k] * 100:.1f} cm into part '{parts[k].name}' "
                      f"({int((worst > limit).any(axis=1).sum())} frames over the limit)")
        )  # fmt: skip
    if hh.size and hh.max() > limit:
        i = int(np.argmax(hh))
        rejections.append(
            Rejection("hand_hand_penetration", int(frames[i]), float(hh[i]), limit,
                      f"left and right hands overlap by {hh[i] * 100:.1f} cm ({int((hh > limit).sum())} frames over the limit)")
        )  # fmt: skip
    return ho, hh, rejections, skipped


def reference_limit_check(hm: HandsModel, ref: HandRef, tol: float = 1e-5) -> list[Rejection]:
    """Any reference joint outside its limits."""
    lo, hi = hm.joint_range[None, ..., 0], hm.joint_range[None, ..., 1]
    excess = np.maximum(ref.joint_pos - hi, lo - ref.joint_pos)  # (T, 2, J)
    if excess.max() <= tol:
        return []
    t, h, j = np.unravel_index(int(np.argmax(excess)), excess.shape)
    return [Rejection("reference_joint_limit", int(t), float(excess[t, h, j]), tol,
                      f"{ref.joint_names[h][j]} is {excess[t, h, j]:.4f} rad past its limit")]  # fmt: skip


# ---------------------------------------------------------------------------
# Replay


def replay_check(hm: HandsModel, ref: HandRef, steps: int = REPLAY_STEPS) -> tuple[list[Rejection], int]:
    """Track the reference in MuJoCo C for `steps` control steps; rejections and the steps run.

    The reference frame of control step k is the one at time k * control_dt
    (held at the last frame once the reference ends).
    """
    import mujoco

    m = hm.model
    data = mujoco.MjData(m)
    _set_ref_qpos(hm, data.qpos, ref, 0)
    mujoco.mj_forward(m, data)
    T = ref.joint_pos.shape[0]
    if hm.robot == "sharpa":
        from robots.sharpa import constants as sc
        from robots.sharpa.wrist_control import wrist_gains, wrist_inertia_of, wrist_state, wrist_wrench_np

        gains = wrist_gains()
        wrist_act = [
            np.array([mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_ACTUATOR, n) for n in sc.WRIST_ACTUATORS[s]]) for s in SIDES
        ]
    else:
        mocap = [m.body_mocapid[mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, f"{s}_wrist_target")] for s in SIDES]
    lo, hi = hm.joint_range[..., 0], hm.joint_range[..., 1]
    bad_warnings = [int(getattr(mujoco.mjtWarning, w)) for w in ("mjWARN_BADQACC", "mjWARN_BADQPOS", "mjWARN_BADQVEL", "mjWARN_BADCTRL")]
    for k in range(steps):
        t = min(int(round(k * hm.control_dt * ref.fps)), T - 1)
        targets = np.concatenate([ref.joint_pos[t].ravel(), ref.wrist_pos[t].ravel(), ref.wrist_quat[t].ravel()])
        if not np.all(np.isfinite(targets)):
            return [Rejection("replay_nan", t, float("nan"), 0.0, f"non-finite reference at control step {k}")], k
        for h in range(2):
            data.ctrl[hm.finger_act[h]] = ref.joint_pos[t, h]
            if hm.robot == "dex3":
                data.mocap_pos[mocap[h]] = ref.wrist_pos[t, h]
                data.mocap_quat[mocap[h]] = ref.wrist_quat[t, h]
        for _ in range(hm.substeps):
            if hm.robot == "sharpa":  # the wrench controller runs at the physics rate (its tau = one step)
                for h in range(2):
                    pos, quat, lin, ang = wrist_state(m, data, SIDES[h])
                    inertia = wrist_inertia_of(m, data, SIDES[h])  # at the current finger pose, as the env's controller
                    data.ctrl[wrist_act[h]] = wrist_wrench_np(
                        pos, quat, lin, ang, ref.wrist_pos[t, h], ref.wrist_quat[t, h], inertia, gains
                    )
            mujoco.mj_step(m, data)
        # MuJoCo resets the state itself on a diverging step and records a warning.
        if any(data.warning[w].number for w in bad_warnings) or not (
            np.all(np.isfinite(data.qpos)) and np.all(np.isfinite(data.qvel))
        ):
            return [Rejection("replay_nan", t, float("nan"), 0.0, f"non-finite or diverging state at control step {k}")], k + 1
        for h in range(2):
            a, v = hm.wrist_qpos[h], hm.wrist_dof[h]
            dist = float(np.linalg.norm(data.qpos[a : a + 3] - ref.wrist_pos[t, h]))
            speed = float(np.linalg.norm(data.qvel[v : v + 3]))
            jspeed = np.abs(data.qvel[hm.joint_dof[h]])
            q = data.qpos[hm.joint_qpos[h]]
            over = np.maximum(q - hi[h], lo[h] - q)
            if dist > REPLAY_WRIST_DISTANCE_LIMIT:
                return [Rejection("replay_unstable", t, dist, REPLAY_WRIST_DISTANCE_LIMIT,
                                  f"{SIDES[h]} wrist {dist * 100:.1f} cm from its reference at step {k}")], k + 1  # fmt: skip
            if speed > REPLAY_WRIST_SPEED_LIMIT:
                return [Rejection("replay_unstable", t, speed, REPLAY_WRIST_SPEED_LIMIT,
                                  f"{SIDES[h]} wrist moves at {speed:.1f} m/s at step {k}")], k + 1  # fmt: skip
            if jspeed.max() > REPLAY_JOINT_SPEED_LIMIT:
                j = int(np.argmax(jspeed))
                return [Rejection("replay_unstable", t, float(jspeed[j]), REPLAY_JOINT_SPEED_LIMIT,
                                  f"{ref.joint_names[h][j]} turns at {jspeed[j]:.1f} rad/s at step {k}")], k + 1  # fmt: skip
            if over.max() > REPLAY_JOINT_LIMIT_SLACK:
                j = int(np.argmax(over))
                return [Rejection("replay_joint_limit", t, float(over[j]), REPLAY_JOINT_LIMIT_SLACK,
                                  f"{ref.joint_names[h][j]} {over[j]:.3f} rad past its limit at step {k}")], k + 1  # fmt: skip
    return [], steps


def human_penetration_check(demo: Demo, frames=None, limit: float = PENETRATION_LIMIT) -> list[Rejection]:
    """The human hand itself (finger bones with the skin radii of `wbm.demo.hand_model`) inside a part.

    Retargeting can hold a robot hand off a surface that the human hand went
    through (`retarget_demo(avoid_penetration=True)`), so a corrupted
    recording is caught on the human side too.
    """
    frames = np.arange(demo.num_frames) if frames is None else np.asarray(frames)
    pen = human_penetration(demo, frames=frames)  # (T', 2)
    if pen.max() <= limit:
        return []
    i, h = np.unravel_index(int(np.argmax(pen)), pen.shape)
    return [Rejection("human_hand_object_penetration", int(frames[i]), float(pen[i, h]), limit,
                      f"human {SIDES[h]} hand {pen[i, h] * 100:.1f} cm inside an object "
                      f"({int((pen.max(axis=1) > limit).sum())} frames over the limit)")]  # fmt: skip


def check_demo(demo: Demo, ref: HandRef, frames=None, replay: bool = True, steps: int = REPLAY_STEPS) -> QualityReport:
    """Run every check on a demo and its retargeted reference.

    `frames`: the demo frames the reference covers (when it was retargeted on a subset).
    """
    hm = hands_model(ref.robot, ref.joint_names)
    ends, radii = hand_capsules(hm, ref)
    ho, hh, rejections, skipped = penetration_checks(demo, ref, ends, radii, frames)
    rejections += human_penetration_check(demo, frames)
    rejections += reference_limit_check(hm, ref)
    n = 0
    if replay:
        rep, n = replay_check(hm, ref, steps)
        rejections += rep
    return QualityReport(tuple(rejections), ho, hh, skipped, n)
