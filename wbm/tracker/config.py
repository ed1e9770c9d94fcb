"""Configuration of the whole-body tracker: frozen dataclasses built by `tracker_config()`.

Defaults follow the BeyondMimic G1 tracker as ported by mjlab
(`facts/reference_numbers.md`, "Whole-body tracking anchor"; mjlab
`tasks/tracking/tracking_env_cfg.py`, `mdp/commands.py`): physics 0.005 s x 4
(50 Hz), 10 s episodes, the exp reward kernels (BeyondMimic's six and a narrow anchor one) with their weights and
sigmas, action-rate and joint-limit penalties, the z-only anchor / end-effector
and projected-gravity terminations, reset noise, pushes every 1-3 s, friction
0.3-1.6, torso COM shift, default joint offsets +-0.01 rad, and adaptive
start-frame sampling. A default that departs from them says why.

This module imports nothing heavy (the CLI builds its options from it);
`wbm.tracker.task` turns the physics and randomization fields into
`wbm.sim` objects.
"""

from __future__ import annotations

import dataclasses
import typing
from typing import Any, Literal

from robots.g1_dex3 import constants as c
from wbm.errors import WbmError
from wbm.rl.config import PPOConfig, ppo_config
from wbm.rl.flashsac_config import FlashSACConfig, g1_flashsac_config

# BeyondMimic's 14 tracked bodies for the G1 (mjlab `tasks/tracking/config/g1`), anchor included.
TRACKED_BODIES: tuple[str, ...] = (
    "pelvis",
    "left_hip_roll_link",
    "left_knee_link",
    "left_ankle_roll_link",
    "right_hip_roll_link",
    "right_knee_link",
    "right_ankle_roll_link",
    "torso_link",
    "left_shoulder_roll_link",
    "left_elbow_link",
    "left_wrist_yaw_link",
    "right_shoulder_roll_link",
    "right_elbow_link",
    "right_wrist_yaw_link",
)
END_EFFECTOR_BODIES: tuple[str, ...] = c.FOOT_BODIES + c.WRIST_BODIES


@dataclasses.dataclass(frozen=True)
class PhysicsOptions:
    """MJX physics of the tracking scene (turned into `wbm.sim.env.PhysicsConfig`)."""

    timestep: float = 0.005
    """Physics step (s; BeyondMimic 0.005)."""
    substeps: int = 4
    """Physics steps per control step (BeyondMimic decimation 4: 50 Hz control)."""
    solver: Literal["newton", "cg"] = "newton"
    """Constraint solver."""
    iterations: int = 3
    """Solver iterations. With the 8 sole spheres as the only contacts, MuJoCo C's Newton
    gives the same trajectory to 1e-5 m for 2 to 50 iterations on a squat clip and goes
    unstable at 1; 3 keeps one iteration of margin (mjlab uses 10 with many more contacts)."""
    ls_iterations: int = 6
    """Line-search iterations per solver iteration."""


@dataclasses.dataclass(frozen=True)
class RandomizationOptions:
    """Per-env domain randomization, sampled at every reset (None switches a term off)."""

    enabled: bool = True
    """Master switch (evaluation turns it off)."""
    friction_range: tuple[float, float] | None = (0.3, 1.6)
    """Sliding friction of the sole spheres and the floor, one value per env (BeyondMimic
    0.3-1.6). MuJoCo takes the larger friction of a contact pair, so the floor is
    randomized with the feet or the low end would never act."""
    torso_com_shift: tuple[float, float, float] | None = (0.025, 0.05, 0.05)
    """Half-width of the torso COM offset per axis (m; BeyondMimic/mjlab x 0.025, y, z 0.05)."""
    torso_mass_scale: tuple[float, float] | None = (0.9, 1.1)
    """Torso mass multiplier. Not in BeyondMimic's list: a light stand-in for the payloads
    the residual tasks carry (the torso is the only randomized body, so mass and COM share it)."""
    joint_offset: float | None = 0.01
    """Half-width of the default joint offset (rad; BeyondMimic +-0.01): an encoder
    calibration error, added to the observed default pose and to the targets."""


