"""Configuration of the G1 + Dex3 whole-body residual task (pure dataclasses: no jax at import).

Numbers follow `shared/facts/reference_numbers.md` ("Whole body", the G1
recipe of FlashCHORD, "Contact wrench space") where it gives them; every
other default says so and why. The reward weights are data written into the
curriculum, as for Sharpa (`wbm.residual.config`): the contact variants
(`cws`, `force_closure`, `position`, `none`) differ only in numbers.
"""

from __future__ import annotations

import dataclasses
import json
from typing import Any, ClassVar

from wbm.residual.config import CONTACT_VARIANTS, ContactWrenchSettings, VocCurriculumSettings, contact_reward_weights

DEFAULT_TRACKER = "data/checkpoints/tracker"


@dataclasses.dataclass(frozen=True)
class G1RewardWeights:
    """Weight of every reward term of the G1 task (logged as `reward/<name>`).

    Release (facts): CWS 10, missed -1, unintended -10 (summed over hands),
    force closure 5 per hand, termination -100, action rate -0.005, action
    -0.002; object keypoints 20 and imitation 0.25 + 0.25 are the release's
    Sharpa task terms, carried over (the G1's are not published).
    """

    object: float = 20.0
    """Object keypoints (6 per part at +-1 m), Laplacian kernel exp(-d / 0.1) (release, Sharpa: 20)."""
    body: float = 0.25
    """Imitation: the 29 body joints vs the plan (release, Sharpa imitation: 0.25)."""
    fingers: float = 0.25
    """Imitation: the 14 Dex3 joints vs the retargeted Dex3 reference (0.25)."""
    anchor_pos: float = 0.5
    """Anchor (torso) position, Gaussian (paper app. E; weight as BeyondMimic's 0.5, ours)."""
    anchor_rot: float = 0.5
    """Anchor orientation, Gaussian (BeyondMimic's 0.5, ours)."""
    cws: float = 10.0
    missed: float = -1.0
    unintended: float = -10.0
    force_closure: float = 0.0
    """Per hand, summed over hands (off for `cws`; 5 in the `force_closure` variant)."""
    position: float = 0.0
    action_rate: float = -0.005
    action: float = -0.002
    termination: float = -100.0

    FORCE_CLOSURE_VARIANT: ClassVar[float] = 5.0
    """Release, G1: force closure 5 per hand."""


G1_TERM_NAMES = tuple(f.name for f in dataclasses.fields(G1RewardWeights))


