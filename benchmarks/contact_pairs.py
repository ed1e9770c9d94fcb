"""Which candidate collision pairs of the training scenes ever touch, and what each pair group costs MJX.

For one task scene it prints, per pair group (e.g. "soles - floor"): the pairs,
MJX-JAX contact slots and constraint rows of the group in the scene with nothing
pruned (every pair the collision bits allow, plus the hand-hand pairs below), how
many of those pairs the task keeps as the shipped policies trained in it
(`trained`) and with today's defaults (`default`), and what MuJoCo C rollouts
touched: the share of physics states in which any pair of the group was in
contact, the pair-states, and the deepest penetration. The rollouts run the
trained model; a `wbm.sim.contact_pairs.ContactProbe` on the unpruned model sees
every physics step (`MujocoBackend(on_substep=...)`), so a pair the task excludes
still shows what it would have touched.

Scenes and their rollouts:

* `tracker`: the tracking scene (G1 + floor, `wbm.tracker.task.tracker_scene`) with the
  shipped tracker on the held-out clips (`held_out`), on the five demos' plans
  (`plans`) and on the held-out clips with pushes (`pushes`: the training's pushes
  scaled by `--push-scale`, which makes it fall), each until the clip ends or the
  tracker fails, as `wbm eval tracker` runs them.
* `g1_residual`: the G1 + Dex3 residual scene of a demo (`wbm.residual.g1_task`) with the
  frozen tracker alone (`tracker`) and the scripted grasp (`scripted`,
  `wbm.residual.scripted.ScriptedGrasp`), evaluation starts (frame 0, VOC 0).
* `sharpa_residual`: the Sharpa residual scene with a residual checkpoint (`policy`,
  default the shipped box_lift policy; evaluation starts), the same policy plus
  Gaussian action noise of std `--noise` under the training curriculum (`noisy`:
  random start frames and finger closures, VOC 1, perturbations; what exploration
  visits), and a zero residual (`replay`: the retargeted reference, evaluation
  starts) on each `--demos`. The probe adds every left-right geom pair (529) to the
  task's 89 self-collision pairs.

    python benchmarks/contact_pairs.py tracker --runs held_out plans pushes
    python benchmarks/contact_pairs.py g1_residual --episodes 4 --object-noise 0.01
    python benchmarks/contact_pairs.py sharpa_residual --episodes 8 --object-noise 0.01 --runs policy replay
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import pathlib
import re
import sys
import time

ROOT = pathlib.Path(__file__).resolve().parents[1]
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

SCENES = ("tracker", "g1_residual", "sharpa_residual")
RUNS = {
    "tracker": ("held_out", "plans", "pushes"),
    "g1_residual": ("tracker", "scripted"),
    "sharpa_residual": ("policy", "noisy", "replay"),
}
DEMOS = ("bowl_handover", "box_lift", "lid_open_close", "mug_pick_place", "pour")
# The collision switches as the shipped policies trained with them (before the 2026-12-24 defaults).
G1_TRAINED = {"object_floor_collision": True}
SHARPA_TRAINED = {"inter_finger_collision": True, "inter_finger_tip_collision": True, "object_floor_collision": True}


def parse_args(argv=None) -> argparse.Namespace:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0], formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("scene", choices=SCENES)
    ap.add_argument("--runs", nargs="+", default=None, help=f"rollout sets (default: all of the scene's): {RUNS}")
    ap.add_argument("--tracker", default=str(ROOT / "data" / "checkpoints" / "tracker"))
    ap.add_argument("--motions", default=str(ROOT / "data" / "motions"), help="tracker: the library whose held-out clips run")
    ap.add_argument("--max-clips", type=int, default=None, help="tracker: at most this many clips per run")
    ap.add_argument("--push-scale", type=float, default=3.0, help="tracker `pushes`: x the training's push velocities")
    ap.add_argument("--checkpoint", default=str(ROOT / "data" / "checkpoints" / "residual" / "box_lift"))
    ap.add_argument("--demo", default="box_lift", help="g1_residual: the demo (and its plan) of the scene")
    ap.add_argument("--demos", nargs="+", default=list(DEMOS), help="sharpa_residual `replay`: these demos")
    ap.add_argument("--episodes", type=int, default=1)
    ap.add_argument("--object-noise", type=float, default=0.0, help="m: the evaluation's object start noise")
    ap.add_argument("--noise", type=float, default=0.3, help="sharpa_residual `noisy`: action noise std (raw units)")
    ap.add_argument("--steps", type=int, default=None, help="residual scenes: control steps per episode (default: all)")
    ap.add_argument("--json", default=None, help="also write the table here")
    ap.add_argument("--record", action="store_true", help="append the table to docs/benchmarks.md")
    ap.add_argument("--notes", default="")
    return ap.parse_args(argv)


# ---------------------------------------------------------------------------
# Pair groups
# ---------------------------------------------------------------------------

_G1_GROUPS = (  # (regex on the geom name without its side, group)
    (r"^foot_", "soles"),
    (r"^hand_palm", "palms"),
    (r"^hand_.*_tip_", "fingertips"),
    (r"^hand_", "finger links"),
    (r"^forearm", "forearms"),
    (r"^shin", "shins"),
    (r"^torso", "torso"),
)
_SHARPA_GROUPS = (
    (r"^(palm_|pinky_MC_collision)", "palm"),
    (r"_VL_fit$", "knuckles"),
    (r"fingertip", "fingertips"),
    (r"_fit$", "phalanges"),
)


def _side(name: str) -> tuple[str | None, str]:
    for side in ("left", "right"):
        if name.startswith(side + "_"):
            return side, name[len(side) + 1 :]
    return None, name


def geom_group(model, g: int) -> tuple[str | None, str]:
    """(side or None, group) of a geom of either robot's scene."""
    name = model.geom(g).name
    if name in ("floor", "table"):
        return None, name
    if "/" in name:
        return None, "objects"
    side, bare = _side(name)
    for pattern, group in _G1_GROUPS + _SHARPA_GROUPS:  # no Sharpa geom name starts as a G1 one
        if re.search(pattern, bare):
            return side, group
    return side, bare