@dataclasses.dataclass(frozen=True)
class PushOptions:
    """Pushes: a root velocity kick every `interval_s` (mjlab `push_by_setting_velocity`)."""

    enabled: bool = True
    """Master switch."""
    interval_s: tuple[float, float] = (1.0, 3.0)
    """Time between pushes, uniform (s; BeyondMimic 1-3 s)."""
    lin_vel: tuple[float, float, float] = (0.5, 0.5, 0.2)
    """Half-width of the root velocity change per axis, world x, y, z (m/s; BeyondMimic)."""
    ang_vel: tuple[float, float, float] = (0.52, 0.52, 0.78)
    """Half-width of the root angular velocity change, roll, pitch, yaw (rad/s; BeyondMimic)."""


@dataclasses.dataclass(frozen=True)
class ResetOptions:
    """The robot starts on the reference frame plus uniform noise (mjlab MotionCommand ranges)."""

    pos_noise: tuple[float, float, float] = (0.05, 0.05, 0.01)
    """Root position half-widths x, y, z (m)."""
    rot_noise: tuple[float, float, float] = (0.1, 0.1, 0.2)
    """Root orientation half-widths roll, pitch, yaw (rad), applied in the world frame."""
    lin_vel_noise: tuple[float, float, float] = (0.5, 0.5, 0.2)
    """Root linear velocity half-widths (m/s)."""
    ang_vel_noise: tuple[float, float, float] = (0.52, 0.52, 0.78)
    """Root angular velocity half-widths (rad/s)."""
    joint_pos_noise: float = 0.1
    """Body joint position half-width (rad), clipped to the soft limits (mjlab +-0.1)."""
    lift_to_floor: bool = True
    """Raise the root so that no sole sphere starts below the floor (the rotation noise
    tilts the feet into it by up to ~7 cm; MJX's soft contacts would fire the robot up)."""


@dataclasses.dataclass(frozen=True)
class ObsNoiseOptions:
    """Uniform noise on the policy observation (the critic sees clean values)."""

    enabled: bool = True
    """Master switch (evaluation turns it off)."""
    gravity: float = 0.05
    """Projected gravity (unit vector components)."""
    ang_vel: float = 0.2
    """Base angular velocity (rad/s; BeyondMimic)."""
    joint_pos: float = 0.01
    """Joint positions (rad; BeyondMimic)."""
    joint_vel: float = 0.5
    """Joint velocities (rad/s; BeyondMimic)."""
    anchor_pos: float = 0.05
    """Reference anchor positions in the robot anchor frame (m). mjlab uses 0.25 because its
    robot has no position estimate; the residual tasks run this policy in simulation with exact
    anchor poses, and 0.25 m would hide the cm-level drift the global MPJPE measures."""
    anchor_ori: float = 0.05
    """Reference anchor 6-D orientations (BeyondMimic)."""