@dataclasses.dataclass(frozen=True)
class G1ResidualConfig(ContactWrenchSettings, VocCurriculumSettings):
    """Everything that defines the G1 + Dex3 residual task of one demo (the contact-wrench fields and the
    VOC gate are Sharpa's, `wbm.residual.config`; the VOC gains themselves are the G1's, `wbm.sim.voc`)."""

    demo: str
    """The demo.npz; its Dex3 fingers are `<demo>.dex3_ref.npz` beside it (`wbm data retarget --robot dex3`)."""
    plan: str
    """The plan.npz of the demo (`wbm plan DEMO`): the whole-body reference and the robot frame."""
    tracker: str = DEFAULT_TRACKER
    """The frozen tracker checkpoint (`wbm train tracker`): a checkpoint, its root or a run folder."""
    contact_reward: str = "cws"
    weights: G1RewardWeights = dataclasses.field(default_factory=G1RewardWeights)

    # --- actions (facts, "Whole body": 0.5 body, 0.15 fingers on the tracker's targets) ---
    body_scale: float = 0.5
    """Body joint residual per unit action (rad), added to the tracker's joint targets."""
    finger_scale: float = 0.15
    """Dex3 joint residual per unit action (rad), added to the retargeted finger reference."""
    action_ema: float = 0.7
    """Weight of the new action: applied = 0.3 x previous + 0.7 x new (release `filter_residual`)."""

    # --- reward kernels ---
    keypoint_offset: float = 1.0
    """m: the 6 keypoints of a part sit at +-1 m along its axes (release)."""
    keypoint_scale: float = 0.1
    """m: Laplacian kernel exp(-d / 0.1) on the mean keypoint distance (release)."""
    body_sigma: float = 0.3
    """rad, RMS over the 29 body joints (ours)."""
    finger_sigma: float = 0.3
    """rad, RMS over the 14 Dex3 joints (ours, as Sharpa's)."""
    anchor_pos_sigma: float = 0.3
    """m (BeyondMimic)."""
    anchor_rot_sigma: float = 0.4
    """rad (BeyondMimic)."""
    position_sigma: float = 0.03
    """m: contact-location reward (as Sharpa's)."""

    # --- terminations ---
    max_anchor_z_err: float = 0.25
    """m, |z - z_ref| of the torso anchor (BeyondMimic's anchor termination)."""
    max_anchor_gravity_z_err: float = 0.8
    """Tilt difference of the anchor, |g_z - g_z,ref| in the anchor frame (BeyondMimic)."""
    max_object_pos_err: float = 0.10
    """m, any object part (as Sharpa's, facts)."""
    max_object_rot_err: float = 0.5
    """rad, any object part."""

    # --- resets (facts, "Whole body": random frame, hold N, shoulder yaw opened by 0.5, VOC 1 for M < N) ---
    hold_steps: int = 25
    """N: control steps the reference is held at the reset frame (0.5 s at 50 Hz; ours, the paper gives no
    number) while the tracker settles the restored robot; the VOC warm-up (20 steps, M < N) runs inside it."""
    shoulder_yaw_open_factor: float = 0.5
    """Our reading of "shoulder yaw opened by offset factor 0.5": the shoulder-yaw reference starts at
    (1 - 0.5) x its value (halfway to neutral, the arms rotated out of the grasp) and returns to it
    linearly over the hold, so the hands close onto the object instead of starting inside it."""
    max_close_factor: float = 0.7
    """Fingers start at u x q_ref, u ~ U[0, 0.7) per hand (release; 0 = the open Dex3 hand)."""
    late_frame0_prob: float = 0.5
    late_fraction: float = 0.2

    # --- physics (facts, G1 recipe: 50 Hz x 4 substeps of 5 ms, 1x speed) ---
    substeps: int = 4
    solver: str = "newton"
    iterations: int = 8
    """Newton iterations: the tracker's 3 hold only the 8 sole contacts; with finger-object contacts we
    use the Sharpa task's 8/8 (measured stable there; not re-measured on the G1)."""
    ls_iterations: int = 8
    hand_table_collision: bool = False
    """Collide the Dex3 hands with the table (off, as Sharpa's: the references press into it). box_lift has
    30 candidate collision pairs with both switches off, 50 with this one on."""
    body_object_collision: bool = False
    """Collide the shins, torso and forearms with the objects (off: only the 14 hand links touch objects;
    the contact rewards read the hand links alone). On: 43 candidate pairs on box_lift instead of 30."""


def g1_config_to_dict(cfg: G1ResidualConfig) -> dict[str, Any]:
    return json.loads(json.dumps(dataclasses.asdict(cfg)))


def g1_config_from_dict(data: dict[str, Any], source: str = "config") -> G1ResidualConfig:
    """Inverse of `g1_config_to_dict`; unknown fields raise naming `source`."""
    fields = {f.name for f in dataclasses.fields(G1ResidualConfig)}
    unknown = sorted(set(data) - fields)
    if unknown:
        raise ValueError(f"{source}: unknown G1ResidualConfig fields {unknown}")
    values = dict(data)
    if "weights" in values:
        wf = {f.name for f in dataclasses.fields(G1RewardWeights)}
        bad = sorted(set(values["weights"]) - wf)
        if bad:
            raise ValueError(f"{source}: unknown G1RewardWeights fields {bad}")
        values["weights"] = G1RewardWeights(**values["weights"])
    return G1ResidualConfig(**values)


def g1_residual_config(demo: str, plan: str, contact_reward: str = "cws", **overrides: Any) -> G1ResidualConfig:
    """The G1 task of `demo` and its `plan` with the weights of `contact_reward`; `overrides` replace any other field."""
    if contact_reward not in CONTACT_VARIANTS:
        raise ValueError(f"contact reward {contact_reward!r} is not one of {CONTACT_VARIANTS}")
    weights = contact_reward_weights(contact_reward, overrides.pop("weights", None) or G1RewardWeights())
    return G1ResidualConfig(demo=str(demo), plan=str(plan), contact_reward=contact_reward, weights=weights, **overrides)