def pair_group(model, g1: int, g2: int) -> str:
    """"A - B"; two robot geoms are "hand-hand: A - B" (other hand) or "same hand: A - B"."""
    (s1, a), (s2, b) = geom_group(model, g1), geom_group(model, g2)
    a, b = sorted((a, b))
    if s1 is not None and s2 is not None:
        return f"{'same hand' if s1 == s2 else 'hand-hand'}: {a} - {b}"
    return f"{a} - {b}"


# ---------------------------------------------------------------------------
# Scenes
# ---------------------------------------------------------------------------


@dataclasses.dataclass
class Scene:
    trained_model: object  # the task's model as the shipped policies trained in it (the rollouts run it)
    default_model: object  # the task's model with today's defaults
    probe_model: object  # the same scene with nothing pruned
    runs: dict  # name -> callable(probe) running that rollout set; returns a short description


def _probe_rollouts(backend, policy, keys, curriculum, steps, probe, stop_when_done):
    """Episodes in `backend` (a MujocoBackend whose on_substep feeds `probe`): the reset state probed too."""
    import numpy as np

    is_controller = hasattr(policy, "begin") and hasattr(policy, "act")
    done_steps = 0
    for k in keys:
        state = backend.reset(k, curriculum)
        probe.observe(np.asarray(backend.data.qpos))
        if is_controller:
            policy.begin(backend, state)
        for _ in range(steps):
            action = policy.act(state) if is_controller else policy(state.obs)
            state = backend.step(state, np.asarray(action, np.float32))
            done_steps += 1
            if stop_when_done and (bool(state.terminated) or bool(state.truncated)):
                break
    return done_steps


