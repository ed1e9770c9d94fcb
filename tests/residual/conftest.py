"""Shared fixtures: the box_lift reference and env, built once per session (MuJoCo C / jnp only)."""

from __future__ import annotations

import pytest
from residual_data import BOX_LIFT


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
