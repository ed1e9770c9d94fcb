"""Configuration of the bimanual Sharpa residual task (pure dataclasses: no jax at import).

Numbers follow `shared/facts/reference_numbers.md` (CHORD paper and public
release) where it gives them; every other default says so and why.

Reward weights are **data**, not code: `RewardWeights` is written into the
env's curriculum pytree (`weights_to_curriculum`), so the contact-reward
variants (`cws`, `force_closure`, `position`, `none`) differ only in numbers
and `jax.vmap` can train them side by side in one compiled program. Every
term is computed for every variant (the contact readout and the robot's
support are needed by the CWS metric anyway); a variant switches terms off by
a zero weight.
"""

from __future__ import annotations

import dataclasses
import json
from typing import Any, ClassVar, Literal

CONTACT_VARIANTS = ("cws", "force_closure", "position", "none")
EVAL_OBJECT_NOISE = 0.01  # m. The release evaluates with the objects on their reference (0), where a deterministic
# policy repeats one rollout: every "4 episodes" of 2026-12-23 measured one (MJX and MuJoCo C). 1 cm, the noise of
# issue 26's table, makes the episodes differ; `--object-noise 0` is the release's deterministic case.


@dataclasses.dataclass(frozen=True)
class ResidualEvalConfig:
    """How `wbm.residual.evaluate.evaluate_checkpoint` evaluates a checkpoint (`wbm eval residual`'s options)."""

    sim: Literal["mujoco_c", "mjx"] = "mujoco_c"
    """Simulator: MuJoCo C (the reference simulator, one episode after another) or MJX (all episodes at once)."""
    episodes: int = 4
    """Evaluation episodes."""
    steps: int | None = None
    """Cap on the episode length (control steps); default: the whole reference."""
    object_noise: float = EVAL_OBJECT_NOISE
    """Uniform x/y offset of the objects at the start (m; 1 cm: the episodes differ); 0 (the release's protocol)
    makes the episodes identical."""
    seed: int = 0
    """Seed of the episodes' initial offsets."""
    rollout_episodes: int = 4
    """Episodes written to rollout.npz."""
    contacts: bool = True
    """Record the robot's contacts in the rollout."""


@dataclasses.dataclass(frozen=True)
class RewardWeights:
    """Weight of every reward term (the env logs each weighted term as `reward/<name>`).

    Release weights (facts, "Contact wrench space"): CWS 10, missed -1,
    unintended -10, termination -100, action rate -0.005, action -0.002; the
    release's Sharpa task and imitation terms: object keypoints 20 (Laplacian
    kernel), imitation of the retargeted hand 0.25 + 0.25 (read here as the
    wrist pose, split evenly into position and orientation, and the fingers),
    so the object task dominates imitation 40x. The Gaussian object
    position/orientation and relative-pose kernels stay available at weight 0:
    they have almost no gradient beyond ~10 cm (`exp(-d^2 / 0.05^2)` is 0.018
    at 10 cm) where the Laplacian kernel still pulls (`exp(-d / 0.1)`: 0.37).
    """

    object_keypoints: float = 20.0
    """Object task: 6 body-local keypoints at +-1 m per part, `exp(-mean distance / 0.1)` (release: 20)."""
    object_pos: float = 0.0
    """Object part position, Gaussian kernel (ours; off: the keypoint term is the release's task)."""
    object_rot: float = 0.0
    """Object part orientation, Gaussian kernel (ours; off, as object_pos)."""
    relative: float = 0.0
    """Relative pose of object pairs, gated by the demo's interaction phases (ours; not in the release's
    Sharpa reward: the per-part keypoint term already tracks every part)."""
    wrist_pos: float = 0.125
    """Imitation: wrist positions vs the retargeted reference (release: wrist 0.25, split with wrist_rot)."""
    wrist_rot: float = 0.125
    """Imitation: wrist orientations."""
    fingers: float = 0.25
    """Imitation: finger joints (release: 0.25)."""
    cws: float = 10.0
    """Contact wrench space matching (release: 10)."""
    missed: float = -1.0
    """Human-active directions the robot misses (release: -1)."""
    unintended: float = -10.0
    """Touching parts the human does not (release: -10)."""
    force_closure: float = 0.0
    """Fraction of directions the robot's grasp resists (reduced objective; off for `cws`)."""
    position: float = 0.0
    """Contact-location matching, DexMachina-style (the ablation; off for `cws`)."""
    action_rate: float = -0.005
    """Squared change of the raw action (release: -0.005)."""
    action: float = -0.002
    """Squared raw action (release: -0.002)."""
    termination: float = -100.0
    """On a terminating step (release: -100)."""

    FORCE_CLOSURE_VARIANT: ClassVar[float] = 10.0
    """Weight of `force_closure` in the `force_closure` variant (the CWS weight it replaces; ours)."""
    FORCE_CLOSURE_UNINTENDED: ClassVar[float] = -10.0
    """Weight of `unintended` in the `force_closure` variant (the release's CWS objective keeps it)."""