def tracker_scene_runs(args) -> Scene:
    import jax
    import mujoco

    from wbm.motion.loaders import load_motion_set
    from wbm.sim.mujoco_c import MujocoBackend
    from wbm.sim.scene import SceneSpec, build_scene
    from wbm.tracker.config import env_config_from_dict, eval_env_config
    from wbm.tracker.policy import TrackerPolicy
    from wbm.tracker.reference import table_from_library
    from wbm.tracker.task import TrackingEnv, tracker_scene

    policy = TrackerPolicy.load(args.tracker)
    cfg = eval_env_config(env_config_from_dict(policy.checkpoint.metadata["env_config"], where=f"{args.tracker}/config.json"))
    act = jax.jit(policy.action)
    probe_model = build_scene(SceneSpec(robot="g1_dex3"), "mjx").compile()

    def library(which: str):
        if which == "plans":
            lib = load_motion_set(sorted(str(p) for p in (ROOT / "data" / "plans").glob("*.plan.npz")), fps=cfg.fps)
        else:
            lib = load_motion_set(args.motions, fps=cfg.fps, held_out_fraction=cfg.held_out_fraction).test()
        if args.max_clips is not None:
            lib = dataclasses.replace(lib, names=lib.names[: args.max_clips], clips=lib.clips[: args.max_clips],
                                      held_out=lib.held_out[: args.max_clips])
        return lib

    def run(which: str):
        def go(probe) -> str:
            run_cfg = cfg
            if which == "pushes":
                s = args.push_scale
                push = dataclasses.replace(
                    cfg.push, enabled=True, lin_vel=tuple(s * v for v in cfg.push.lin_vel), ang_vel=tuple(s * v for v in cfg.push.ang_vel)
                )
                run_cfg = dataclasses.replace(cfg, push=push)
            lib = library(which)
            env = TrackingEnv(table_from_library(lib, run_cfg.fps, run_cfg.tracked_bodies), run_cfg)
            be = MujocoBackend(env, on_substep=lambda m, d: probe.observe(d.qpos))
            fails = steps = 0
            for clip in range(env.table.num_clips):
                out = be.rollout(lambda obs: act(obs["policy"]), jax.random.PRNGKey(clip), int(env.table.clip_length[clip]) - 1,
                                 curriculum=env.forced_curriculum(clip))
                steps += len(out["terminated"])
                fails += bool(out["terminated"].any())
            return f"{env.table.num_clips} clips, {fails} failed, {steps} control steps"

        return go

    model = tracker_scene(cfg).compile()
    return Scene(model, model, probe_model, {w: run(w) for w in ("held_out", "plans", "pushes")})


def g1_residual_runs(args) -> Scene:
    import jax
    import numpy as np

    from wbm.residual.evaluate import evaluation_steps
    from wbm.residual.g1_config import g1_residual_config
    from wbm.residual.g1_task import G1ResidualEnv
    from wbm.residual.scripted import ScriptedGrasp
    from wbm.sim.mujoco_c import MujocoBackend
    from wbm.sim.scene import build_scene

    demo, plan = ROOT / "data" / "demos" / f"{args.demo}.npz", ROOT / "data" / "plans" / f"{args.demo}.plan.npz"
    default = g1_residual_config(str(demo), str(plan), tracker=args.tracker)
    env = G1ResidualEnv(dataclasses.replace(default, **G1_TRAINED))
    probe_model = build_scene(env.scene, "mjx").compile()
    cur = env.eval_curriculum(args.object_noise)
    steps = evaluation_steps(env, args.steps)
    keys = jax.random.split(jax.random.PRNGKey(0), args.episodes)

    def run(which: str):
        def go(probe) -> str:
            policy = (lambda obs: np.zeros(env.action_size, np.float32)) if which == "tracker" else ScriptedGrasp(env)
            be = MujocoBackend(env, on_substep=lambda m, d: probe.observe(d.qpos))
            n = _probe_rollouts(be, policy, keys, cur, steps, probe, stop_when_done=False)
            return f"{args.demo}, {args.episodes} episodes, {n} control steps"

        return go

    from wbm.residual.g1_task import build_model

    d = default
    default_model = build_model(env.scene, d.hand_table_collision, d.body_object_collision, d.object_floor_collision)
    return Scene(env.mj_model, default_model, probe_model, {w: run(w) for w in ("tracker", "scripted")})


