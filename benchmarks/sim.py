"""Physics and full-env throughput of the MJX scenes (G1 + Dex3 + table + box, bimanual Sharpa + box).

    python benchmarks/sim.py                                   # both scenes, 1024..16384 envs, jax (+ warp if importable)
    python benchmarks/sim.py --scenes g1 --num-envs 8192 --iterations 1 2 4 --ls-iterations 2 4 --solver newton cg
    python benchmarks/sim.py --scenes g1 --num-envs 8192 --condim 1 --no-eulerdamp --max-geom-pairs 16
    python benchmarks/sim.py --num-envs 2 --steps 5 --env-steps 2 --repeats 1   # CPU smoke run
    python benchmarks/sim.py --scenes g1_tracker g1 sharpa --collision all task --modes physics   # pruning, before/after

Scenes: `g1` = G1 + Dex3, the default table and a 10 cm box (the G1 residual
task's world); `sharpa` = the bimanual Sharpa, a low table and the box; `g1_tracker`
= the G1 on the floor alone (the tracker's world; physics mode only). Collision
sets (`--collision`): `all` = every pair the collision bits allow (what these
scenes measured before 2026-12-24: 101 / 140 / 33 pairs); `trained` = the pairs of
the tasks as the shipped policies trained in them; `task` = the tasks' defaults
(`wbm.residual.g1_task.collision_spec`, `wbm.residual.sharpa_task.collision_spec`
with its plane table, `wbm.tracker.task.tracker_scene`).

Modes (each a separate jitted program, timed after a warm-up call with
`jax.block_until_ready`):

* `physics`: `vmap` over envs of a `lax.fori_loop` of `--steps` `mjx.step`s
  from the scene's keyframe (ctrl held): physics steps/s = envs x steps / s.
* `env`: `vmap` over envs of a `lax.scan` of `--env-steps` control steps of the
  benchmark task below, each with the auto-reset the trainer does (a fresh
  `reset` computed every step and selected where an episode ended): env
  steps/s = envs x env-steps / s; its physics-equivalent rate is x substeps.
  A control step = action -> ctrl, `substeps` x (VOC on the box [+ Sharpa
  wrist wrench controller], `mjx.step`), contact readout per hand and part,
  observation (qpos, qvel, box pose, contact points/normals/mask, last
  action), reward (`wbm.rewards` primitive wrenches + 512-direction support +
  CWS/missed/unintended terms against a fixed human support, object pose
  tracking, action rate), NaN guard.

Every option that may move MJX's cost is a flag; list-valued flags sweep (the
cartesian product of scenes x impl x solver x iterations x ls-iterations x
envs x modes). What each row records: candidate collision pairs (the geom pairs
MJX tests every step), contact slots (its static contact buffer), constraint
rows (`nefc`), solver, iterations, line-search iterations, substeps, compile
time (first call, s). Results print as they come, are written to `--out`
(JSON, rewritten after every row) and appended to docs/benchmarks.md at the
end (or on SIGTERM/Ctrl-C) through `benchmarks/report.py`. A configuration
that fails (e.g. out of memory) is reported and skipped.
"""

from __future__ import annotations

import argparse
import dataclasses
import itertools
import json
import os
import re
import signal
import sys
import tempfile
import time
import traceback
from pathlib import Path

if __package__ in (None, ""):  # run as a script: make the repo root importable
    sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

SCENES = ("g1", "sharpa", "g1_tracker")
COLLISIONS = ("all", "trained", "task")


