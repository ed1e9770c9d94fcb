"""MJX vs MuJoCo C for a Sharpa residual policy: its MJX actions replayed open loop in MuJoCo C.

For each table collision (`SharpaResidualConfig.table_collision`) it runs one
evaluation episode of the checkpoint's deterministic policy in MJX (frame 0,
VOC 0; `wbm.residual.replay_check.record_mjx`), replays exactly those actions
in MuJoCo C from the same reset (`replay_mujoco`), once per MuJoCo C variant
(solver budget, cone, impratio, noslip, object friction: one setting changed at
a time in C only), and once more in C with the actions perturbed by a small
Gaussian (`--noise`, raw action units): that last row is the open-loop replay's
own sensitivity, the floor under which no simulator setting can bring the two.
It prints one markdown row per replay: the object gap between the two tracks
(largest, mean, first frame above 1 cm), each track's highest object point and
the robot contact counts at two frames.

    python benchmarks/sharpa_replay_check.py runs/residual/box_lift/cws_s0 --tables box plane

MJX on a 2-core CPU: ~1.5-4 min per 220-step episode (one env), MuJoCo C ~20 s.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import pathlib
import sys
import time

import numpy as np

ROOT = pathlib.Path(__file__).resolve().parents[1]
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

C_VARIANTS = ("base", "newton100/50", "elliptic", "impratio1", "noslip10", "object_friction0.7", "object_friction1.5")


def parse_args(argv=None) -> argparse.Namespace:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("checkpoint", help="a Sharpa residual checkpoint, its checkpoints/ folder or its run folder")
    ap.add_argument("--tables", nargs="+", default=["box", "plane"], help="table collisions to compare (box, plane)")
    ap.add_argument("--c-variants", nargs="+", default=["base"], help=f"MuJoCo C settings to replay under, of {C_VARIANTS}")
    ap.add_argument("--noise", type=float, default=1e-4, help="std of the action perturbation of the sensitivity row (0: none)")
    ap.add_argument("--steps", type=int, default=None, help="control steps (default: the whole episode)")
    ap.add_argument("--frames", type=int, nargs=2, default=(80, 120), help="frames whose contact counts are printed")
    ap.add_argument("--json", default=None, help="also write the rows here")
    return ap.parse_args(argv)


def c_variant(env, name: str):
    """The env of MuJoCo C variant `name`: `env` with one physics setting changed (MJX is never run on it)."""
    from wbm.residual.sharpa_task import SharpaResidualEnv, physics_config

    base = physics_config(env.cfg)
    build = lambda physics: SharpaResidualEnv(env.cfg, reference=env.reference, physics=physics)  # noqa: E731
    if name == "base":
        return env
    if name == "newton100/50":
        return build(dataclasses.replace(base, iterations=100, ls_iterations=50))
    if name == "elliptic":
        return build(dataclasses.replace(base, cone="elliptic"))
    out = build(base)
    m = out.mj_model  # MujocoBackend copies this model: edit it before the backend is built
    if name == "impratio1":
        m.opt.impratio = 1.0
    elif name == "noslip10":
        m.opt.noslip_iterations = 10
    elif name.startswith("object_friction"):
        mu = float(name[len("object_friction"):])
        for b in out.part_body:
            for g in range(m.body_geomadr[b], m.body_geomadr[b] + m.body_geomnum[b]):
                m.geom_friction[g, 0] = mu
    else:
        raise SystemExit(f"--c-variants: {name!r} is not one of {C_VARIANTS}")
    return out


def main(argv=None) -> None:
    args = parse_args(argv)
    import jax
    import jax.numpy as jnp

    from wbm.residual.evaluate import load_checkpoint_env
    from wbm.residual.replay_check import divergence, record_mjx, replay_mujoco
    from wbm.residual.sharpa_task import SharpaResidualEnv
    from wbm.rl.checkpoint import Policy

    env0, ckpt = load_checkpoint_env(args.checkpoint)
    if env0.robot_name != "sharpa_bimanual":
        raise SystemExit(f"{args.checkpoint}: a {env0.robot_name} checkpoint; this check is for the Sharpa task")
    policy = Policy(ckpt)
    key = jax.random.PRNGKey(0)
    steps = env0.episode_steps if args.steps is None else min(args.steps, env0.episode_steps)
    f1, f2 = (min(f, steps) for f in args.frames)
    rows = []
    print("| table | MuJoCo C replay | max gap cm | mean gap cm | first frame > 1 cm | top z MJX / C m | contacts MJX / C at "
          f"{f1}, {f2} | invalid MJX / C |")
    print("|---|---|---|---|---|---|---|---|")
    for table in args.tables:
        env = SharpaResidualEnv(dataclasses.replace(env0.cfg, table_collision=table), reference=env0.reference)
        cur = env.eval_curriculum(0.0)
        for k, v in ckpt.metadata.get("task", {}).get("weights", {}).items():
            cur["w/" + k] = jnp.asarray(v, jnp.float32)
        t0 = time.monotonic()
        mjx_track = record_mjx(env, key, cur, steps, policy=policy)
        mjx_s = time.monotonic() - t0
        replays = [(name, c_variant(env, name), mjx_track.actions) for name in args.c_variants]
        if args.noise > 0:
            rng = np.random.default_rng(0)
            noisy = mjx_track.actions + args.noise * rng.standard_normal(mjx_track.actions.shape).astype(np.float32)
            replays.append((f"base, actions + N(0, {args.noise:g}) (vs the base C replay)", env, noisy))
        c_tracks = {}
        for name, c_env, actions in replays:
            t0 = time.monotonic()
            c_track = replay_mujoco(c_env, key, cur, actions)
            c_s = time.monotonic() - t0
            against = c_tracks.get("base", mjx_track) if name.startswith("base, actions") else mjx_track
            c_tracks[name] = c_track
            d = divergence(against, c_track)
            row = {
                "table": table, "c_variant": name, "max_cm": d["max_cm"], "mean_cm": d["mean_cm"], "first_1cm": d["first_1cm"],
                "top_z_a": float(np.nanmax(against.part_pos[..., 2])), "top_z_c": float(np.nanmax(c_track.part_pos[..., 2])),
                "contacts_a": [float(against.contacts[f1]), float(against.contacts[f2])],
                "contacts_c": [float(c_track.contacts[f1]), float(c_track.contacts[f2])],
                "invalid_a": d["invalid_a"], "invalid_c": d["invalid_b"], "mjx_s": mjx_s, "c_s": c_s,
            }
            rows.append(row)
            print(f"| {table} | {name} | {row['max_cm']:.2f} | {row['mean_cm']:.2f} | {row['first_1cm']} | "
                  f"{row['top_z_a']:.3f} / {row['top_z_c']:.3f} | {row['contacts_a'][0]:.0f} / {row['contacts_c'][0]:.0f}, "
                  f"{row['contacts_a'][1]:.0f} / {row['contacts_c'][1]:.0f} | {row['invalid_a']} / {row['invalid_c']} |", flush=True)
    if args.json:
        from wbm.fileio import atomic_write_text

        atomic_write_text(pathlib.Path(args.json), json.dumps(rows, indent=2) + "\n")


if __name__ == "__main__":
    main()
