"""The VOC schedules as functions of the plan: the release's fixed G1 schedule and the gated Sharpa one."""

from __future__ import annotations

import dataclasses

import jax.numpy as jnp
import numpy as np
import pytest

from residual_data import BOX_LIFT
from wbm.residual.config import sharpa_residual_config
from wbm.residual.curriculum import residual_curriculum, sharpa_voc_schedule, task_curriculum
from wbm.residual.g1_config import G1RewardWeights, g1_residual_config
from wbm.rl.curriculum import CurriculumInfo
from wbm.sim.voc import voc_stage_durations


def _run(curriculum_fn, start, plan: float, fractions, metric: float = 1.0):
    """The curriculum after each progress fraction in `fractions` (called in order, as the trainer does)."""
    cur = dict(start, plan_env_steps=jnp.asarray(plan, jnp.float32))
    out = []
    for i, f in enumerate(fractions):
        cur = curriculum_fn(cur, CurriculumInfo(i, jnp.asarray(f * plan, jnp.float32), {"env/contact_reward": jnp.asarray(metric)}))
        out.append({k: float(cur[k]) for k in ("voc_scale", "frame0_prob", "progress")})
    return out


def test_g1_schedule_is_the_releases_on_any_plan():
    cfg = g1_residual_config(str(BOX_LIFT), "plan.npz")
    fn = residual_curriculum(cfg)
    assert not fn.voc.gate  # the release's G1 curriculum is fixed
    fractions = np.round(np.arange(0.0, 1.0001, 0.0125), 4) + 1e-4  # just past each boundary, as a real iteration
    for plan in (3.4e6, 350e6):  # the shape is a function of the plan alone
        rows = _run(fn, task_curriculum(G1RewardWeights()), plan, fractions)
        scale = {f: r["voc_scale"] for f, r in zip(fractions, rows)}
        expect = lambda f: [1.0, 0.75, 0.5, 0.25, 0.1, 0.05, 0.0][min(int(np.floor(f * 10 + 1e-6)), 6)]  # noqa: E731
        for f in fractions:
            assert scale[f] == pytest.approx(expect(f)), (plan, f)
        assert min(f for f in fractions if scale[f] == 0.0) == pytest.approx(0.6, abs=1e-3)  # VOC 0 from 60 % of the run
        prob = {f: r["frame0_prob"] for f, r in zip(fractions, rows)}
        assert all(prob[f] == 0.0 for f in fractions if f < 0.825)
        assert all(prob[f] == 0.25 for f in fractions if 0.825 <= f < 0.875)
        assert all(prob[f] == 0.5 for f in fractions if f >= 0.875)


def test_sharpa_schedule_keeps_the_published_points_and_its_gate():
    cfg = sharpa_residual_config(str(BOX_LIFT))
    fn = residual_curriculum(cfg)
    assert fn.voc.gate
    assert fn.schedule.durations() == pytest.approx(voc_stage_durations(1.0))
    assert fn.schedule == sharpa_voc_schedule(cfg.late_fraction, cfg.late_frame0_prob)
    fractions = np.linspace(0.0, 1.0, 201)
    from wbm.residual.config import RewardWeights

    start = task_curriculum(RewardWeights())
    rows = _run(fn, start, 1e6, fractions, metric=1.0)  # a constant metric converges after the gate's minimum
    reached = [f for f, r in zip(fractions, rows) if r["voc_scale"] == 0.0]
    assert reached and reached[0] >= 138 / 250 - 1e-6  # never before the published point of VOC 0
    assert rows[-1]["frame0_prob"] == 0.5 and all(r["frame0_prob"] == 0.0 for f, r in zip(fractions, rows) if f < 0.8 - 1e-9)
    # A rising (never converged) contact reward holds each stage, but at most twice its length.
    rising = dataclasses.replace(fn)
    cur = dict(start, plan_env_steps=jnp.asarray(1e6, jnp.float32))
    for i, f in enumerate(fractions):
        cur = rising(cur, CurriculumInfo(i, jnp.asarray(f * 1e6, jnp.float32), {"env/contact_reward": jnp.asarray(float(i))}))
        if f < 2 * 34 / 250 - 0.01:
            assert float(cur["voc_scale"]) == 1.0, f
    assert float(cur["voc_scale"]) < 1.0