def parse_args(argv=None) -> argparse.Namespace:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0], formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--scenes", nargs="+", default=["g1", "sharpa"], choices=SCENES)
    ap.add_argument("--collision", nargs="+", default=["task"], choices=COLLISIONS,
                    help="candidate pair sets (module docstring); list-valued: a sweep")
    ap.add_argument("--num-envs", type=int, nargs="+", default=[1024, 4096, 8192, 16384])
    ap.add_argument("--impl", nargs="+", default=["auto"], choices=["auto", "jax", "warp"],
                    help="MJX backend; auto = jax, plus warp when `import warp` works")
    ap.add_argument("--modes", nargs="+", default=["physics", "env"], choices=["physics", "env"])
    ap.add_argument("--steps", type=int, default=50, help="physics steps per timed call (mode physics)")
    ap.add_argument("--env-steps", type=int, default=10, help="control steps per timed call (mode env)")
    ap.add_argument("--repeats", type=int, default=3, help="timed calls per row (the median is reported)")
    ap.add_argument("--warmup", type=int, default=1, help="untimed calls after the compiling one")
    # Physics options (None/empty = the robot model's own).
    ap.add_argument("--solver", nargs="+", default=[None], choices=[None, "newton", "cg"])
    ap.add_argument("--iterations", type=int, nargs="+", default=[None])
    ap.add_argument("--ls-iterations", type=int, nargs="+", default=[None])
    ap.add_argument("--substeps", type=int, default=None, help="physics steps per control step (default: the robot's)")
    ap.add_argument("--timestep", type=float, default=None)
    ap.add_argument("--cone", default=None, choices=[None, "pyramidal", "elliptic"])
    ap.add_argument("--condim", type=int, default=None, choices=[None, 1, 3, 4, 6], help="every collision geom")
    ap.add_argument("--integrator", default=None, choices=[None, "euler", "implicitfast", "implicit"])
    ap.add_argument("--no-eulerdamp", action="store_true", help="disable the Euler integrator's implicit damping")
    ap.add_argument("--max-geom-pairs", type=int, default=None,
                    help="MJX broadphase: keep the N nearest pairs per collision function (model numeric)")
    ap.add_argument("--max-contact-points", type=int, default=None, help="MJX: keep the N deepest contacts per condim")
    ap.add_argument("--disable-geoms", default=None, help="regex: collision geoms to turn off (contype=conaffinity=0)")
    ap.add_argument("--exclude", nargs="+", default=[], metavar="REGEX_A:REGEX_B",
                    help="exclude collisions between bodies matching A and bodies matching B (the world body is "
                         "'world': floor and table), e.g. 'hand|thumb|index|middle|ring|pinky|palm|_MC|_PP|_MP|_DP:world'")
    ap.add_argument("--warp-contacts-per-env", type=int, default=64, help="impl=warp: naconmax = envs x this")
    ap.add_argument("--warp-njmax", type=int, default=None, help="impl=warp: constraint rows per env")
    # Housekeeping.
    ap.add_argument("--xla-flags", default=None, help="appended to XLA_FLAGS before jax is imported")
    ap.add_argument("--cache-dir", default=None, help="JAX persistent compilation cache")
    ap.add_argument("--time-budget", type=float, default=None, help="s: start no new row after this")
    ap.add_argument("--out", default=None, help="JSON file of all rows (rewritten after each row)")
    ap.add_argument("--record", action="store_true", help="append the table, with the hardware, to docs/benchmarks.md (default: print only)")
    ap.add_argument("--notes", default="", help="extra text for the docs entry")
    ap.add_argument("--seed", type=int, default=0)
    return ap.parse_args(argv)


# ---------------------------------------------------------------------------
# Scenes and benchmark tasks (built lazily: heavy imports after argument parsing)
# ---------------------------------------------------------------------------


def _box():
    from wbm.geometry.spec import ObjectSpec, PartSpec

    return ObjectSpec("box", (PartSpec("body", "box", (0.05, 0.05, 0.05), 0.5),))


