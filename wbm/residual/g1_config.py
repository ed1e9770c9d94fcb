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
    """Weight of every reward term of the G1 task (logged as `reward/<name>`); every term is also multiplied
    by the control step dt (0.02 s), as the release's `score = frame_dt x sum(w x term)`.

    The release's G1 objective (facts, "G1 + Dex3 residual of the release"; `objectives/recon_body.py`):
    termination -300, action rate -1e-4, action -1e-6, soft joint limits -1e-3, pelvis position and
    orientation 1 / 1, body joints 5, object position 1, progress 1, palm (wrist) position and orientation
    1 / 1, force closure 5 gated by the human's contacts (the `force_closure` variant). The `cws` variant
    swaps force closure for the Sharpa task's contact terms (CWS 10, missed -1, unintended -10); the
    release publishes no CWS recipe for the G1 (docs/results.md says why these weights).
    """

    pelvis_pos: float = 1.0
    """Pelvis position, exp(-|dp|^2 / 0.3^2) (release 1)."""
    pelvis_rot: float = 1.0
    """Pelvis orientation, exp(-angle^2 / 0.4^2) (release 1)."""
    body: float = 5.0
    """The 29 body joints vs the plan (+ the reset offsets), exp(-sum of squared errors / 1.0^2) (release 5)."""
    object_pos: float = 1.0
    """Object position, exp(-|dp|^2 / 0.2^2), mean over parts (release 1)."""
    object_rot: float = 0.0
    """Object orientation, exp(-angle^2 / 0.4^2), mean over parts (ours, off: the release's G1 objective has no
    object orientation term). Why it exists: the second GPU run's `cws` policy tilted the box past 40 deg
    (frames 149-161), which no G1 term saw (docs/results.md, "Second G1 GPU run"); `--g1.weights.object-rot` turns it on."""
    progress: float = 1.0
    """Fraction of the episode's reference covered, (f - f0) / (T - 1 - f0) (release 1)."""
    palm_pos: float = 1.0
    """Both wrists' positions vs the plan's, exp(-sum over hands |dp|^2 / 0.2^2) (release "palm" 1)."""
    palm_rot: float = 1.0
    """Both wrists' orientations, exp(-sum over hands angle^2 / 0.4^2) (release 1)."""
    cws: float = 10.0
    missed: float = -1.0
    unintended: float = -10.0
    force_closure: float = 0.0
    """Force closure of each hand the human uses at the frame, mean over those hands (off for `cws`; release 5)."""
    position: float = 0.0
    soft_joint_limit: float = -1e-3
    """Sum over the 43 joints of the excursion beyond 90 % of the joint range, rad (release -1e-3)."""
    action_rate: float = -1e-4
    """Squared change of the action a = 10 tanh(u) (release -1e-4)."""
    action: float = -1e-6
    """Squared action a (release -1e-6)."""
    termination: float = -300.0
    """On a terminating step (release -300)."""

    FORCE_CLOSURE_VARIANT: ClassVar[float] = 5.0
    """Release, G1: force closure 5 (mean over the hands the human uses)."""
    FORCE_CLOSURE_UNINTENDED: ClassVar[float] = 0.0
    """The release's G1 objective has no unintended-contact term."""


G1_TERM_NAMES = tuple(f.name for f in dataclasses.fields(G1RewardWeights))