TERM_NAMES = tuple(f.name for f in dataclasses.fields(RewardWeights))
CONTACT_TERMS = ("cws", "missed", "unintended", "force_closure", "position")
WEIGHT_PREFIX = "w/"


def contact_reward_weights(variant: str, base: RewardWeights | None = None) -> RewardWeights:
    """`base` (default `RewardWeights()`) with the contact terms of `variant`.

    * `cws`: the release's CWS 10, missed -1, unintended -10.
    * `force_closure`: force closure `type(base).FORCE_CLOSURE_VARIANT` (10 for
      Sharpa, the CWS weight it replaces, as `wbm.rewards.force_closure_contact_config`;
      5 for the G1, the release's) and unintended `type(base).FORCE_CLOSURE_UNINTENDED`
      (-10 for Sharpa; 0 for the G1, whose release objective has none).
    * `position`: contact-location matching 10 alone (the paper's
      "position-only" ablation).
    * `none`: no contact reward.
    """
    base = RewardWeights() if base is None else base
    zero = {k: 0.0 for k in CONTACT_TERMS}
    table = {
        "cws": dict(zero, cws=10.0, missed=-1.0, unintended=-10.0),
        "force_closure": dict(
            zero, force_closure=type(base).FORCE_CLOSURE_VARIANT, unintended=type(base).FORCE_CLOSURE_UNINTENDED
        ),
        "position": dict(zero, position=10.0),
        "none": zero,
    }
    if variant not in table:
        raise ValueError(f"contact reward {variant!r} is not one of {CONTACT_VARIANTS}")
    return dataclasses.replace(base, **table[variant])


def weights_to_dict(w) -> dict[str, float]:
    """`{"w/<term>": weight}` of a `RewardWeights` or `G1RewardWeights`: the curriculum entries the env reads."""
    return {WEIGHT_PREFIX + f.name: float(getattr(w, f.name)) for f in dataclasses.fields(w)}


@dataclasses.dataclass(frozen=True, kw_only=True)
class ContactWrenchSettings:
    """The contact-wrench-space and force-closure settings both residual tasks share (facts: "Contact
    wrench space"); a task config inherits them (keyword-only fields, after the task's own)."""

    num_directions: int = 512
    """Basis directions per part (b = 512)."""
    cone_mu: float = 0.1
    """Friction coefficient of the polyhedral cone (release: 0.1)."""
    cone_edges: int = 8
    """Edges of the cone (d = 8), plus the normal."""
    basis_seed: int = 0
    """Seed of the per-part basis shared by human and robot."""
    cws_beta: float = 0.1
    cws_var: float = 0.1
    cws_mode: str = "per_direction"
    """CWS kernel: "per_direction" (release) or "paper" (eq. 3)."""
    active: float = 1e-3
    """Support above which a direction is active."""
    force_closure_eps: float = 0.01


