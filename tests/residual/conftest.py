"""Shared fixtures: the box_lift reference and env, built once per session (MuJoCo C / jnp only)."""

from __future__ import annotations

import pytest
from residual_data import BOX_LIFT
from residual_jobs import G1_JOB_ITERATIONS, g1_train_command, least_g1_compile_effort


@pytest.fixture(scope="session")
def box_reference():
    from wbm.residual.config import sharpa_residual_config
    from wbm.residual.reference import load_sharpa_reference
    from wbm.residual.sharpa_task import CONTROL_HZ

    return load_sharpa_reference(BOX_LIFT, CONTROL_HZ, playback_speed=sharpa_residual_config(str(BOX_LIFT)).playback_speed)


@pytest.fixture(scope="session")
def box_env(box_reference):
    from wbm.residual.config import sharpa_residual_config
    from wbm.residual.sharpa_task import SharpaResidualEnv

    return SharpaResidualEnv(sharpa_residual_config(str(BOX_LIFT)), reference=box_reference)


@pytest.fixture(scope="session")
def box_backend(box_env):
    from wbm.sim.mujoco_c import MujocoBackend

    return MujocoBackend(box_env)


# ---- G1 + Dex3 (one plan from the shipped inpainting model, one untrained tracker, per session) ----


@pytest.fixture(scope="session")
def g1_files(tmp_path_factory):
    """(plan.npz of box_lift from the shipped inpainting planner, an untrained tracker checkpoint)."""
    from wbm.inpaint.planner import plan_from_demo
    from wbm.motion.plan import save_plan
    from wbm.tracker.policy import save_untrained_tracker

    root = tmp_path_factory.mktemp("g1_files")
    plan = save_plan(root / "box_lift.plan.npz", plan_from_demo(BOX_LIFT))
    tracker = save_untrained_tracker(root / "tracker", seed=0, hidden=(32,))
    return plan, tracker


@pytest.fixture(scope="session")
def g1_reference(g1_files):
    from wbm.residual.g1_reference import load_g1_reference
    from wbm.residual.g1_task import CONTROL_HZ

    return load_g1_reference(BOX_LIFT, g1_files[0], CONTROL_HZ)


@pytest.fixture(scope="session")
def g1_env(g1_files, g1_reference):
    from wbm.residual.g1_config import g1_residual_config
    from wbm.residual.g1_task import G1ResidualEnv

    cfg = g1_residual_config(str(BOX_LIFT), str(g1_files[0]), tracker=str(g1_files[1]))
    return G1ResidualEnv(cfg, reference=g1_reference)


@pytest.fixture(scope="session")
def g1_backend(g1_env):
    from wbm.sim.mujoco_c import MujocoBackend

    return MujocoBackend(g1_env)



# ---- one G1 FlashSAC job, shared by the G1 chain and the G1 FlashSAC test ----


@pytest.fixture(scope="session")
def g1_job(tmp_path_factory):
    """(job folder, tracker) of one `wbm train residual` G1 job: a shipped demo with no plan (planned with the
    shipped inpainting model), an untrained tracker, `G1_JOB_ITERATIONS` FlashSAC iterations (`g1_train_command`).

    The G1 chain (test_g1_chain.py) reads it as a user's job; the FlashSAC test (test_g1_flashsac.py) resumes a
    copy of it in the same process, which finds the job's env and compiled programs (`wbm.residual.train.task_env`,
    `variant_trainer`): the G1 residual iteration, the suite's largest program, is traced and compiled once, at
    XLA's least effort (`least_g1_compile_effort`: the iteration's compile 203 -> 128 CPU s at -O0; the job
    369 -> 314 CPU s with the fusion emitters off too; 3 iterations of 2 envs do not need fast code). Do not
    write into the folder: copy it (`shutil.copytree`)."""
    from wbm.tracker.policy import save_untrained_tracker

    root = tmp_path_factory.mktemp("g1_job")
    tracker = save_untrained_tracker(root / "tracker", seed=0, hidden=(32,))
    out = root / "job"
    with least_g1_compile_effort():
        g1_train_command(out, tracker, G1_JOB_ITERATIONS).run()
    return out, tracker