def scene_model(scene: str, args, collision: str = "task"):
    """(MjModel, hands' contact links, part body names) of a scene with the collision set `collision`
    (module docstring) and the model edits the flags ask for."""
    from robots.g1_dex3 import constants as gc
    from robots.sharpa import constants as sc
    from wbm.sim.scene import SceneSpec, TableSpec, build_scene, exclude_body_pairs, part_body_name

    if collision not in COLLISIONS:
        raise ValueError(f"collision set {collision!r} is not one of {COLLISIONS}")
    box = _box()
    parts = (part_body_name(box, box.root),)
    if scene == "g1_tracker":
        from wbm.tracker.config import TrackerEnvConfig
        from wbm.tracker.task import tracker_scene

        spec = SceneSpec(robot="g1_dex3")
        mspec = build_scene(spec) if collision == "all" else tracker_scene(TrackerEnvConfig())
        hands, parts = gc.HAND_CONTACT_LINKS, ()
    elif scene == "g1":
        from wbm.residual.g1_config import G1ResidualConfig
        from wbm.residual.g1_task import collision_spec

        spec = SceneSpec(robot="g1_dex3", objects=(box,), table=TableSpec())
        hands = gc.HAND_CONTACT_LINKS
        if collision == "all":
            mspec = build_scene(spec)
        else:
            cfg = G1ResidualConfig.__dataclass_fields__
            floor = True if collision == "trained" else cfg["object_floor_collision"].default
            mspec = collision_spec(spec, cfg["hand_table_collision"].default, cfg["body_object_collision"].default, floor)
    else:
        from wbm.residual.config import SharpaResidualConfig
        from wbm.residual.sharpa_task import collision_spec

        cfg = SharpaResidualConfig.__dataclass_fields__
        table = TableSpec(center_xy=(0.25, 0.0), height=0.2, half_size_xy=(0.2, 0.3),
                          collision="box" if collision == "all" else cfg["table_collision"].default)
        spec = SceneSpec(robot="sharpa_bimanual", objects=(box,), table=table)
        hands = (sc.CONTACT_LINKS["left"], sc.CONTACT_LINKS["right"])
        if collision == "all":
            mspec = build_scene(spec)
        else:
            trained = collision == "trained"
            mspec = collision_spec(
                spec, cfg["hand_table_collision"].default, cfg["hand_self_collision"].default,
                True if trained else cfg["inter_finger_collision"].default,
                True if trained else cfg["object_floor_collision"].default,
                True if trained else cfg["inter_finger_tip_collision"].default,
            )
    # MJX reads these limits as model numerics (they make its contact layout dynamic).
    for name, value in (("max_geom_pairs", args.max_geom_pairs), ("max_contact_points", args.max_contact_points)):
        if value is not None:
            numeric = mspec.add_numeric()
            numeric.name = name
            numeric.data = [float(value)]
    for rule in args.exclude:
        if ":" not in rule:
            raise ValueError(f"--exclude {rule!r}: expected REGEX_A:REGEX_B")
    exclude_body_pairs(mspec, tuple(tuple(rule.split(":", 1)) for rule in args.exclude))
    model = mspec.compile()
    if args.disable_geoms:
        pattern = re.compile(args.disable_geoms)
        for g in range(model.ngeom):
            if pattern.search(model.geom(g).name or ""):
                model.geom_contype[g] = model.geom_conaffinity[g] = 0
    return model, hands, parts


