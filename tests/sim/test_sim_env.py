"""The env core on the toy finger-box task: jit, shapes, fresh auto-reset, NaN guard, C vs MJX."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
import pytest

from sim_toy_env import EPISODE_STEPS, NUM_ENVS, NUM_STEPS
from wbm.sim.env import EnvError, PhysicsConfig, apply_physics_options
from wbm.sim.mujoco_c import MujocoBackend

pytestmark = pytest.mark.slow  # one MJX compile of the toy task, shared by the module (see conftest)


def _at(tree, t, n=None):
    return jax.tree_util.tree_map(lambda x: x[t] if n is None else x[t, n], tree)


def test_env_is_immutable(toy_run):
    with pytest.raises(AttributeError, match="immutable"):
        toy_run.env.substeps = 2


def test_observation_size_from_eval_shape(toy_run):
    env = toy_run.env
    sizes = env.observation_size()
    # qpos 9 + qvel 8 + contact mask (2 hands x 1 part x 2 links) 4 + points 12; critic adds 4 forces.
    assert sizes == {"policy": (33,), "critic": (37,)}
    assert env.ctrl_dt == pytest.approx(4 * 0.002)


def test_reset_and_step_shapes(toy_result):
    actions, init, traj, final_obs = toy_result
    assert init.obs["policy"].shape == (NUM_ENVS, 33)
    assert traj.obs["policy"].shape == (NUM_STEPS, NUM_ENVS, 33)
    assert traj.reward.shape == (NUM_STEPS, NUM_ENVS) and traj.terminated.dtype == jnp.bool_
    assert set(traj.metrics) == {"reward/hold", "reward/effort", "contacts", "nan_resets"}
    assert all(float(jnp.abs(v).max()) == 0.0 for v in init.metrics.values())  # reset metrics are zeros
    assert np.all(np.asarray(init.reward) == 0.0)
    # The step counter counts control steps; the VOC curriculum passes through.
    np.testing.assert_array_equal(np.asarray(traj.info.step[:3]), [[1, 1], [2, 2], [3, 3]])
    assert float(traj.curriculum["voc_scale"][0, 0]) == 1.0
    # Contacts: both fingertips press the box (the task's squeeze) by step 3.
    assert np.all(np.asarray(traj.metrics["contacts"][3]) == 2.0)
    # Rewards: the VOC holds the box: hold term near 1.
    assert np.all(np.asarray(traj.metrics["reward/hold"][:5]) > 0.9)


def test_autoreset_is_fresh_not_cached(toy_result):
    actions, init, traj, final_obs = toy_result
    env_qpos0 = np.asarray(init.data.qpos[0])
    t = EPISODE_STEPS - 1  # the 6th step hits the time limit
    assert not np.any(np.asarray(traj.truncated[t - 1]))
    assert np.all(np.asarray(traj.truncated[t])) and not np.any(np.asarray(traj.terminated[t]))
    assert np.all(np.asarray(traj.info.step[t]) == 0)  # the state to act from is a reset one
    assert np.all(np.asarray(traj.data.qvel[t]) == 0.0)
    qpos = np.asarray(traj.data.qpos[t])
    np.testing.assert_allclose(qpos[:, :7], np.broadcast_to(env_qpos0[:7], (NUM_ENVS, 7)), atol=1e-7)  # box back home
    fresh_slides, first_slides = qpos[:, 7:9], np.asarray(init.data.qpos[:, 7:9])
    assert np.all(np.abs(fresh_slides - first_slides) > 1e-6)  # a new random start, not the first state again
    # final_obs is the observation reached before the reset (to bootstrap the truncation).
    assert not np.allclose(np.asarray(final_obs["policy"][t]), np.asarray(traj.obs["policy"][t]))
    np.testing.assert_allclose(np.asarray(final_obs["policy"][t - 1]), np.asarray(traj.obs["policy"][t - 1]))


def test_nan_guard_resets_only_the_broken_env(toy_run, toy_result):
    actions, _, traj, _ = toy_result
    bad = np.asarray(actions).copy()
    bad[2, 1] = np.nan  # env 1 gets a NaN action at step 2: its ctrl, then its physics, go NaN
    _, traj2, final2 = toy_run.run(bad)
    nan_resets = np.asarray(traj2.metrics["nan_resets"])
    assert nan_resets.sum() == 1.0 and nan_resets[2, 1] == 1.0
    assert bool(traj2.terminated[2, 1]) and float(traj2.reward[2, 1]) == 0.0
    assert int(traj2.info.step[2, 1]) == 0  # replaced by a fresh reset
    for leaf in jax.tree_util.tree_leaves((traj2.obs, traj2.reward, final2, traj2.data.qpos, traj2.data.qvel)):
        assert np.all(np.isfinite(np.asarray(leaf)))  # nothing non-finite reaches the batch
    # The neighbour is untouched: env 0 is bit-identical to the clean run.
    np.testing.assert_array_equal(np.asarray(traj2.data.qpos[:, 0]), np.asarray(traj.data.qpos[:, 0]))
    np.testing.assert_array_equal(np.asarray(traj2.reward[:, 0]), np.asarray(traj.reward[:, 0]))


def test_mujoco_c_backend_agrees_with_mjx(toy_run, toy_result):
    actions, init, traj, _ = toy_result
    env = toy_run.env
    reset_keys, _ = toy_run.keys()
    backend = MujocoBackend(env)
    state = backend.reset(reset_keys[0])
    np.testing.assert_allclose(np.asarray(state.obs["policy"]), np.asarray(init.obs["policy"][0]), atol=1e-5)
    for t in range(EPISODE_STEPS - 1):
        state = backend.step(state, np.asarray(actions[t, 0]))
        mjx_qpos = np.asarray(traj.data.qpos[t, 0])
        np.testing.assert_allclose(backend.data.qpos, mjx_qpos, atol=3e-4)  # m / rad after (t+1) x 4 substeps
        assert float(state.reward) == pytest.approx(float(traj.reward[t, 0]), abs=0.02)
        np.testing.assert_array_equal(
            np.asarray(state.obs["policy"][17:21]), np.asarray(traj.obs["policy"][t, 0, 17:21])
        )  # the same contacts are on in both simulators
    # Not vacuous: the fingers moved into the box and both touch it.
    assert np.all(backend.data.qpos[7:9] - np.asarray(init.data.qpos[0, 7:9]) > 0.003)
    assert float(state.metrics["contacts"]) == 2.0


def test_nan_guard_catches_a_blow_up_before_it_turns_non_finite(toy_run):
    from wbm.sim.env import physics_state_ok

    q = np.zeros(3, np.float32)
    assert bool(physics_state_ok(q, np.array([0.0, 60.0, -999.0]), 1e3))
    assert not bool(physics_state_ok(q, np.array([0.0, 60.0, -1001.0]), 1e3))  # finite, but a blow-up under way
    assert bool(physics_state_ok(q, np.array([0.0, 60.0, -1001.0]), None))
    assert not bool(physics_state_ok(q, np.array([0.0, np.inf, 0.0]), None))
    assert PhysicsConfig().max_qvel == 1e3
    # MuJoCo C: a box flung at 5 km/s is finite, and the guard ends the episode as a NaN reset.
    backend = MujocoBackend(toy_run.env)
    state = backend.reset(jax.random.PRNGKey(0))
    backend.data.qvel[2] = 5e3
    state = backend.step(state, np.zeros(2, np.float32))
    assert np.all(np.isfinite(backend.data.qvel))
    assert float(state.metrics["nan_resets"]) == 1.0 and bool(state.terminated)


def test_mujoco_c_rollout_and_time_limit(toy_run):
    backend = MujocoBackend(toy_run.env)
    out = backend.rollout(lambda obs: np.zeros(2, np.float32), jax.random.PRNGKey(3), num_steps=20)
    assert out["qpos"].shape == (EPISODE_STEPS + 1, toy_run.env.mj_model.nq)  # stops at the time limit
    assert out["truncated"][-1] and not out["truncated"][:-1].any()
    assert np.all(out["metrics/reward/hold"] > 0.9)


def test_mujoco_c_backend_on_a_model_with_shifted_geom_ids(toy_run):
    # A viewer-like variant: an extra visual geom first shifts every geom id; the backend
    # rebuilds its contact layout for its own model, so the observation is unchanged.
    from sim_scenes import finger_box_spec

    spec = finger_box_spec(gravity=True, floor=True, finger_kp=500.0)
    g = spec.worldbody.add_geom()
    g.type, g.size, g.contype, g.conaffinity = mujoco.mjtGeom.mjGEOM_SPHERE, [0.01, 0, 0], 0, 0
    g.pos = [1.0, 1.0, 1.0]
    shifted = spec.compile()
    env = toy_run.env
    a, b = MujocoBackend(env), MujocoBackend(env, model=shifted)
    key = jax.random.PRNGKey(7)
    sa, sb = a.reset(key), b.reset(key)
    for _ in range(4):
        sa, sb = a.step(sa, np.zeros(2)), b.step(sb, np.zeros(2))
    assert float(sa.metrics["contacts"]) == 2.0
    np.testing.assert_allclose(np.asarray(sb.obs["critic"]), np.asarray(sa.obs["critic"]), atol=1e-5)


def test_physics_options_applied_to_a_copy():
    from sim_scenes import finger_box_spec

    model = finger_box_spec().compile()
    cfg = PhysicsConfig(
        substeps=2, timestep=0.004, solver="cg", iterations=2, ls_iterations=3, cone="elliptic", condim=1,
        disable_eulerdamp=True, integrator="euler",
    )
    m = apply_physics_options(model, cfg)
    assert m.opt.timestep == 0.004 and m.opt.solver == mujoco.mjtSolver.mjSOL_CG
    assert m.opt.iterations == 2 and m.opt.ls_iterations == 3 and m.opt.cone == mujoco.mjtCone.mjCONE_ELLIPTIC
    assert m.opt.disableflags & mujoco.mjtDisableBit.mjDSBL_EULERDAMP
    collides = (m.geom_contype | m.geom_conaffinity) != 0
    assert np.all(m.geom_condim[collides] == 1)
    assert model.opt.timestep == 0.002 and model.opt.solver != mujoco.mjtSolver.mjSOL_CG  # original untouched
    with pytest.raises(EnvError, match="solver"):
        apply_physics_options(model, PhysicsConfig(solver="pgs"))
    with pytest.raises(EnvError, match="impl"):
        apply_physics_options(model, PhysicsConfig(impl="torch"))