@dataclasses.dataclass(frozen=True)
class RewardOptions:
    """BeyondMimic's reward set: weight x kernel, summed, times the control period.

    Weights are per second as in IsaacLab/mjlab's reward manager (reward = sum w k dt), so
    returns stay O(10) and the value loss does not swamp the clipped gradient.
    """

    anchor_pos_weight: float = 0.5
    anchor_pos_sigma: float = 0.3
    """m."""
    anchor_pos_fine_weight: float = 0.5
    anchor_pos_fine_sigma: float = 0.1
    """m. Not BeyondMimic's: a second, narrow kernel on the same anchor error. BeyondMimic's (sigma 0.3) still pays
    0.85 of its maximum at 0.12 m, and the tracker of 2026-12-24 (installment 3, trained with it alone) left the five
    demos' plans with the anchor 0.110 m and the wrists 123 mm (global) from the plan: each plan moves its pelvis ~12
    cm forward in its first 0.5 s and the robot ends that half-second 7-13 cm behind and stays there (docs/results.md).
    At sigma 0.1 that offset costs 0.76 of this kernel (0.15 of the wide one); the wide one keeps the gradient where the
    robot is far off (a walk it lags by 0.3 m). Installment 4 (1,236 iterations with it): the demos' anchor 0.110 ->
    0.076 m, wrists 123 -> 106 mm; held-out MPJPE-global 99.9 -> 57.7 mm, MPJPE-local 33.3 -> 30.3 mm."""
    anchor_pos_close_weight: float = 0.5
    anchor_pos_close_sigma: float = 0.05
    """m. Not BeyondMimic's: a third kernel on the anchor error, for the last centimetres. The installment-7 tracker
    (2026-12-25) leaves the five re-planned demos' wrists 59 mm from the plan, half of it a clip-constant offset of the
    whole body (the pelvis 19-43 mm behind, 7-51 mm to the side; docs/results.md, "Installment 7"); its anchor is 4.3
    cm from the plan's on average (p90 6.9), where the sigma-0.1 kernel still pays 0.81 of its maximum (0.74-0.89 per
    plan). At sigma 5 cm this one averages 0.50 there and still has a slope at the p90 (0.15 at 6.9 cm); at 3 cm it
    would average 0.24 and be flat beyond 6 cm. Committed before training (no GPU time was left that session)."""
    anchor_ori_weight: float = 0.5
    anchor_ori_sigma: float = 0.4
    """rad."""
    body_pos_weight: float = 1.0
    body_pos_sigma: float = 0.3
    """m, bodies re-anchored on the robot's anchor (x, y, yaw)."""
    body_pos_fine_weight: float = 0.5
    body_pos_fine_sigma: float = 0.1
    """m. Not BeyondMimic's: the same re-anchored body error under a narrow kernel, as `anchor_pos_fine` is for the
    anchor. At sigma 0.3 the posture kernel is 0.98 of its maximum at the tracker's errors (installment 4: MPJPE-local
    28-44 mm, the wrists 43 mm from the demos' plans in the pelvis frame), so it no longer asks for the last few cm:
    SONIC's 29 mm and the demos' 50 mm wrists (issue 29) are both inside that flat top. At sigma 0.1 a mean squared
    error of (4 cm)^2 costs 0.15 of this kernel."""
    wrist_pos_close_weight: float = 0.5
    wrist_pos_close_sigma: float = 0.05
    """m. Not BeyondMimic's: the two wrists' re-anchored error alone, where the hands go. Installment 8
    (`anchor_pos_close` trained) brought the demos' anchor in (4.4 -> 3.4 cm) and the other tracked bodies' re-anchored
    error down (24 -> 19 mm) while the wrists' grew (32 -> 40 mm, p90 57): `body_pos_fine`, averaged over 14 bodies,
    pays 0.92-0.94 of its maximum there and does not see two bodies. At sigma 5 cm this kernel pays 0.40-0.59 per plan
    (docs/results.md, "Installment 8"). Committed before training (no GPU time was left that session)."""
    body_ori_weight: float = 1.0
    body_ori_sigma: float = 0.4
    """rad."""
    body_lin_vel_weight: float = 1.0
    body_lin_vel_sigma: float = 1.0
    """m/s, world frame."""
    body_ang_vel_weight: float = 1.0
    body_ang_vel_sigma: float = 3.14
    """rad/s, world frame."""
    action_rate_weight: float = -0.1
    """On sum (a - a_prev)^2 of the raw actions."""
    joint_limit_weight: float = -10.0
    """On the L1 excursion of the body joints past the soft limits."""
    planted_foot_weight: float = 0.5
    planted_foot_sigma: float = 0.05
    planted_foot_speed: float = 0.1
    """m, m/s. Not BeyondMimic's: a kernel on the world xy distance of each foot from the reference's while the
    reference's foot is planted (moves slower than `planted_foot_speed`; a moving reference foot counts 1). The body
    kernels are re-anchored on the pelvis, so a foot that steps away from a planted reference foot costs only through
    the anchor (sigma 0.3 / 0.1 m). The installment-5 tracker stepped where the demos' plans keep both feet planted
    (docs/results.md, "Installment 5"): in three of the five plans a foot ends 4-9 cm from the plan's, with the pelvis
    27-75 mm behind. At sigma 5 cm a foot 5 cm off keeps 1/e of this kernel; a recovery step (10 cm or more) costs at
    most 0.5 per second, far less than a fall ends. On those rollouts (MuJoCo C) the kernel averages 0.50-0.75 on
    the three plans stepped away from (0.12-0.25 per second at 0.5) and 0.99-1.00 on the two whose feet stayed."""
    com_over_feet_weight: float = 0.5
    com_over_feet_sigma: float = 0.05
    """m. Not BeyondMimic's: a kernel on the horizontal offset of the whole-body centre of mass from the feet's
    midpoint, robot's against reference's (`wbm.rewards.tracking.com_over_feet_exp`). No other term asks for the
    lean itself: the posture kernels are re-anchored on the pelvis and the anchor kernels score the pelvis alone, and
    the installment-5 tracker on the five demos' plans (MuJoCo C, 2026-12-25) keeps its COM 1.4-4.0 cm further back
    over its feet than the plans (which lean 1.8-5.9 cm ahead on average, up to 7.2) and 1.1-5.2 cm to the side where
    it stepped: a 4.7 cm error on average (p90 7.2), the wrists 74 mm from the plan. At sigma 5 cm this kernel averages
    0.44 there (0.31-0.59 per plan), and still has a slope at the p90 error (0.14 at 7 cm), which sigma 3 cm has not
    (0.004)."""
    foot_slip_weight: float = -1.0
    foot_slip_contact_height: float = 0.01
    """m. Not BeyondMimic's: on sum |v_xy|^2 of the feet whose four sole spheres are all within this height of the
    floor (flat, planted; `wbm.motion.metrics` counts contact below the same 1 cm). The tracker of installment 4
    walked the 10-s, 1-m/s probe by shuffling: its planted feet slid 0.77 cm per 20-ms frame (0.39 m/s) against the
    plan's 0.04 (docs/results.md), a slide the body-velocity kernel (sigma 1 m/s, averaged over 14 bodies) barely
    sees. At -1.0 that slide costs 0.15 per second per foot, ~3% of the kernels' 6.0; mjlab's G1 velocity task puts
    -0.1 on its foot-slip term beside velocity-command rewards (no posture kernels to outweigh)."""
    soft_limit_factor: float = 0.9
    """Soft joint limits as a fraction of the range about its middle (IsaacLab default 0.9)."""
    scale_by_dt: bool = True
    """Multiply the reward by the control period (IsaacLab/mjlab convention)."""