def make_bench_env(scene: str, args, physics, collision: str = "task"):
    """The benchmark task of `scene` (an `MjxEnv`) with the collision set `collision`."""
    import jax
    import jax.numpy as jnp
    import numpy as np

    from robots.g1_dex3 import constants as gc
    from wbm.math import quat_from_rotvec, quat_mul
    from wbm.rewards import chord_contact_config, contact_terms, weighted_contact_reward
    from wbm.rewards.tracking import action_rate_l2, object_pose_exp
    from wbm.rewards.wrench import primitive_wrenches, sample_basis, support
    from wbm.sim.contacts import build_contact_layout
    from wbm.sim.env import Applied, Evaluation, InitialState, MjxEnv
    from wbm.sim.voc import VocTarget, build_voc_layout, effective_scale, g1_voc_config, sharpa_voc_config, voc_forces

    if scene == "g1_tracker":
        raise ValueError("scene g1_tracker has no benchmark task (no box): mode physics only")
    model, hands, parts = scene_model(scene, args, collision)
    box = _box()
    rc = box.root.bounding_radius()
    contact_cfg = chord_contact_config()

    @jax.tree_util.register_dataclass
    @dataclasses.dataclass(frozen=True)
    class BenchInfo:
        target: VocTarget  # the box reference (held still: a benchmark, not a task)
        wrist_target: jax.Array  # (2, 7) Sharpa wrist pose targets; zeros for the G1

    class BenchEnv(MjxEnv):
        def __init__(self):
            key_qpos = np.asarray(model.key_qpos[0], np.float32)
            key_ctrl = np.asarray(model.key_ctrl[0], np.float32) if model.nkey else np.zeros(model.nu, np.float32)
            if scene != "sharpa":
                key_ctrl = np.asarray(gc.stand_joint_pos(), np.float32)
            layout = build_contact_layout(model, hands, parts)
            super().__init__(model, physics, action_size=int(model.nu), episode_steps=500, contact_layout=layout)
            self.key_qpos = key_qpos
            self.key_ctrl = key_ctrl
            self.voc_layout = build_voc_layout(self.mj_model, parts)
            self.voc = g1_voc_config() if scene == "g1" else sharpa_voc_config()
            self.basis = np.asarray(sample_basis(jax.random.PRNGKey(0), 512, rc))[None]  # (K=1, B, 6)
            # A fixed "human" grasp: each hand on one side face of the box, 3 contacts.
            pts = np.array([[[-0.05, y, z] for y, z in ((-0.02, 0.0), (0.02, 0.0), (0.0, 0.02))],
                            [[0.05, y, z] for y, z in ((-0.02, 0.0), (0.02, 0.0), (0.0, 0.02))]], np.float32)
            nrm = np.array([[[1.0, 0, 0]] * 3, [[-1.0, 0, 0]] * 3], np.float32)
            w, wm = primitive_wrenches(pts[:, None], nrm[:, None], np.ones((2, 1, 3), bool), 0.1, 8, rc)
            self.sigma_h = np.asarray(support(self.basis, w, wm))  # (H, K, B)
            if scene == "sharpa":
                from wbm.sim.wrist import build_wrist_layout

                self.wrist = build_wrist_layout(self.mj_model)
                self.wrist_home = np.stack([key_qpos[a : a + 7] for a in self.wrist.qpos_adr]).astype(np.float32)
            else:
                self.wrist = None

        def default_curriculum(self):
            return {"voc_scale": jnp.asarray(1.0, jnp.float32)}

        def initial_state(self, key, curriculum):
            qpos = jnp.asarray(self.key_qpos)
            noise = 0.01 * jax.random.normal(key, (self.mj_model.nv,))
            target = VocTarget(
                root_pos_w=jnp.asarray(self.key_qpos[self.voc_layout.root_qpos_adr[:, None] + np.arange(3)]),
                root_quat_w=jnp.asarray(self.key_qpos[self.voc_layout.root_qpos_adr[:, None] + 3 + np.arange(4)]),
                joint_pos=jnp.zeros((0,)),
            )
            wt = jnp.zeros((2, 7)) if self.wrist is None else jnp.asarray(self.wrist_home)
            return InitialState(qpos=qpos, qvel=noise, ctrl=jnp.asarray(self.key_ctrl),
                                task=BenchInfo(target=target, wrist_target=wt))

        def control(self, info, action, curriculum, key):
            a = jnp.clip(action, -1.0, 1.0)
            if self.wrist is None:  # G1: joint targets around the standing pose (residual 0.5 body / 0.15 fingers)
                return jnp.asarray(self.key_ctrl) + 0.15 * a, info
            # Sharpa: wrist pose residuals (0.05 m, 0.15 rad) -> the wrist controller; finger targets.
            res = a[:12].reshape(2, 6)
            home = jnp.asarray(self.wrist_home)
            pos = home[:, :3] + 0.05 * res[:, :3]
            quat = quat_mul(quat_from_rotvec(0.15 * res[:, 3:]), home[:, 3:])
            task = dataclasses.replace(info.task, wrist_target=jnp.concatenate([pos, quat], -1))
            ctrl = jnp.asarray(self.key_ctrl) + 0.15 * a
            return ctrl, dataclasses.replace(info, task=task)

        def substep_control(self, sub, ctrl, info, curriculum):
            scale = effective_scale(self.voc, curriculum["voc_scale"], info.step)
            xfrc, qfrc = voc_forces(self.voc_layout, self.voc, sub.qpos, sub.qvel, info.task.target, scale)
            if self.wrist is not None:
                from wbm.sim.wrist import wrist_ctrl

                wt = info.task.wrist_target
                ctrl = wrist_ctrl(self.wrist, sub.qpos, sub.qvel, ctrl, wt[:, :3], wt[:, 3:], sub.xpos, sub.xquat)  # as the task
            return Applied(ctrl=ctrl, xfrc_applied=xfrc, qfrc_applied=qfrc)

        def observe(self, view, info, curriculum):
            c = view.contacts
            box_pos = view.qpos[self.voc_layout.root_qpos_adr[0] + np.arange(7)]
            return jnp.concatenate([view.qpos, view.qvel, box_pos, c.points_p.reshape(-1), c.normals_p.reshape(-1),
                                    c.mask.reshape(-1).astype(jnp.float32), info.last_action])

        def evaluate(self, view, info, action, curriculum):
            c = view.contacts
            w, wm = primitive_wrenches(c.points_p, c.normals_p, c.mask, 0.1, 8, rc)  # (H, K, C*9, 6)
            sigma_r = support(self.basis, w, wm)  # (H, K, B)
            terms = contact_terms(self.sigma_h, sigma_r, contact_cfg)
            qa = self.voc_layout.root_qpos_adr[0]
            pose = object_pose_exp(view.qpos[qa : qa + 3], view.qpos[qa + 3 : qa + 7],
                                   info.task.target.root_pos_w[0], info.task.target.root_quat_w[0], 0.1, 0.5)
            rate = -0.005 * action_rate_l2(action, info.last_action)
            contact = weighted_contact_reward(terms, contact_cfg)
            fell = view.qpos[qa + 2] < 0.05
            return Evaluation(reward=contact + pose + rate, terms={"contact": contact, "pose": pose, "rate": rate},
                              terminated=fell, truncated=jnp.asarray(False), info=info,
                              metrics={k: v for k, v in terms.items()})

    return BenchEnv()