# The release's G1 VOC schedule (`configs/curriculum/recon_body_flash_sac.yaml`: a fixed curriculum whose
# change points are fractions of the 350M-step run): 1 -> 0.75 -> ... -> 0, reaching 0 at 60 %.
G1_VOC_SCALES = (1.0, 0.75, 0.5, 0.25, 0.1, 0.05, 0.0)
G1_VOC_CHANGE_FRACTIONS = (0.1, 0.2, 0.3, 0.4, 0.5, 0.6)
G1_FRAME0_FRACTIONS = (0.825, 0.875)
G1_FRAME0_PROBS = (0.25, 0.5)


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
    tracker_command: str | None = None
    """A plan-format file of the same plan whose body joints the tracker is fed instead of the plan's
    (`wbm.residual.shaping`: shaped so that the tracker's wrists land on the plan's): the tracker's window and
    the reset's body joints read it; the plan stays the target of every reward term (the body joints' included:
    `G1ResidualEnv.ref_body_joints` says why), of the evaluation and of the residual's own observation. None:
    the plan itself (`--g1.tracker-command`)."""
    contact_reward: str = "cws"
    weights: G1RewardWeights = dataclasses.field(default_factory=G1RewardWeights)
    human_contacts: bool = True
    """Use the demo's human contacts. Off is the video-reference case (a demo with poses and no contacts): the
    task is given none (the reference's contact masks and support zeroed, so the critic's contact terms and
    every logged contact score see none either), and force closure is each hand's own grasp summed over the
    hands (`per_hand`: the release's "force closure 5 per hand", which needs no human contact) instead of the
    human-gated mean. Only the `force_closure` and `none` variants can run so: CWS, missed, unintended and
    position are scored against the human's contacts."""

    # --- actions (release `runtime/actions/sonic.py`; the learner gives a = 10 tanh(u)) ---
    body_residual_scale: float = 0.15
    """Body residual per unit action, in units of the tracker's own action scale (0.25 effort / kp per joint,
    `TrackerSpec.action_scale`): body target = tracker's + 0.15 a x 0.25 effort / kp, i.e. the residual is
    added to the tracker's raw action (release). Per unit a: 0.082 rad at the hips' pitch/yaw and the waist
    yaw, 0.053 at the hip roll and knees, 0.046 at the ankles and waist roll/pitch, 0.066 at the shoulders,
    elbows and wrist roll, 0.011 at the wrist pitch/yaw; at |a| = 10, 0.11-0.82 rad (before: 0.5 rad per
    unit for every joint). No smoothing (release: none; the Sharpa task's filter is Sharpa's)."""
    finger_scale: float = 0.15
    """Dex3 residual per unit action (rad), added to the finger reference: +-1.5 rad at |a| = 10 (release)."""

    # --- reward kernels (release `objectives/recon_body.py`) ---
    pelvis_pos_sigma: float = 0.3
    pelvis_rot_sigma: float = 0.4
    body_sigma: float = 1.0
    """rad, on the summed squared error of the 29 body joints."""
    object_pos_sigma: float = 0.2
    """m (release 0.2). Measured in MuJoCo C on box_lift (`benchmarks/g1_feasibility.py --terms`, docs/results.md
    "What pays for a lift"): the scripted residual's full 15 cm lift earns +0.66 per episode over no lift at all
    at 0.2 (weight 1), +1.15 at 0.1, against +28.8 from its contacts at CWS weight 10 and -9.65 on the body
    term: the object barely pays."""
    palm_pos_sigma: float = 0.2
    palm_rot_sigma: float = 0.4
    soft_limit_factor: float = 0.9
    """The soft joint limits span 90 % of each joint's range, centred."""
    position_sigma: float = 0.03
    """m: contact-location reward (as Sharpa's; the `position` variant only)."""
    object_rot_sigma: float = 0.4
    """rad: the object orientation kernel (as the release's pelvis and palm orientation kernels)."""

    # --- terminations (release `lifecycle/termination.py`) ---
    max_pelvis_pos_err: float = 0.70
    """m, pelvis position (3-D) vs the plan's."""
    max_pelvis_rot_err: float = 1.5
    """rad, pelvis orientation vs the plan's."""
    max_palm_pos_err: float = 0.15
    """m, either wrist (`*_wrist_yaw_link`, our "palm") vs the plan's; masked after a reset (below)."""
    max_palm_rot_err: float = 1.5
    """rad, either wrist's orientation; masked after a reset."""
    max_object_pos_err: float = 0.10
    """m, any object part; masked after a reset."""
    max_object_rot_err: float = 1.5
    """rad, any object part; masked after a reset (release 1.5; the evaluation fails a frame at 40 deg =
    0.70 rad, `wbm.residual.metrics.FAIL_ROT`, which `--g1.max-object-rot-err 0.70` makes a termination)."""
    termination_mask_steps: int = 50
    """The palm and object terminations are off for the first 50 control steps of every episode (release)."""

    # --- resets (release `lifecycle/reset.py`, ReconBody) ---
    hold_steps: int = 50
    """N: control steps the reference is held at the reset frame (1 s at 50 Hz, release) while the robot
    settles; the reference advances one frame a step after it."""
    voc_ramp_steps: int = 10
    """The VOC is 1 for the first N - 10 = 40 steps of the hold, then linear to the curriculum's scale over 10."""
    offset_decay_steps: int = 40
    """The reset offsets (shoulder yaw, open fingers) decay linearly to 0 over 40 steps (release: hold - ramp)."""
    shoulder_yaw_spread: float = 0.2
    """rad added to the left shoulder yaw, subtracted from the right one, at a held reset (release +-0.2)."""
    open_fingers: bool = True
    """A held reset starts the fingers fully open (q = 0) and closes them onto the reference as the offset
    decays (release)."""
    voc_scales: tuple[float, ...] = G1_VOC_SCALES
    """The VOC schedule's scales (release G1)."""
    voc_change_fractions: tuple[float, ...] = G1_VOC_CHANGE_FRACTIONS
    """Fractions of the planned env steps where `voc_scales[1:]` take effect (release G1: VOC 0 from 60 %)."""
    voc_gate: bool = False
    """Hold each VOC stage until the contact reward converges (Sharpa's rule); the release's G1 curriculum is
    fixed (off)."""
    frame0_fractions: tuple[float, ...] = G1_FRAME0_FRACTIONS
    """From these fractions of the plan..."""
    frame0_probs: tuple[float, ...] = G1_FRAME0_PROBS
    """...this share of episodes starts at frame 0 without a hold or offsets (deployment-exact starts;
    release: 25 % from 82.5 %, 50 % from 87.5 %)."""

    # --- physics (facts, G1 recipe: 50 Hz x 4 substeps of 5 ms, 1x speed) ---
    substeps: int = 4
    solver: str = "newton"
    iterations: int = 8
    """Newton iterations: the tracker's 3 hold only the 8 sole contacts; with finger-object contacts we
    use the Sharpa task's 8/8 (measured stable there; not re-measured on the G1; release: 100 / 50)."""
    ls_iterations: int = 8
    hand_table_collision: bool = False
    """Collide the Dex3 hands with the table (off, as Sharpa's: the references press into it). box_lift has
    30 candidate collision pairs with both switches off, 50 with this one on."""
    body_object_collision: bool = False
    """Collide the shins, torso and forearms with the objects (off: only the 14 hand links touch objects;
    the contact rewards read the hand links alone). On: 43 candidate pairs on box_lift instead of 30."""
    object_floor_collision: bool = True
    """Collide the objects with the floor (1 pair per part; box_lift: 4 MJX contact slots and 16 constraint rows
    of 54 / 216). Kept although the box never touched the floor in the measured MuJoCo C runs (the tracker alone
    and the scripted grasp, 4 evaluation episodes each, 1 cm object noise: `benchmarks/contact_pairs.py`,
    docs/benchmarks.md "Contact pairs that touch"): the table is a slab with an edge, and evaluation episodes
    run on after a drop, where a box falling through the floor would change the error means (MPPE, SP-SR).
    Training ends an episode 10 cm off the reference, long before a box could reach the floor, so a run may
    turn it off."""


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
    for k in ("voc_scales", "voc_change_fractions", "frame0_fractions", "frame0_probs"):
        if k in values:
            values[k] = tuple(float(x) for x in values[k])
    return G1ResidualConfig(**values)


def g1_residual_config(demo: str, plan: str, contact_reward: str = "cws", **overrides: Any) -> G1ResidualConfig:
    """The G1 task of `demo` and its `plan` with the weights of `contact_reward`; `overrides` replace any other field."""
    if contact_reward not in CONTACT_VARIANTS:
        raise ValueError(f"contact reward {contact_reward!r} is not one of {CONTACT_VARIANTS}")
    weights = contact_reward_weights(contact_reward, overrides.pop("weights", None) or G1RewardWeights())
    return G1ResidualConfig(demo=str(demo), plan=str(plan), contact_reward=contact_reward, weights=weights, **overrides)