@dataclasses.dataclass(frozen=True)
class TerminationOptions:
    """Failure terminations (BeyondMimic's, and the anchor's horizontal drift); a time-out or the end of the clip
    truncates instead."""

    anchor_z: float = 0.25
    """|z_anchor - z_anchor_ref| (m)."""
    anchor_xy: float = 0.5
    """|xy_anchor - xy_anchor_ref| (m), horizontal. Not BeyondMimic's (its terminations all measure heights and
    tilt): with those alone the tracker of 2026-12-24 "succeeded" on both held-out walks while its root ended 0.76
    and 1.31 m behind the walking reference (docs/results.md, installment 3), and a drift that never terminates
    never draws the failure-weighted sampling to the walks. 0.5 m: HumanoidVerse's (ASAP) default
    `termination_motion_far_threshold` for its "motion far" termination; the table-top clips' anchor stays within
    0.05-0.12 m on average."""
    anchor_gravity_z: float = 0.8
    """|g_b,z(robot anchor) - g_b,z(reference anchor)|: the z component of gravity in the
    anchor frame, i.e. the tilt difference (BeyondMimic's "anchor orientation error")."""
    end_effector_z: float = 0.25
    """|z_body - z_body_ref| of any end-effector body (m)."""
    end_effector_bodies: tuple[str, ...] = END_EFFECTOR_BODIES
    """Ankles and wrists (BeyondMimic)."""


