"""The VOC schedules as functions of the plan: the release's fixed G1 schedule and the gated Sharpa one."""

from __future__ import annotations

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from residual_data import BOX_LIFT
from wbm.residual.config import sharpa_residual_config
from wbm.residual.curriculum import (
    replanned_curriculum,
    residual_curriculum,
    schedule_progress,
    sharpa_voc_schedule,
    task_curriculum,
)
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


KEYS = ("voc_scale", "voc_stage", "voc_stage_start", "frame0_prob", "progress")


def _installments(curriculum_fn, start, calls, steps_per_iter: float = 1e5, metric: float = 1.0):
    """The curriculum after every iteration of a run trained in installments, as `train_variants` drives it.

    `calls`: `(planned_iters, iterations)` per call; a resumed call (every one after the first) runs its first
    2 iterations on the saved plan (before its first timed iteration), then re-plans: plan = `planned_iters`
    iterations, anchored at the env steps done (`replanned_curriculum`). Rows: (call, iteration, entries).
    """
    step = jax.jit(lambda c, e: curriculum_fn(c, CurriculumInfo(0, e, {"env/contact_reward": jnp.asarray(metric)})))
    cur, done, rows = dict(start), 0, []
    for call, (planned, iterations) in enumerate(calls):
        for i in range(iterations):
            if i == (2 if call else 0):
                cur = replanned_curriculum(cur, planned * steps_per_iter, done * steps_per_iter if call else None)
            done += 1
            cur = step(cur, jnp.asarray(done * steps_per_iter, jnp.float32))
            rows.append((call, done, {k: float(cur[k]) for k in KEYS}))
    return rows


def _never_back(rows) -> None:
    for (_, it, a), (_, _, b) in zip(rows, rows[1:]):
        assert b["progress"] >= a["progress"], (it, a, b)
        assert b["frame0_prob"] >= a["frame0_prob"], (it, a, b)
        assert b["voc_scale"] <= a["voc_scale"] and b["voc_stage"] >= a["voc_stage"], (it, a, b)


def test_a_resumed_g1_run_continues_its_schedule_where_it_stopped():
    fn = residual_curriculum(g1_residual_config(str(BOX_LIFT), "plan.npz"))
    start = task_curriculum(G1RewardWeights())
    # The third G1 GPU run (docs/results.md): three budgeted calls, 6.0M / 11.3M / 16.0M env steps done; before
    # the anchor its progress fell back 1.0 -> 0.53 -> 0.71 and frame0_prob went 0.5 -> 0 -> 0.5.
    rows = _installments(fn, start, [(60, 60), (113, 53), (160, 47)])
    _never_back(rows)
    assert [r["progress"] for c, _, r in rows if c == 0][-1] == pytest.approx(1.0)
    assert all(r["voc_scale"] == 0.0 and r["frame0_prob"] == 0.5 for c, _, r in rows if c > 0)  # its last stage
    # Interrupted at 60 % of a 1,000-iteration plan, resumed on a longer one (done + 1,000): the rest of the
    # schedule (0.6 -> 1) runs over the new plan, the frame-0 starts where they fall in it.
    rows = _installments(fn, start, [(1000, 400), (1400, 1000)], steps_per_iter=1e4)
    _never_back(rows)
    second = [(it, r) for c, it, r in rows if c == 1]
    assert second[0][1]["progress"] == pytest.approx(0.4 + 1e-3)  # the saved plan, until the first timed iteration
    assert second[-1][1]["progress"] == pytest.approx(1.0) and second[-1][1]["frame0_prob"] == 0.5
    assert second[-1][1]["voc_stage"] == 6 and second[-1][1]["voc_scale"] == 0.0  # its last stage by the plan's end
    # progress = 0.402 + 0.598 (it - 402) / 998: VOC 0 from progress 0.6, frame-0 starts from 0.825 and 0.875.
    at = lambda p: 402 + (p - 0.402) / 0.598 * 998  # noqa: E731
    assert min(it for it, r in second if r["voc_scale"] == 0.0) == pytest.approx(at(0.6), abs=1.5)
    assert min(it for it, r in second if r["frame0_prob"] == 0.25) == pytest.approx(at(0.825), abs=1.5)
    assert min(it for it, r in second if r["frame0_prob"] == 0.5) == pytest.approx(at(0.875), abs=1.5)


def test_a_resumed_gated_run_keeps_its_stage_start_and_reaches_voc_0():
    fn = residual_curriculum(sharpa_residual_config(str(BOX_LIFT)))
    from wbm.residual.config import RewardWeights

    # Interrupted at 30 % of a 200-iteration plan (stage 3, VOC 0.25, since ~25.6 % of it), resumed on done + 500.
    rows = _installments(fn, task_curriculum(RewardWeights()), [(200, 60), (560, 500)], steps_per_iter=1e4)
    _never_back(rows)
    stopped = [r for c, _, r in rows if c == 0][-1]
    assert stopped["voc_stage"] == 3 and 0.256 <= stopped["voc_stage_start"] < 0.27
    second = [r for c, _, r in rows if c == 1]
    assert all(r["voc_stage_start"] == stopped["voc_stage_start"] for r in second if r["voc_stage"] == 3)
    # Stage 3 lasts its 6 % of the schedule from where it started, on the new clock.
    stage4 = next(r for r in second if r["voc_stage"] == 4)
    assert stage4["progress"] - stopped["voc_stage_start"] == pytest.approx(0.316 - 0.256, abs=2e-3)
    assert second[-1]["progress"] == pytest.approx(1.0)
    assert second[-1]["voc_scale"] == 0.0 and second[-1]["frame0_prob"] == 0.5


def test_a_new_plan_without_a_resume_is_the_fresh_runs_env_steps_over_plan():
    start = task_curriculum(G1RewardWeights())
    cur = dict(start, plan_env_steps=jnp.asarray(1e12, jnp.float32), voc_stage_start=jnp.asarray(0.0))
    cur = replanned_curriculum(cur, 5e6)  # a fresh budgeted run's first plan: the anchor stays (0, 0)
    assert float(cur["progress_anchor"]) == 0.0 and float(cur["progress_anchor_env_steps"]) == 0.0
    for steps in (0.0, 1.23e6, 5e6, 6e6):
        assert float(schedule_progress(cur, steps)) == np.float32(steps) / np.float32(5e6)  # bit for bit
    # A new plan without an anchor (a fresh run's first plan) after a resume: progress past the anchor moves forward, never back.
    anchored = replanned_curriculum(dict(cur, voc_stage_start=jnp.asarray(0.5)), 8e6, anchor_env_steps=6e6)
    assert float(anchored["progress_anchor"]) == pytest.approx(1.2) and float(anchored["voc_stage_start"]) == 0.5
    shrunk = replanned_curriculum(anchored, 7e6)
    assert float(schedule_progress(shrunk, 6.5e6)) > float(schedule_progress(anchored, 6.5e6)) > 1.2