def sharpa_probe_model(scene):
    """The Sharpa scene with nothing excluded, the task's self-collision pairs and every left-right geom pair."""
    import mujoco

    from robots.sharpa import model as sharpa_model
    from wbm.sim.scene import build_scene

    mspec = build_scene(scene, "mjx")
    sharpa_model.add_self_collision_pairs(mspec, hand_hand=False, inter_finger=True)
    m0 = mspec.compile()
    left = [m0.geom(g).name for g in range(m0.ngeom) if m0.geom(g).name.startswith("left_") and m0.geom_contype[g]]
    for a in left:
        for b in [n.replace("left_", "right_", 1) for n in left]:
            pair = mspec.add_pair()
            pair.geomname1, pair.geomname2 = a, b
    return mspec.compile()


def sharpa_residual_runs(args) -> Scene:
    import jax
    import numpy as np

    from wbm.residual.config import sharpa_residual_config
    from wbm.residual.evaluate import evaluation_steps, load_checkpoint_env
    from wbm.residual.sharpa_task import SharpaResidualEnv
    from wbm.rl.checkpoint import Policy
    from wbm.sim.mujoco_c import MujocoBackend

    default_env, ckpt = load_checkpoint_env(args.checkpoint)
    env = SharpaResidualEnv(dataclasses.replace(default_env.cfg, **SHARPA_TRAINED), reference=default_env.reference)
    probe_model = sharpa_probe_model(env.scene)
    keys = jax.random.split(jax.random.PRNGKey(0), args.episodes)

    def policy_run(probe) -> str:
        be = MujocoBackend(env, on_substep=lambda m, d: probe.observe(d.qpos))
        n = _probe_rollouts(be, Policy(ckpt), keys, env.eval_curriculum(args.object_noise), evaluation_steps(env, args.steps),
                            probe, stop_when_done=False)
        return f"{ckpt.path.name} on {pathlib.Path(env.cfg.demo).stem}, {args.episodes} episodes, {n} control steps"

    def noisy_run(probe) -> str:
        policy, rng = Policy(ckpt), np.random.default_rng(0)
        noisy = lambda obs: np.asarray(policy(obs)) + args.noise * rng.standard_normal(env.action_size)  # noqa: E731
        be = MujocoBackend(env, on_substep=lambda m, d: probe.observe(d.qpos))
        n = _probe_rollouts(be, noisy, keys, env.default_curriculum(), evaluation_steps(env, args.steps), probe,
                            stop_when_done=True)
        return f"{ckpt.path.name} + N(0, {args.noise:g}) actions, training curriculum, {args.episodes} episodes, {n} control steps"

    def replay_run(probe) -> str:
        n = 0
        for demo in args.demos:
            cfg = dataclasses.replace(env.cfg, demo=str(ROOT / "data" / "demos" / f"{demo}.npz"))  # trained pairs
            denv = SharpaResidualEnv(cfg)
            dprobe = ContactProbeView(probe, sharpa_probe_model(denv.scene))
            be = MujocoBackend(denv, on_substep=lambda m, d: dprobe.observe(d.qpos))
            zero = lambda obs: np.zeros(denv.action_size, np.float32)  # noqa: E731
            n += _probe_rollouts(be, zero, keys[:1], denv.eval_curriculum(0.0), evaluation_steps(denv, args.steps), dprobe,
                                 stop_when_done=False)
        return f"zero residual on {', '.join(args.demos)}, 1 episode each, {n} control steps"

    runs = {"policy": policy_run, "noisy": noisy_run, "replay": replay_run}
    return Scene(env.mj_model, default_env.mj_model, probe_model, runs)