# ---------------------------------------------------------------------------
# Timing
# ---------------------------------------------------------------------------


@dataclasses.dataclass
class Row:
    scene: str
    collision: str
    impl: str
    mode: str
    envs: int
    solver: str
    iterations: int
    ls_iterations: int
    substeps: int
    cone: str
    candidate_pairs: int
    contact_slots: int
    nefc: int
    compile_s: float = float("nan")
    ms_per_call: float = float("nan")
    physics_steps_per_s: float = float("nan")
    env_steps_per_s: float = float("nan")
    status: str = "ok"


def _time_calls(fn, args_, repeats: int, warmup: int):
    import jax

    t0 = time.perf_counter()
    jax.block_until_ready(fn(*args_))
    compile_s = time.perf_counter() - t0
    for _ in range(warmup):
        jax.block_until_ready(fn(*args_))
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        jax.block_until_ready(fn(*args_))
        times.append(time.perf_counter() - t0)
    times.sort()
    return compile_s, times[len(times) // 2]


def run_row(scene, collision, impl, solver, iterations, ls_iterations, envs, mode, args) -> Row:
    import jax
    import jax.numpy as jnp
    import numpy as np
    from mujoco import mjx
    from mujoco.mjx._src import collision_driver

    from wbm.sim.env import PhysicsConfig, apply_physics_options

    base, _, _ = scene_model(scene, args, collision)
    default_substeps = 5 if scene == "sharpa" else 4  # robots' control rates: G1 50 Hz x 5 ms, Sharpa 20 Hz x 10 ms
    physics = PhysicsConfig(
        substeps=args.substeps or default_substeps,
        impl=impl,
        timestep=args.timestep,
        solver=solver,
        iterations=iterations,
        ls_iterations=ls_iterations,
        cone=args.cone,
        integrator=args.integrator,
        condim=args.condim,
        disable_eulerdamp=args.no_eulerdamp,
        naconmax=envs * args.warp_contacts_per_env if impl == "warp" else None,
        njmax=args.warp_njmax if impl == "warp" else None,
    )
    m = apply_physics_options(base, physics)
    pairs = sum(1 for _ in collision_driver.geom_pairs(m))
    djax = mjx.make_data(mjx.put_model(m, impl="jax"), impl="jax")  # static sizes (the jax layout)
    row = Row(
        scene=scene, collision=collision, impl=impl, mode=mode, envs=envs,
        solver={0: "pgs", 1: "cg", 2: "newton"}[int(m.opt.solver)], iterations=int(m.opt.iterations),
        ls_iterations=int(m.opt.ls_iterations), substeps=physics.substeps,
        cone={0: "pyramidal", 1: "elliptic"}[int(m.opt.cone)], candidate_pairs=pairs,
        contact_slots=int(djax._impl.contact.dist.shape[0]), nefc=int(djax._impl.efc_J.shape[0]),
    )
    key = jax.random.PRNGKey(args.seed)
    if mode == "physics":
        mm = mjx.put_model(m, impl=impl)
        if impl == "warp":
            template = mjx.make_data(m, impl="warp", naconmax=physics.naconmax, njmax=physics.njmax)
        else:
            template = mjx.make_data(mm, impl="jax")
        qpos0 = jnp.asarray(m.key_qpos[0] if m.nkey else m.qpos0, jnp.float32)
        ctrl0 = jnp.asarray(m.key_ctrl[0] if m.nkey else np.zeros(m.nu), jnp.float32)
        if scene != "sharpa":
            from robots.g1_dex3 import constants as gc

            ctrl0 = jnp.asarray(gc.stand_joint_pos(), jnp.float32)

        def init(k):
            qvel = 0.01 * jax.random.normal(k, (m.nv,))
            return mjx.forward(mm, template.replace(qpos=qpos0, qvel=qvel, ctrl=ctrl0))

        def rollout(d):
            return jax.lax.fori_loop(0, args.steps, lambda _, x: mjx.step(mm, x), d)

        data = jax.jit(jax.vmap(init))(jax.random.split(key, envs))
        fn = jax.jit(jax.vmap(rollout))
        row.compile_s, t = _time_calls(fn, (data,), args.repeats, args.warmup)
        row.ms_per_call = 1e3 * t
        row.physics_steps_per_s = envs * args.steps / t
    else:
        env = make_bench_env(scene, args, physics, collision)

        def one(state, xs):
            action, k = xs
            stepped = env.step(state, action)
            fresh = env.reset(k, stepped.curriculum)
            done = stepped.terminated | stepped.truncated
            return env.select_reset(done, fresh, stepped), stepped.reward

        def rollout(state, k):
            ks = jax.random.split(k, 2 * args.env_steps)
            actions = 0.1 * jax.random.normal(ks[0], (args.env_steps, env.action_size))
            _, rewards = jax.lax.scan(one, state, (actions, ks[args.env_steps:]))
            return rewards

        keys = jax.random.split(key, envs)
        states = jax.jit(jax.vmap(env.reset))(keys)
        fn = jax.jit(jax.vmap(rollout))
        row.compile_s, t = _time_calls(fn, (states, keys), args.repeats, args.warmup)
        rewards = np.asarray(fn(states, keys))
        if not np.all(np.isfinite(rewards)):
            row.status = "non-finite reward"
        row.ms_per_call = 1e3 * t
        row.env_steps_per_s = envs * args.env_steps / t
        row.physics_steps_per_s = row.env_steps_per_s * physics.substeps
    return row


# ---------------------------------------------------------------------------
# Main
# ---------------------------------------------------------------------------

COLUMNS = ["scene", "collision", "impl", "mode", "envs", "solver", "iters", "ls", "substeps", "cone", "cand. pairs",
           "contact slots", "nefc", "compile s", "ms/call", "physics steps/s", "env steps/s", "status"]


def _row_cells(r: Row) -> list:
    fmt = lambda x: "-" if x != x else x  # NaN -> "-"
    return [r.scene, r.collision, r.impl, r.mode, r.envs, r.solver, r.iterations, r.ls_iterations, r.substeps, r.cone,
            r.candidate_pairs, r.contact_slots, r.nefc, fmt(r.compile_s), fmt(r.ms_per_call),
            fmt(r.physics_steps_per_s), fmt(r.env_steps_per_s), r.status]


def _write_json(path: str, rows: list[Row]) -> None:
    target = Path(path)
    target.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=target.parent, prefix=target.name, suffix=".tmp")
    with os.fdopen(fd, "w") as f:
        clean = [{k: (None if isinstance(v, float) and v != v else v) for k, v in dataclasses.asdict(r).items()} for r in rows]
        json.dump(clean, f, indent=1)  # NaN -> null: strict JSON
    os.replace(tmp, target)


