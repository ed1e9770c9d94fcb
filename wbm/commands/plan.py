"""`wbm plan` (heavy imports stay inside `run`)."""

from __future__ import annotations

import dataclasses
import pathlib
from typing import Literal

import tyro

from wbm.errors import UsageError
from wbm.terminal import console as make_console

PLANS_DIR = pathlib.Path("runs/plans")


@dataclasses.dataclass(frozen=True)
class Plan:
    """Plan a G1 whole-body motion from a demo's, a hand trajectory's or a G1 clip's wrist trajectories; writes plan.npz."""

    demo: tyro.conf.Positional[pathlib.Path]
    """What to plan from: a demo.npz; a hand trajectory (a CSV with a `time,left_wrist_x,...` header or its npz,
    `wbm.motion.hand_traj`: wrist poses over time, hands untracked on some rows allowed); or a G1 motion clip
    (motion.npz, LAFAN1 / BONES-SEED G1 CSV: its wrists by forward kinematics)."""
    planner: Literal["inpaint", "ik"] = "inpaint"
    """Planner: `inpaint` = the masked-token inpainting model (`wbm/inpaint`); `ik` = whole-body placo IK (feet fixed, COM in the support polygon)."""
    checkpoint: pathlib.Path = pathlib.Path("data/checkpoints/inpaint")
    """Inpaint: model checkpoint folder (`wbm train inpaint`)."""
    decode_steps: int = 1
    """Inpaint: iterative decoding steps with cosine re-masking (1 = one argmax pass)."""
    refine: Literal["wholebody", "arms", "none"] = "wholebody"
    """Inpaint: post-processing toward the wrists: `wholebody` = the hybrid planner (a limited, smooth whole-body
    placo refinement of the network's output, `wbm.motion.refine`), `arms` = the older damped-least-squares arm
    steps, `none` = the network's raw output."""
    out: pathlib.Path | None = None
    """Output plan, an .npz (default: `runs/plans/<input name>.plan.npz`; the shipped folders stay as shipped)."""
    hand_ref: pathlib.Path | None = None
    """Demo: Dex3 hand joint reference (default: `<demo>.dex3_ref.npz` beside the demo if it exists, else the open hand)."""
    standoff: float | None = None
    """Metres, horizontally, from the robot's pelvis: to the objects' initial centroid for a demo (default 0.35);
    to the first wrists' midpoint for a hand trajectory (default 0.097, the standing G1's; the robot faces
    square to the line between the wrists, the left hand on its left); a G1 clip stands where its pelvis starts
    unless this is given."""
    robot_frame: tuple[float, float, float] | None = None
    """Hand trajectory or G1 clip: place the robot explicitly, `X Y YAW` (m, m, rad) of its frame (pelvis on the
    floor, facing +x) in the trajectory's world."""
    wrist_frame: Literal["g1", "mano"] | None = None
    """Hand trajectory: what its wrist orientations are (default: the file's `# wrist_frame:` line or npz field,
    else `g1`): `g1` = the G1 `*_wrist_yaw_link` (x along the fingers, palm toward -y left / +y right), `mano` =
    a human wrist as in a demo or a MANO hand tracker (x toward the middle knuckle, palm toward -z)."""
    scale: float = 1.0
    """Hand trajectory: scale the wrist positions about the floor point under the first wrists (an adult's
    motion on the 1.3 m G1: ~0.75); orientations unchanged."""
    iterations: int = 4
    """IK: QP iterations per frame."""
    posture_weight: float = 1e-4
    """IK: weight of the pull toward the standing keyframe."""
    torso_upright_weight: float = 1e-3
    """IK: weight keeping the torso upright (squat rather than stoop)."""
    self_collisions: bool = True
    """IK and the inpaint `wholebody` refinement: avoid self-collisions between arms, trunk and legs."""
    stepping: bool = True
    """IK and the inpaint `wholebody` refinement: where the wrist targets leave the reach of planted feet (the plan
    with planted feet leaves frames above 2 cm / 10 deg and the footstep planner's trigger fires), plan footsteps
    and move the feet and root (`wbm.motion.stepping`); the footsteps are printed and stored in the plan's meta."""
    strict: bool = False
    """Fail (exit status 1, nothing written) when any frame is unreachable."""

    def run(self) -> None:
        import numpy as np

        from wbm.fileio import check_output_file
        from wbm.motion.hand_traj import plan_input_kind
        from wbm.motion.ik import ik_config
        from wbm.motion.plan import save_plan
        from wbm.motion.refine import describe_residuals

        console = make_console()
        out = check_output_file(self.out_path(), (".npz",))  # before planning: a bad --out costs nothing
        kind = plan_input_kind(self.demo)
        if kind == "demo" and self.robot_frame is not None:
            raise UsageError(f"{self.demo}: --robot-frame places a hand trajectory or a G1 clip; a demo's robot "
                             f"faces its objects (--standoff)")
        if kind != "hand_traj" and (self.wrist_frame is not None or self.scale != 1.0):
            raise UsageError(f"{self.demo}: --wrist-frame and --scale go with a hand trajectory")
        if kind != "demo" and self.hand_ref is not None:
            raise UsageError(f"{self.demo}: --hand-ref goes with a demo; a hand trajectory carries its finger joints "
                             f"as left_hand_* / right_hand_* columns")
        cfg = ik_config(
            iterations=self.iterations,
            posture_weight=self.posture_weight,
            torso_upright_weight=self.torso_upright_weight,
            self_collisions=self.self_collisions,
            on_unreachable="report",
        )
        plan = self._plan_demo(cfg) if kind == "demo" else self._plan_targets(kind, cfg)
        bad = int(plan.unreachable.sum())
        known = plan.target_known
        residuals = describe_residuals(plan.wrist_pos_err, plan.wrist_rot_err, known, cfg.unreachable_pos_m,
                                       cfg.unreachable_rot_rad)
        given = ""
        if known is not None:
            given = f", targets given on {int(known[:, 0].sum())} (left) / {int(known[:, 1].sum())} (right) frames"
        summary = (
            f"{plan.motion.num_frames} frames at {plan.motion.fps:g} fps{given}, wrist error max "
            f"{1e3 * plan.wrist_pos_err.max():.1f} mm / {np.degrees(plan.wrist_rot_err.max()):.1f} deg, "
            f"{bad} unreachable frames, hands: {plan.hand_reference}"
        )
        if bad and self.strict:
            console.print(f"[red]{self.demo}: {summary}; not written (--strict)[/red]")
            raise SystemExit(1)
        save_plan(out, plan)
        colour = "yellow" if bad else "green"
        console.print(f"[{colour}]wrote {out}: {summary}[/{colour}]")
        console.print(f"[{colour}]{plan.planner} ({self.refine if self.planner == 'inpaint' else 'placo IK'}): "
                      f"{residuals}[/{colour}]", highlight=False)
        console.print(balance_line(plan.motion), highlight=False, markup=False)
        if self.stepping:
            console.print(footstep_line(plan.motion.meta), highlight=False, markup=False)

    def out_path(self) -> pathlib.Path:
        """Where the plan goes: `--out`, else `runs/plans/<input stem>.plan.npz`."""
        return self.out if self.out is not None else PLANS_DIR / f"{self.demo.stem}.plan.npz"

    def _inpaint_planner(self):
        from wbm.inpaint.planner import InpaintPlanner, planner_config
        from wbm.motion.refine import refine_config

        pcfg = planner_config(decode_steps=self.decode_steps, refine=self.refine, stepping=self.stepping,
                              wholebody=refine_config(self_collisions=self.self_collisions))
        return InpaintPlanner.load(self.checkpoint, pcfg)

    def _plan_demo(self, cfg):
        from wbm.demo.format import load_demo
        from wbm.demo.retarget import default_dex3_ref, load_dex3_hand_reference
        from wbm.motion.plan import DEFAULT_STANDOFF, plan_from_wrists

        standoff = DEFAULT_STANDOFF if self.standoff is None else self.standoff
        demo = load_demo(self.demo)
        hand_path = self.hand_ref or default_dex3_ref(self.demo)
        if self.planner == "inpaint":  # same targets and hand reference as the IK path; the model plans
            from wbm.inpaint.planner import plan_from_demo

            return plan_from_demo(self.demo, self._inpaint_planner(), hand_ref=hand_path, standoff=standoff)
        hand, g1_wrist = None, None
        if hand_path is not None:
            hand, g1_wrist = load_dex3_hand_reference(hand_path, demo.num_frames)
        return plan_from_wrists(demo.wrist_pos, demo.wrist_quat, demo.object_pos, demo.fps, hand_joint_pos=hand,
                                g1_wrist_w=g1_wrist, planner=self.planner, ik_config=cfg, standoff=standoff,
                                demo_path=str(self.demo), stepping=self.stepping)

    def _plan_targets(self, kind: str, cfg):
        from wbm.motion.hand_traj import PLAN_FPS, targets_to_plan
        from wbm.motion.plan import plan_wrist_targets

        planner = self._inpaint_planner() if self.planner == "inpaint" else None
        fps = planner.fps if planner is not None else PLAN_FPS
        targets, robot_pos, robot_quat, settings = targets_to_plan(self.demo, kind, self.standoff, self.robot_frame, fps,
                                                                   self.wrist_frame, self.scale)
        return plan_wrist_targets(targets, robot_pos, robot_quat, self.planner, planner, cfg, self.stepping,
                                  str(self.demo), settings)


def footstep_line(meta: dict) -> str:
    """The line `wbm plan` prints about a plan's footsteps (from its motion meta)."""
    from wbm.motion.stepping import Footstep, describe_footsteps

    line = "stepping: " + describe_footsteps([Footstep.from_json(d) for d in meta.get("footsteps", [])])
    return line + (f" ({meta['stepping_note']})" if meta.get("stepping_note") else "")


def balance_line(motion) -> str:
    """The line `wbm plan` prints about a plan's balance: the COM's and the cart-table ZMP's margins to the support
    polygon (`wbm.motion.metrics`; a ZMP outside asks planted feet for a push a tracker cannot make, issue 29)."""
    from wbm.motion.metrics import motion_metrics

    m = motion_metrics(motion)
    return (f"balance: COM margin min {100 * m['com_margin_min_m']:.1f} cm ({100 * m['com_outside_frac']:.0f} % of "
            f"frames outside); ZMP (cart-table) margin min {100 * m['zmp_margin_min_m']:.1f} cm, 5th percentile "
            f"{100 * m['zmp_margin_p05_m']:.1f} cm ({100 * m['zmp_outside_frac']:.0f} % of frames outside)")