@dataclasses.dataclass(frozen=True)
class SamplingOptions:
    """Where episodes start: 1-s bins of every clip, sampled by their failure rates.

    After each PPO iteration every bin's failure rate (terminations per env step spent in
    it) is folded into an EMA; the sampling weight of a bin is the rate smoothed over the
    `kernel_size` bins that follow it in the same clip (a fall at bin b is often caused
    earlier), times its number of start frames, mixed with `uniform_ratio` of the uniform
    distribution over frames (mjlab: uniform ratio 0.1, kernel lambda 0.8). mjlab keeps
    failure counts with a per-step EMA (alpha 0.001, i.e. ~0.024 per 24-step iteration);
    rates per visit are used here because starts are themselves sampled non-uniformly.
    """

    enabled: bool = True
    """False: uniform over all start frames."""
    bin_seconds: float = 1.0
    """Bin length (s; mjlab: 1 s)."""
    alpha: float = 0.05
    """EMA factor per PPO iteration."""
    kernel_size: int = 3
    """Bins the smoothing looks ahead (1 = no smoothing, mjlab's default)."""
    kernel_lambda: float = 0.8
    """Decay of the smoothing weights lambda^k (mjlab)."""
    uniform_ratio: float = 0.1
    """Share of the uniform distribution (mjlab)."""


@dataclasses.dataclass(frozen=True)
class TrackerEnvConfig:
    """The tracking task."""

    episode_seconds: float = 10.0
    """Time limit (s; BeyondMimic 10). The end of the clip also ends (truncates) an episode."""
    future_steps: tuple[int, ...] = (1, 2, 5, 10)
    """Reference frames the policy sees, in control steps ahead of the current frame; the
    first must be 1 (the action is centred on the next frame's joint positions)."""
    action_scale_factor: float = 0.25
    """Action scale per joint = factor x effort limit / kp (mjlab/BeyondMimic `G1_ACTION_SCALE`)."""
    tracked_bodies: tuple[str, ...] = TRACKED_BODIES
    """Bodies of the body reward terms and MPJPE (BeyondMimic's 14)."""
    anchor_body: str = c.ANCHOR_BODY
    """The anchor (BeyondMimic: torso_link)."""
    floor_contact_bodies: tuple[str, ...] = c.FOOT_BODIES
    """Bodies whose collision geoms touch the floor; every other robot geom is excluded
    (MJX pays for every candidate pair; a fall terminates the episode anyway). Measured with the shipped
    tracker in MuJoCo C (docs/benchmarks.md "Contact pairs that touch: tracker"): the 8 sole spheres touch in
    every state; no other geom on the 46 held-out clips and the 5 demos' plans; with the training's pushes x 3
    (31 of 46 clips fall) only the hands, in 0.05-0.11 % of the states before the termination fires (through
    the floor, up to 12 cm: those pairs are excluded); shins, torso and forearms never."""
    held_out_fraction: float = 0.1
    """Share of the library kept out of training (`wbm.motion.loaders.is_held_out`)."""
    physics: PhysicsOptions = dataclasses.field(default_factory=PhysicsOptions)
    randomization: RandomizationOptions = dataclasses.field(default_factory=RandomizationOptions)
    push: PushOptions = dataclasses.field(default_factory=PushOptions)
    reset: ResetOptions = dataclasses.field(default_factory=ResetOptions)
    obs_noise: ObsNoiseOptions = dataclasses.field(default_factory=ObsNoiseOptions)
    rewards: RewardOptions = dataclasses.field(default_factory=RewardOptions)
    terminations: TerminationOptions = dataclasses.field(default_factory=TerminationOptions)
    sampling: SamplingOptions = dataclasses.field(default_factory=SamplingOptions)

    @property
    def ctrl_dt(self) -> float:
        return self.physics.timestep * self.physics.substeps

    @property
    def fps(self) -> float:
        """Control (and reference) rate (Hz)."""
        return 1.0 / self.ctrl_dt

    @property
    def episode_steps(self) -> int:
        return max(1, int(round(self.episode_seconds / self.ctrl_dt)))