def main(argv=None) -> int:
    args = parse_args(argv)
    os.environ.setdefault("PYTHONUNBUFFERED", "1")
    if args.xla_flags:
        os.environ["XLA_FLAGS"] = (os.environ.get("XLA_FLAGS", "") + " " + args.xla_flags).strip()
    import jax

    if args.cache_dir:
        jax.config.update("jax_compilation_cache_dir", args.cache_dir)
        jax.config.update("jax_persistent_cache_min_compile_time_secs", 1.0)

    impls = []
    for i in args.impl:
        if i == "auto":
            impls.append("jax")
            try:
                import warp  # noqa: F401

                impls.append("warp")
            except Exception as e:  # not installed, or no usable device
                print(f"[sim bench] impl=warp skipped: `import warp` failed ({type(e).__name__}: {e})", flush=True)
        else:
            impls.append(i)
    impls = list(dict.fromkeys(impls))
    print(f"[sim bench] jax {jax.__version__} on {jax.devices()}; impls {impls}", flush=True)

    rows: list[Row] = []
    start = time.perf_counter()
    recorded = False

    def record(*_):
        nonlocal recorded
        if recorded:
            return
        recorded = True
        from benchmarks.report import append_table

        notes = (
            "physics = vmap of a fori_loop of mjx.step from the keyframe; env = the benchmark task's control step "
            "(action -> ctrl, substeps x [VOC (+ Sharpa wrist controller), mjx.step], contact readout, observation, "
            "wrench-support contact reward, NaN guard) plus the trainer's auto-reset, physics-equivalent rate = env "
            "steps/s x substeps. cand. pairs = geom pairs MJX collides every step; contact slots / nefc = MJX-JAX's "
            "static contact buffer / constraint rows per env. ms/call = median of timed calls; compile s = first call. "
            + args.notes
        )
        if rows:
            append_table("MJX scenes: physics and env steps/s", COLUMNS, [_row_cells(r) for r in rows], notes=notes,
                         record=args.record)

    def on_term(signum, frame):
        record()
        sys.exit(128 + signum)

    signal.signal(signal.SIGTERM, on_term)
    configs = itertools.product(args.scenes, args.collision, impls, args.solver, args.iterations, args.ls_iterations,
                                args.num_envs, args.modes)
    try:
        for scene, collision, impl, solver, iters, ls, envs, mode in configs:
            if args.time_budget is not None and time.perf_counter() - start > args.time_budget:
                print(f"[sim bench] time budget {args.time_budget} s reached; skipping the remaining rows", flush=True)
                break
            if scene == "g1_tracker" and mode == "env":
                continue  # no benchmark task in the tracker's world
            label = f"{scene} collision={collision} impl={impl} mode={mode} envs={envs} solver={solver} iters={iters} ls={ls}"
            print(f"[sim bench] {label} ...", flush=True)
            try:
                row = run_row(scene, collision, impl, solver, iters, ls, envs, mode, args)
            except Exception as e:  # one failing configuration must not end the sweep
                traceback.print_exc()
                row = Row(scene, collision, impl, mode, envs, str(solver), iters or -1, ls or -1, args.substeps or -1,
                          str(args.cone), -1, -1, -1, status=f"failed: {type(e).__name__}: {str(e)[:120]}")
            rows.append(row)
            print(f"[sim bench]   -> compile {row.compile_s:.1f} s, {row.ms_per_call:.2f} ms/call, "
                  f"{row.physics_steps_per_s:,.0f} physics steps/s, {row.env_steps_per_s:,.0f} env steps/s "
                  f"({row.status}; pairs {row.candidate_pairs}, slots {row.contact_slots}, nefc {row.nefc})", flush=True)
            if args.out:
                _write_json(args.out, rows)
    except KeyboardInterrupt:
        print("[sim bench] interrupted; recording the rows so far", flush=True)
    finally:
        record()
    return 0 if any(r.status == "ok" for r in rows) else 1


if __name__ == "__main__":
    sys.exit(main())