@dataclasses.dataclass(frozen=True, kw_only=True)
class VocCurriculumSettings:
    """The gate of the virtual-object-controller curriculum both residual tasks share (`wbm.sim.voc`:
    release gains; the schedule scaled to the run)."""

    voc_min_updates: int = 10
    """Iterations before the contact reward can count as converged. wbm.sim.voc's default (50) is
    tuned for 2500-iteration runs; our GPU runs are ~100 iterations."""
    voc_fast_rate: float = 0.3
    voc_slow_rate: float = 0.1
    voc_rel_tol: float = 0.05
    voc_abs_tol: float = 0.05
    """Converged when the fast and slow averages of the gate metric agree within 5 % (or 0.05 reward)."""
    voc_max_hold: float = 2.0
    """A stage is held for convergence at most this multiple of its scheduled length, so that a
    short run still reaches VOC 0 (ours; `inf` = hold forever, the paper's rule)."""


@dataclasses.dataclass(frozen=True)
class SharpaResidualConfig(ContactWrenchSettings, VocCurriculumSettings):
    """Everything that defines the bimanual Sharpa residual task of one demo (the contact-wrench and VOC
    gate fields come from `ContactWrenchSettings` and `VocCurriculumSettings`)."""

    demo: str
    """Path of the demo.npz; its retargeted hands are `<demo>.sharpa_ref.npz` beside it."""
    contact_reward: str = "cws"
    """Default contact-reward variant of the env (`CONTACT_VARIANTS`); a training run may override it per variant."""
    weights: RewardWeights = dataclasses.field(default_factory=RewardWeights)
    """Reward weights (the contact entries are replaced by `contact_reward`'s)."""

    # --- actions (facts: "Actions, control, termination (Sharpa, release)") ---
    wrist_pos_scale: float = 0.05
    """Wrist position residual per unit action (m)."""
    wrist_rot_scale: float = 0.15
    """Wrist orientation residual per unit action (rad, rotation vector in the world frame)."""
    finger_scale: float = 0.15
    """Finger joint residual per unit action (rad)."""
    wrist_pos_clip: float = 0.2
    """Clip of the wrist position residual (m). The release lists clips 0.2 / 1.0 / 1.0; we read them in
    the residual's units (0.2 m, 1.0 rad, 1.0 rad): a clip of the raw action at 0.2 would cap the wrist
    residual at 1 cm, below what the 0.15 m termination leaves room for."""
    wrist_rot_clip: float = 1.0
    """Clip of the wrist orientation residual (rad, norm of the rotation vector)."""
    finger_clip: float = 1.0
    """Clip of each finger residual (rad)."""
    action_smoothing: float = 0.3
    """Weight of the previous applied action: `applied = 0.3 previous + 0.7 new` (release `filter_residual`:
    under one step of lag)."""
    playback_speed: float = 0.5
    """Demo seconds per reference second: the release plays the reference at 0.5x (each 20 Hz control step
    advances the demo by 25 ms)."""

    # --- reward kernels ---
    object_keypoint_offset: float = 1.0
    """m: the 6 body-local keypoints of the object task sit at +-1 m along each part axis (release)."""
    object_keypoint_scale: float = 0.1
    """m: Laplacian kernel `exp(-mean keypoint distance / 0.1)` of the object task (release)."""
    # The sigmas below are ours (the facts give none).
    object_pos_sigma: float = 0.05
    """m: the object reward falls to 1/e at 5 cm (the termination is at 10 cm)."""
    object_rot_sigma: float = 0.3
    """rad: 1/e at 17 deg (termination at 0.5 rad)."""
    relative_pos_sigma: float = 0.05
    relative_rot_sigma: float = 0.3
    wrist_pos_sigma: float = 0.05
    """m: one full residual unit (0.05 m) of wrist offset costs 1 - 1/e of the wrist reward."""
    wrist_rot_sigma: float = 0.3
    finger_sigma: float = 0.3
    """rad, RMS over the hand's 22 joints."""
    position_sigma: float = 0.03
    """m: contact-location reward `exp(-mean nearest distance / sigma)` (DexMachina-style; ours)."""

    # --- terminations (facts) ---
    max_wrist_pos_err: float = 0.15
    """m, either wrist vs its reference."""
    max_object_pos_err: float = 0.10
    """m, any object part vs its reference."""
    max_object_rot_err: float = 0.5
    """rad, any object part vs its reference."""

    # --- resets (facts: "Virtual object controller and curriculum") ---
    max_close_factor: float = 0.7
    """Fingers start at `open + u (ref - open)` = `u ref` (the open pose is 0), u ~ U[0, 0.7): 0-70 % closed
    toward the reference, never fully closed (release)."""
    late_frame0_prob: float = 0.5
    """Late in training, this fraction of episodes starts at frame 0..."""
    late_fraction: float = 0.2
    """...during the last `late_fraction` of the planned env steps (release: the last ~50M of 250M)."""

    # --- perturbations (facts: "wrenches sampled from the human wrench matrix") ---
    perturb_probability: float = 0.02
    """Chance per control step that a perturbation starts (ours)."""
    perturb_min_steps: int = 2
    perturb_max_steps: int = 10
    perturb_force_frac: tuple[float, float] = (0.05, 0.3)
    """Magnitude of a perturbation force as a fraction of the part's weight, uniform (ours: up to 30 %)."""

    # --- physics (facts: 20 Hz, 5 substeps, implicitfast, pyramidal, impratio 20) ---
    substeps: int = 5
    solver: str = "newton"
    iterations: int = 8
    """Newton iterations (release: 100 with 50 line-search steps; MJX pays for every one, ~10x). Measured in
    MuJoCo C (`benchmarks/sharpa_solver.py`, docs/benchmarks.md): replaying all 5 shipped demos at 0.5x with
    zero residual, 8/8 and 100/50 move the objects within 1.1 cm of each other at VOC 1 (mean gap <= 0.11 cm;
    error to the reference 0.77-1.86 cm under both). At VOC 0 the open-loop replays drop the objects under
    both budgets (10-32 cm off the reference) and the falling objects part by up to 9 cm, but the two
    budgets' largest errors to the reference differ by <= 0.75 cm; no replay diverged. Earlier, on box_lift
    at VOC 1: 2/4 and 4/8 (and 4/16) diverge within 2 s (the palms squeeze the box); 8/8 also ran 48
    random-action episodes on box_lift, lid_open_close and pour without a non-finite state."""
    ls_iterations: int = 8
    hand_self_collision: bool = True
    """Hand-hand and inter-finger collision pairs (`robots.sharpa.model.self_collision_pairs`); the release
    keeps hand self-collision on. Off: the hands and fingers pass through each other. The 49 hand-hand pairs
    never touched in the measured runs (the box_lift policy, its noisy twin, the five demos' zero-residual
    replays: docs/benchmarks.md "Contact pairs that touch") and are kept all the same: the release has them
    and a two-handed task (a handover) needs them."""
    inter_finger_collision: bool = True
    """With `hand_self_collision`, the neighbouring fingers of each hand collide through their middle phalanges
    (the thumb: its proximal), 2 x 5 pairs. Kept: with the shipped box_lift policy plus N(0, 0.3) action noise
    under the training curriculum (what exploration visits) they touched in 3.7 % of the physics states, up to
    3 mm deep (`benchmarks/contact_pairs.py`, docs/benchmarks.md "Contact pairs that touch"); never in its
    evaluation episodes or in the five demos' zero-residual replays."""
    inter_finger_tip_collision: bool = False
    """With `inter_finger_collision`, the neighbouring fingers' fingertips too (2 x 15 more pairs; the set the
    shipped policy trained with). Off: in that noisy run they touched in 3 of 3,863 states, at most 0.6 mm deep,
    and never in evaluation or the replays; off saves 30 MJX pairs and contact slots and 120 constraint rows
    (box_lift with `object_floor_collision` off: 137 -> 106 candidate pairs, nefc 804 -> 668), and the shipped
    policy's MuJoCo C evaluation (8 episodes, 1 cm object noise) is identical to the metric's last digit."""
    object_floor_collision: bool = False
    """Collide the objects with the floor. Off, under a "plane" table (`table_collision`), the pairs are dropped:
    the plane has no edge and no far side, so nothing resting on it reaches the floor (box_lift: 1 pair, 4 contact
    slots, 16 rows; never touched in any run). With a "box" table they stay whatever this says (a box can fall
    off a slab)."""
    hand_table_collision: bool = False
    """Collide the hands with the table. Off: the retargeted references penetrate the table
    (up to 2.8 cm in lid_open_close) and the pairs double MJX's candidate pairs (48 -> 94)."""
    table_collision: str = "plane"
    """What the objects collide with at the table (`wbm.sim.scene.TableSpec.collision`): "plane", an infinite
    plane at the top face, or "box", the slab. With "box", MJX's box-box collision repeats a tilted box's one
    corner contact 4 times (MuJoCo C: once): on box_lift, the first GPU run's cws policy's MJX actions replayed
    open loop lift the box to 0.985 m in MJX and to 0.944 m in MuJoCo C (9.6 cm apart); with "plane" MJX lifts
    it to 0.945 m and stays within 0.95 cm of C through frame 150 (the lift and the hold). A palm that presses the box more than the
    slab's 4 cm into it also makes MJX throw the box (258 rad/s, then a wrist at 17,600 rad/s: an MJX
    blow-up); the plane has no far side. With the plane, the policy's MJX episode replayed in C parts by at
    most 2.5 cm (mean 0.9), under the 3.5 cm (mean 1.5) that two C replays part by when the actions differ
    by N(0, 1e-4) (docs/results.md, `benchmarks/sharpa_replay_check.py`). The plane has no edge: with
    `hand_table_collision` the hands cannot go below the top anywhere either."""