@dataclasses.dataclass(frozen=True)
class TrainOptions:
    """The host loop of `wbm train tracker`."""

    iterations: int = 3000
    """Learner iterations to reach (a resumed run continues toward it)."""
    seed: int = 0
    """Seed of parameters, envs and sampling."""
    checkpoint_every: int = 50
    """Iterations between checkpoints."""
    checkpoint_minutes: float | None = None
    """Also checkpoint when this many minutes passed since the last one (GPU installments: 1)."""
    keep_checkpoints: int = 3
    """Newest checkpoints kept (0 keeps all)."""
    iterations_per_call: int = 1
    """Learner iterations per jitted call (the host reports between calls)."""
    save_env_state: bool = False
    """Store the env batch in checkpoints (exact resume, ~100s of MB); off: a resume
    restarts the envs from fresh resets."""


@dataclasses.dataclass(frozen=True)
class TrackerConfig:
    """Everything `wbm train tracker` needs."""

    env: TrackerEnvConfig = dataclasses.field(default_factory=TrackerEnvConfig)
    ppo: PPOConfig = dataclasses.field(default_factory=ppo_config)
    train: TrainOptions = dataclasses.field(default_factory=TrainOptions)
    algo: str = "ppo"
    """The learner: "ppo" (the tracker's default, BeyondMimic) or "flashsac"."""
    flashsac: FlashSACConfig = dataclasses.field(default_factory=lambda: tracker_flashsac_config())
    """FlashSAC's config, used when algo is "flashsac"."""

    @property
    def learner(self) -> PPOConfig | FlashSACConfig:
        """The config of the learner `algo` names."""
        if self.algo == "ppo":
            return self.ppo
        if self.algo == "flashsac":
            return self.flashsac
        raise TrackerConfigError(f"TrackerConfig.algo is {self.algo!r}; expected 'ppo' or 'flashsac'")


def tracker_env_config() -> TrackerEnvConfig:
    """The training task (BeyondMimic defaults)."""
    return TrackerEnvConfig()


EVAL_EPISODE_SECONDS = 3600.0


def eval_env_config(cfg: TrackerEnvConfig) -> TrackerEnvConfig:
    """The same task without noise, randomization or pushes and without a time limit (an
    episode lasts its clip): start exactly on frame 0."""
    zero3 = (0.0, 0.0, 0.0)
    return dataclasses.replace(
        cfg,
        episode_seconds=EVAL_EPISODE_SECONDS,
        randomization=dataclasses.replace(cfg.randomization, enabled=False),
        push=dataclasses.replace(cfg.push, enabled=False),
        obs_noise=dataclasses.replace(cfg.obs_noise, enabled=False),
        reset=dataclasses.replace(
            cfg.reset, pos_noise=zero3, rot_noise=zero3, lin_vel_noise=zero3, ang_vel_noise=zero3, joint_pos_noise=0.0
        ),
    )


def tracker_ppo_config() -> PPOConfig:
    """BeyondMimic's PPO (MLP 512-256-128, 24 steps, lr 1e-3 adaptive, entropy 0.005, 4096 envs),
    with the auto-resets of an iteration drawn from one batch of resets made at its start
    (`reset_pool`): measured on the CPU (4 envs, 24 steps, best of 6) plain stepping ran
    394 env steps/s, a reset computed every step 308, the pool 360."""
    return dataclasses.replace(ppo_config(), reset_pool=True)


def tracker_flashsac_config() -> FlashSACConfig:
    """FlashSAC with the release's G1 recipe (`g1_flashsac_config`) and its action scale 10 (the tracker's
    actions are not scaled by the env). Replay: the Sharpa recipe's 4.19M transitions with fp32 observations,
    not G1's 10M in fp16."""
    return dataclasses.replace(
        g1_flashsac_config(), action_scale=10.0, buffer_capacity=4_194_304, replay_obs_dtype="float32", reset_pool=True
    )


def tracker_config() -> TrackerConfig:
    """The whole default configuration."""
    return TrackerConfig(env=tracker_env_config(), ppo=tracker_ppo_config(), train=TrainOptions())


class TrackerConfigError(WbmError, ValueError):
    """A tracker config field holds a value the task cannot run with."""


