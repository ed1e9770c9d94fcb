"""G1 + Dex3 feasibility in MuJoCo C (issue 25): does the box go up with the frozen tracker, alone or with a scripted residual?

From frame 0 of the demo's plan, VOC 0, the reference fingers, the task's reset hold:

* `tracker`: the frozen tracker with a zero residual;
* `scripted`: `wbm.residual.scripted.ScriptedGrasp` (wrists pulled onto the plan's by a per-step
  damped-least-squares correction, squeezed toward the object, fingers closed past the reference),
  turned into a valid residual action by `ResidualActionAdapter` (inside the action bound);
* `ideal` (`--ideal`): no tracker and no action bound: the pelvis driven kinematically along the
  plan, every joint servoed to the plan plus the same scripted correction and squeeze. It separates
  the tracker (its balance, its 9 cm body lag) from the contact model and the plan's hand placement.

Prints one row per run (object height above its start, time to failure by the paper's rule,
contacts per hand while the human holds the object, wrist error to the plan; for the ideal run the
grip: each hand's summed contact normal force on the object, mean over the frames the human holds it).

    python benchmarks/g1_feasibility.py --demo data/demos/box_lift.npz --plan data/plans/box_lift.plan.npz --ideal
    python benchmarks/g1_feasibility.py --runs scripted --episodes 8 --object-noise 0.01 \
        --script '{"squeeze_depth": 0.16, "finger_squeeze": 0.3}'   # starts that differ: a row per episode
    python benchmarks/g1_feasibility.py --runs "" --ideal --script '{"squeeze_depth": 0.06}' \
        --ideal-model '{"impratio": 10, "object_friction": 2, "object_condim": 4, "object_torsion": 0.1}'
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import pathlib
import sys
import time
import types

import numpy as np

ROOT = pathlib.Path(__file__).resolve().parents[1]
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))


def parse_args(argv=None) -> argparse.Namespace:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--demo", default=str(ROOT / "data" / "demos" / "box_lift.npz"))
    ap.add_argument("--plan", default=str(ROOT / "data" / "plans" / "box_lift.plan.npz"))
    ap.add_argument("--tracker", default=str(ROOT / "data" / "checkpoints" / "tracker"))
    ap.add_argument("--tracker-command", default=None,
                    help="feed the tracker this command of the plan (benchmarks/g1_shaping.py) instead of the plan")
    ap.add_argument("--runs", default="tracker,scripted", help="comma-separated: tracker, scripted")
    ap.add_argument("--ideal", action="store_true", help="also the kinematic-pelvis run without the tracker")
    ap.add_argument("--script", default="{}", help="JSON overrides of ScriptedGraspConfig (ik_joints: names of constants groups)")
    ap.add_argument(
        "--ideal-model", default="{}",
        help="JSON contact-model changes for the ideal run: impratio, object_friction, object_condim, "
        "object_torsion (m), finger_kp_scale (Dex3 servo kp x this, kd x its square root), "
        "noslip_iterations (MuJoCo C's no-slip pass: is a slip the soft contact's creep?), elliptic (1: elliptic cones), "
        "thumb_contact (0: the thumbs collide with nothing)",
    )
    ap.add_argument("--steps", type=int, default=None, help="control steps (default: the whole episode)")
    ap.add_argument("--episodes", type=int, default=1, help="tracker / scripted episodes per run (a row each; MuJoCo C is deterministic, so > 1 needs --object-noise)")
    ap.add_argument("--object-noise", type=float, default=0.0, help="m: uniform xy offset of the object at each start (the issue's evaluation: 0.01)")
    ap.add_argument(
        "--terms", action="store_true",
        help="also a table of every reward term's episode sum (x dt, unweighted, and x the variant's weight), "
        "per run: which terms tell a lift from no lift",
    )
    ap.add_argument("--json", default=None, help="also write the rows here")
    return ap.parse_args(argv)


def script_config(overrides: dict):
    from robots.g1_dex3 import constants as c
    from wbm.residual.scripted import ScriptedGraspConfig

    kw = dict(overrides)
    if "ik_joints" in kw:  # e.g. ["WAIST_JOINTS", "ARM_JOINTS"]
        kw["ik_joints"] = tuple(j for group in kw["ik_joints"] for j in getattr(c, group))
    return ScriptedGraspConfig(**kw)


IDEAL_MODEL_KEYS = ("impratio", "noslip_iterations", "elliptic", "thumb_contact", "object_friction", "object_condim", "object_torsion", "finger_kp_scale")


def ideal_model(env, changes: dict):
    """A copy of the env's model with the `--ideal-model` changes (the object's geoms win every contact: priority 1)."""
    import copy

    import mujoco
    import numpy as np

    unknown = sorted(set(changes) - set(IDEAL_MODEL_KEYS))
    if unknown:
        raise SystemExit(f"--ideal-model: unknown keys {unknown}; expected some of {IDEAL_MODEL_KEYS}")
    m = copy.deepcopy(env.mj_model)
    geoms = np.flatnonzero(np.isin(m.geom_bodyid, env.part_body))
    if "impratio" in changes:
        m.opt.impratio = changes["impratio"]
    if "noslip_iterations" in changes:  # MuJoCo C only (MJX has no noslip solver): is the slip the soft contact's creep?
        m.opt.noslip_iterations = int(changes["noslip_iterations"])
    if changes.get("thumb_contact", 1) == 0:  # the thumbs collide with nothing: what the palm and fingers hold alone
        thumbs = [g for g in range(m.ngeom) if "thumb" in (m.geom(g).name or "")]
        m.geom_contype[thumbs] = m.geom_conaffinity[thumbs] = 0
    if changes.get("elliptic"):
        m.opt.cone = mujoco.mjtCone.mjCONE_ELLIPTIC
    if "object_friction" in changes:
        m.geom_friction[geoms, 0] = changes["object_friction"]
    if "object_condim" in changes:
        m.geom_condim[geoms] = changes["object_condim"]
    if "object_torsion" in changes:
        m.geom_friction[geoms, 1] = changes["object_torsion"]
    if "finger_kp_scale" in changes:
        k = changes["finger_kp_scale"]
        m.actuator_gainprm[env.hand_act, 0] *= k
        m.actuator_biasprm[env.hand_act, 1] *= k
        m.actuator_biasprm[env.hand_act, 2] *= np.sqrt(k)  # the same damping ratio
    return m


def hand_grip_forces(m, d, obj_body: int, hand_roots: tuple[int, int]) -> np.ndarray:
    """`(2,)` N: the summed contact normal force between each hand (the bodies under `hand_roots`, left, right)
    and the body `obj_body`."""
    import mujoco

    out = np.zeros(2)
    force = np.zeros(6)
    for i in range(d.ncon):
        con = d.contact[i]
        b1, b2 = int(m.geom_bodyid[con.geom1]), int(m.geom_bodyid[con.geom2])
        if obj_body not in (b1, b2):
            continue
        other = b2 if b1 == obj_body else b1
        for h, root in enumerate(hand_roots):
            b = other
            while b > 0 and b != root:
                b = int(m.body_parentid[b])
            if b == root:
                mujoco.mj_contactForce(m, d, i, force)
                out[h] += force[0]
    return out


def ideal_row(env, grasp, steps: int | None, model=None) -> dict:
    """The `ideal` run: the pelvis on the plan (kinematic), joints servoed to the plan + the scripted correction."""
    import mujoco
    import numpy as np

    from robots.g1_dex3 import constants as c
    from wbm.residual import metrics as M

    m = env.mj_model if model is None else model
    d = mujoco.MjData(m)
    r = env.reference
    grasp.backend = types.SimpleNamespace(model=m, data=d)
    grasp.aligned[:] = grasp.cfg.align_tolerance <= 0.0
    obj = int(env.part_body[0])
    ra = env.voc_layout.root_qpos_adr[0]
    d.qpos[:] = m.qpos0
    d.qpos[0:3], d.qpos[3:7] = r.root_pos_w[0], r.root_quat_w[0]
    d.qpos[env.body_qadr], d.qpos[env.hand_qadr] = r.joint_pos[0], r.hand_joint_pos[0]
    d.qpos[ra : ra + 3], d.qpos[ra + 3 : ra + 7] = r.part_pos_w[0, 0], r.part_quat_w[0, 0]
    mujoco.mj_forward(m, d)
    offset = np.zeros(len(grasp.cfg.ik_joints))
    T = env.num_frames if steps is None else min(env.num_frames, steps + 1)
    pos, quat, wrist, grip = [d.xpos[obj].copy()], [d.xquat[obj].copy()], [], [np.zeros(2)]
    hand_roots = (m.body("left_hand_palm_link").id, m.body("right_hand_palm_link").id)
    for f in range(1, T):
        step, squeeze = grasp.ik_step(f)
        offset = np.clip(offset + grasp.cfg.ik_gain * step, -grasp.cfg.max_offset, grasp.cfg.max_offset)
        body = np.asarray(r.joint_pos[f], np.float64).copy()
        body[grasp.ik_body] += offset + squeeze
        close = np.repeat(grasp.gate[f] * grasp.aligned, len(c.HAND_JOINTS_LEFT))
        d.ctrl[env.body_act] = body
        d.ctrl[env.hand_act] = grasp.finger_ref[f] + grasp.cfg.finger_squeeze * close * grasp.closing
        for s in range(env.substeps):  # the pelvis moves linearly from frame f - 1 to f over the substeps
            w = (s + 1) / env.substeps
            d.qpos[0:3] = (1 - w) * r.root_pos_w[f - 1] + w * r.root_pos_w[f]
            d.qpos[3:7] = r.root_quat_w[f] if w >= 0.5 else r.root_quat_w[f - 1]
            d.qvel[0:6] = 0.0
            mujoco.mj_step(m, d)
        pos.append(d.xpos[obj].copy())
        quat.append(d.xquat[obj].copy())
        grip.append(hand_grip_forces(m, d, obj, hand_roots))
        wrist.append(float(np.mean(np.linalg.norm(grasp.wrist_plan[f] - d.xpos[env.wrist_body], axis=-1))))
    pos, quat = np.array(pos), np.array(quat)  # (T, 3), (T, 4): the object's root part, frames 0..T-1
    lift = pos[:, 2] - pos[0, 2]
    pos_err, rot_err = M.object_errors(pos[None, :, None], quat[None, :, None], r.part_pos_w[None, :T, :1], r.part_quat_w[None, :T, :1])
    perr = pos_err[0, :, 0]
    bad = np.flatnonzero(M.frame_failed(pos_err, rot_err)[0])  # the paper's 15 cm / 40 deg (single-part objects)
    first = int(bad[0]) if bad.size else None
    held = np.any(np.asarray(r.contact_mask, bool), axis=(2, 3))[:T]  # (T, 2) the human holds it
    grip = np.array(grip)  # (T, 2) N
    return {
        "grip_left_N": float(np.mean(grip[held[:, 0], 0])) if held[:, 0].any() else 0.0,
        "grip_right_N": float(np.mean(grip[held[:, 1], 1])) if held[:, 1].any() else 0.0,
        "max_lift_m": float(lift.max()),
        "frames_lifted_5cm": int(np.sum(lift > 0.05)),
        "first_failure_frame": first,
        "first_failure_s": None if first is None else first / float(r.fps),
        "wrist_err_cm": 100.0 * float(np.mean(wrist)),
        "object_err_cm": 100.0 * float(np.mean(perr)),
        "completed": bool(first is None and T == env.num_frames),
    }


def main(argv=None) -> None:
    args = parse_args(argv)
    import jax
    import numpy as np

    from wbm.residual.evaluate import run_mujoco_eval
    from wbm.residual.g1_config import g1_residual_config
    from wbm.residual.g1_task import G1ResidualEnv
    from wbm.residual.scripted import ScriptedGrasp, feasibility_row

    env = G1ResidualEnv(g1_residual_config(args.demo, args.plan, tracker=args.tracker, tracker_command=args.tracker_command))
    gcfg = script_config(json.loads(args.script))
    cur = env.eval_curriculum(args.object_noise)
    rows = {}
    from wbm.residual.g1_config import G1_TERM_NAMES

    extra = tuple(f"term/{k}" for k in G1_TERM_NAMES) if args.terms else ()
    term_sums: dict[str, dict[str, float]] = {}
    for run in [r for r in args.runs.split(",") if r]:
        if run == "tracker":
            policy = lambda obs: np.zeros(env.action_size, np.float32)  # noqa: E731
        elif run == "scripted":
            policy = ScriptedGrasp(env, gcfg)
        else:
            raise SystemExit(f"--runs: unknown run {run!r}; expected tracker or scripted")
        for e, key in enumerate(jax.random.split(jax.random.PRNGKey(0), args.episodes) if args.episodes > 1 else [jax.random.PRNGKey(0)]):
            t0 = time.monotonic()
            traj = run_mujoco_eval(env, policy, 1, key, cur, num_steps=args.steps, extra_metrics=extra)
            name = run if args.episodes == 1 else f"{run} {e}"
            rows[name] = {**feasibility_row(env, traj), "seconds": time.monotonic() - t0}
            if args.terms:
                term_sums[name] = {k: float(np.sum(traj.step_metrics[f"term/{k}"][0])) for k in G1_TERM_NAMES}
    if args.ideal:
        t0 = time.monotonic()
        model = ideal_model(env, json.loads(args.ideal_model))
        rows["ideal"] = {**ideal_row(env, ScriptedGrasp(env, gcfg), args.steps, model), "seconds": time.monotonic() - t0}
    cols = ("max_lift_m", "frames_lifted_5cm", "first_failure_frame", "first_failure_s", "contacts_left", "contacts_right",
            "grip_left_N", "grip_right_N",
            "wrist_err_cm", "object_err_cm", "completed", "seconds")
    fmt = lambda v: "–" if v is None else (f"{v:.3f}" if isinstance(v, float) else str(v))  # noqa: E731
    print(f"{pathlib.Path(args.demo).stem}, plan {args.plan}, tracker command {args.tracker_command or 'the plan'}, "
          f"script {dataclasses.asdict(gcfg)}")
    print("| run | " + " | ".join(cols) + " |")
    print("|---|" + "---|" * len(cols))
    for name, row in rows.items():
        print(f"| {name} | " + " | ".join(fmt(row.get(k)) for k in cols) + " |")
    if term_sums:
        print_term_sums(term_sums, env.cfg.weights)
        for name, sums in term_sums.items():
            rows[name]["term_sums"] = sums
    if args.json:
        from wbm.fileio import atomic_write_text

        atomic_write_text(pathlib.Path(args.json), json.dumps(rows, indent=2) + "\n")


def print_term_sums(term_sums: dict[str, dict[str, float]], weights) -> None:
    """Per run and term, the episode sum of dt x term (what weight 1 would pay) and of weight x dt x term."""
    names = [k for k in next(iter(term_sums.values())) if any(abs(s[k]) > 0 for s in term_sums.values())]
    print("\nReward terms, episode sum of dt x term (weight 1) / x the variant's weight (in brackets):")
    print("| term | weight | " + " | ".join(term_sums) + " |")
    print("|---|---|" + "---|" * len(term_sums))
    for k in names:
        w = float(getattr(weights, k))
        print(f"| {k} | {w:g} | " + " | ".join(f"{s[k]:.3f} ({w * s[k]:.3f})" for s in term_sums.values()) + " |")


if __name__ == "__main__":
    main()