def config_to_dict(cfg: SharpaResidualConfig) -> dict[str, Any]:
    """JSON-ready dict (tuples become lists)."""
    return json.loads(json.dumps(dataclasses.asdict(cfg)))


def config_from_dict(data: dict[str, Any], source: str = "config") -> SharpaResidualConfig:
    """Inverse of `config_to_dict`; unknown fields raise naming `source`."""
    fields = {f.name: f for f in dataclasses.fields(SharpaResidualConfig)}
    unknown = sorted(set(data) - set(fields))
    if unknown:
        raise ValueError(f"{source}: unknown SharpaResidualConfig fields {unknown}")
    values = dict(data)
    if "weights" in values:
        wf = {f.name for f in dataclasses.fields(RewardWeights)}
        bad = sorted(set(values["weights"]) - wf)
        if bad:
            raise ValueError(f"{source}: unknown RewardWeights fields {bad}")
        values["weights"] = RewardWeights(**values["weights"])
    if "perturb_force_frac" in values:
        values["perturb_force_frac"] = tuple(values["perturb_force_frac"])
    return SharpaResidualConfig(**values)


def sharpa_residual_config(demo: str, contact_reward: str = "cws", **overrides: Any) -> SharpaResidualConfig:
    """The task of `demo` with the weights of `contact_reward`; `overrides` replace any other field."""
    if contact_reward not in CONTACT_VARIANTS:
        raise ValueError(f"contact reward {contact_reward!r} is not one of {CONTACT_VARIANTS}")
    weights = contact_reward_weights(contact_reward, overrides.pop("weights", None))
    return SharpaResidualConfig(demo=str(demo), contact_reward=contact_reward, weights=weights, **overrides)