class ContactProbeView:
    """Probes another scene's model (another demo) into the same group counters as `parent`."""

    def __init__(self, parent, model):
        from wbm.sim.contact_pairs import ContactProbe

        self.parent = parent
        self.inner = ContactProbe(model, parent.label)
        self.inner.groups = parent.groups  # shared counters: groups are named, not indexed

    def observe(self, qpos) -> None:
        self.inner.observe(qpos)
        self.parent.states += 1


# ---------------------------------------------------------------------------
# Main
# ---------------------------------------------------------------------------


def main(argv=None) -> int:
    args = parse_args(argv)
    from benchmarks.report import append_table
    from wbm.sim.contact_pairs import ContactProbe, group_costs, pair_costs

    builders = {"tracker": tracker_scene_runs, "g1_residual": g1_residual_runs, "sharpa_residual": sharpa_residual_runs}
    scene = builders[args.scene](args)
    runs = args.runs or list(RUNS[args.scene])
    for r in runs:
        if r not in scene.runs:
            raise SystemExit(f"--runs: {r!r} is not a rollout set of {args.scene} ({tuple(scene.runs)})")
    costs = group_costs(scene.probe_model, pair_costs(scene.probe_model), pair_group)
    trained = group_costs(scene.trained_model, pair_costs(scene.trained_model), pair_group)
    default = group_costs(scene.default_model, pair_costs(scene.default_model), pair_group)
    results, described = {}, {}
    for r in runs:
        probe = ContactProbe(scene.probe_model, pair_group)
        t0 = time.monotonic()
        described[r] = scene.runs[r](probe)
        results[r] = probe
        print(f"[contact pairs] {args.scene} {r}: {described[r]}, {probe.states} physics states probed, "
              f"{time.monotonic() - t0:.0f} s", flush=True)
    groups = list(dict.fromkeys(list(costs) + [g for p in results.values() for g in p.groups]))
    cols = ["pair group", "pairs", "slots", "rows", "trained pairs", "default pairs"]
    for r in runs:
        cols += [f"{r}: states %", f"{r}: pair-states", f"{r}: max depth mm"]
    rows = []
    for g in groups:
        c = costs.get(g)
        row = [g, c.pairs if c else 0, c.slots if c else 0, c.rows if c else 0, trained[g].pairs if g in trained else 0,
               default[g].pairs if g in default else 0]
        for r in runs:
            p = results[r].groups.get(g)
            n = max(1, results[r].states)
            row += [round(100.0 * p.states / n, 3) if p else 0.0, p.pair_states if p else 0, round(1e3 * p.max_depth, 1) if p else 0.0]
        rows.append(row)
    total = lambda gc: (sum(x.pairs for x in gc.values()), sum(x.slots for x in gc.values()), sum(x.rows for x in gc.values()))  # noqa: E731
    notes = (
        f"{args.scene}: " + "; ".join(f"{r} = {d}" for r, d in described.items())
        + f". pairs/slots/rows: the scene with nothing pruned (MJX-JAX slots and pyramidal rows per group), {total(costs)} in all; "
        f"trained {total(trained)}; default {total(default)}. states % = share of probed physics states (every substep) in which a pair of the group touched (MuJoCo C "
        "contact, distance < 0); the rollouts run the trained model, so an excluded group shows what it would have touched. "
        + args.notes
    )
    append_table(f"Contact pairs that touch: {args.scene}", cols, rows, notes=notes, record=args.record)
    if args.json:
        from wbm.fileio import atomic_write_text

        atomic_write_text(pathlib.Path(args.json), json.dumps({"columns": cols, "rows": rows, "runs": described}, indent=1) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