def validate_env_config(cfg: TrackerEnvConfig) -> None:
    """Raise `TrackerConfigError` naming the field."""
    if not cfg.future_steps or cfg.future_steps[0] != 1:
        raise TrackerConfigError(
            f"TrackerEnvConfig.future_steps={cfg.future_steps}: the first entry must be 1 "
            "(the action is centred on the next reference frame, which the policy reads from its observation)"
        )
    if any(b <= a for a, b in zip(cfg.future_steps[:-1], cfg.future_steps[1:])):
        raise TrackerConfigError(f"TrackerEnvConfig.future_steps={cfg.future_steps}: expected strictly increasing steps")
    if cfg.anchor_body not in cfg.tracked_bodies:
        raise TrackerConfigError(f"TrackerEnvConfig.anchor_body={cfg.anchor_body!r} must be one of tracked_bodies")
    missing = [b for b in cfg.terminations.end_effector_bodies if b not in cfg.tracked_bodies]
    if missing:
        raise TrackerConfigError(f"TerminationOptions.end_effector_bodies {missing} are not in tracked_bodies")
    if c.ROOT_BODY not in cfg.tracked_bodies:
        raise TrackerConfigError(f"TrackerEnvConfig.tracked_bodies must contain the root {c.ROOT_BODY!r} (local MPJPE)")
    if cfg.physics.substeps < 1 or not cfg.physics.timestep > 0:
        raise TrackerConfigError(f"PhysicsOptions: substeps {cfg.physics.substeps} / timestep {cfg.physics.timestep} invalid")
    lo, hi = cfg.push.interval_s
    if not 0 < lo <= hi:
        raise TrackerConfigError(f"PushOptions.interval_s={cfg.push.interval_s}: expected 0 < low <= high")
    s = cfg.sampling
    if s.bin_seconds <= 0 or s.kernel_size < 1 or not 0 < s.alpha <= 1 or not 0 <= s.uniform_ratio <= 1:
        raise TrackerConfigError(f"SamplingOptions {s}: need bin_seconds > 0, kernel_size >= 1, 0 < alpha <= 1, 0 <= uniform_ratio <= 1")
    if not 0 < cfg.rewards.soft_limit_factor <= 1:
        raise TrackerConfigError(f"RewardOptions.soft_limit_factor={cfg.rewards.soft_limit_factor}: expected in (0, 1]")


# ---------------------------------------------------------------------------
# JSON round trip (checkpoint metadata)
# ---------------------------------------------------------------------------


def _from_dict(cls, data: dict[str, Any], where: str):
    hints = typing.get_type_hints(cls)
    names = {f.name for f in dataclasses.fields(cls)}
    unknown = set(data) - names
    if unknown:
        raise TrackerConfigError(f"{where}: unknown {cls.__name__} fields {sorted(unknown)}")
    values = {}
    for f in dataclasses.fields(cls):
        if f.name not in data:
            continue
        v = data[f.name]
        hint = hints[f.name]
        if dataclasses.is_dataclass(hint):
            v = _from_dict(hint, v, f"{where}.{f.name}")
        elif isinstance(v, list):
            v = tuple(v)
        values[f.name] = v
    return cls(**values)


def env_config_to_dict(cfg: TrackerEnvConfig) -> dict[str, Any]:
    return dataclasses.asdict(cfg)


def env_config_from_dict(data: dict[str, Any], where: str = "tracker config") -> TrackerEnvConfig:
    """Inverse of `env_config_to_dict` (lists become tuples); unknown fields are an error."""
    return _from_dict(TrackerEnvConfig, data, where)


def config_differences(a: Any, b: Any, prefix: str = "") -> list[str]:
    """`field: a -> b` for every leaf field that differs between two configs of one class."""
    out = []
    for f in dataclasses.fields(a):
        va, vb = getattr(a, f.name), getattr(b, f.name)
        if dataclasses.is_dataclass(va):
            out += config_differences(va, vb, f"{prefix}{f.name}.")
        elif va != vb:
            out.append(f"{prefix}{f.name}: {va!r} -> {vb!r}")
    return out
