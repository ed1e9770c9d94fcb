"""A budgeted run (`max_minutes`) plans its length after the first timed iteration, so the VOC schedule runs
to its last stage inside the budget; a budgeted resume plans again, its schedule continues where it stopped
(a checkpoint from before the progress anchor too) and the VOC never goes back up; FlashSAC's cosine lr
continues across a resume the same way.

The env is a point mass carrying the residual task's curriculum entries and gate metric (constant, so the
gate converges at once): `train_variants`'s budget path compiles in seconds and runs thousands of
iterations in a few seconds, where the Sharpa task would take minutes to compile on a CPU.
"""

from __future__ import annotations

import dataclasses
import types

import jax.numpy as jnp
import numpy as np
import pytest
from safetensors.numpy import load_file, save_file

from wbm.residual.config import sharpa_residual_config
from wbm.residual.curriculum import PROGRESS_ANCHOR_DEFAULTS, residual_curriculum, schedule_progress, task_curriculum
from wbm.residual.train import (
    PROVISIONAL_PLAN, RunConfig, _Progress, _replan_if_late, _set_plan, read_csv_rows, train_variants, variant_grid,
)
from wbm.rl.checkpoint import RUN_CHECKPOINTS, STATE_FILE, latest_checkpoint
from wbm.rl.config import NetworkConfig, PPOConfig
from wbm.rl.curriculum import CurriculumInfo
from wbm.rl.flashsac import FlashSACState, LrAnchor, cosine_lr, lr_fractions
from wbm.rl.flashsac_config import FlashSACConfig
from wbm.rl.toy import PointMass
from wbm.sim.voc import VOC_SCALES

from residual_data import BOX_LIFT

LAST_STAGE = len(VOC_SCALES) - 1


@dataclasses.dataclass(frozen=True)
class ScheduledPointMass:
    """`PointMass` with the residual curriculum (VOC state, plan, reward weights) and a constant gate metric."""

    base: PointMass = PointMass(episode_steps=16)
    action_size: int = 2
    robot_name: str = "point_mass"
    num_frames: int = 16
    substeps: int = 1

    def action_layout(self) -> dict[str, tuple[int, int]]:
        return {"accel": (0, 2)}

    def default_curriculum(self):
        return {**task_curriculum(sharpa_residual_config(str(BOX_LIFT)).weights), **self.base.default_curriculum()}

    def _with_gate(self, state):
        metrics = {**state.metrics, "contact_reward": jnp.zeros(())}
        return dataclasses.replace(state, metrics=metrics)

    def reset(self, key, curriculum=None):
        return self._with_gate(self.base.reset(key, self.default_curriculum() if curriculum is None else curriculum))

    def step(self, state, action):
        return self._with_gate(self.base.step(state, action))


def _budgeted(out, minutes: float) -> RunConfig:
    return RunConfig(
        task=sharpa_residual_config(str(BOX_LIFT)),
        learner=PPOConfig(
            num_envs=4, num_steps=4, num_epochs=1, num_minibatches=1, num_iterations=10,
            network=NetworkConfig(actor_hidden=(8,), critic_hidden=(8,)),
        ),
        variants=variant_grid(["cws", "none"], [0]),
        out=str(out),
        max_minutes=minutes,  # seconds: thousands of toy iterations once compiled
        reserve_s=0.5,
        final_eval=False,
        checkpoint_minutes=1e9,
        print_every_s=1e9,
    )


# Compile-bound (tests/xla_effort.py): the file cold 48.1 -> 36.6 CPU s; the 0.08-minute budget still fits ~800
# iterations against >= 30 asked (819 at -O0, 712 at the default effort, load ~3.7; docs/benchmarks.md, sixth pass).
@pytest.mark.usefixtures("least_optimized_xla")
def test_budgeted_run_reaches_the_last_voc_stage_and_a_resume_keeps_it(tmp_path):
    env = ScheduledPointMass()
    # Compile outside the budget: a fixed plan of 2 iterations (the compiled programs are reused in-process).
    warm = train_variants(dataclasses.replace(_budgeted(tmp_path / "warm", 1.0), max_iterations=2), env=env)
    assert warm["planned_env_steps_per_run"] == 2 * 4 * 4
    first = train_variants(_budgeted(tmp_path, 0.08), env=env)
    steps_per_iter = 4 * 4
    assert first["iterations"] >= 30, f"the budget fit only {first['iterations']} iterations"  # ~0.55 of a plan to VOC 0
    planned = first["planned_env_steps_per_run"]
    assert planned is not None and planned < PROVISIONAL_PLAN
    # The run ends at its plan (a plan the rate would not finish shrinks; a late slowdown may cut the last few).
    assert 0.9 * planned <= first["iterations"] * steps_per_iter <= planned
    for name, r in first["runs"].items():
        assert r["final_voc_stage"] == LAST_STAGE and r["final_voc_scale"] == 0.0, name
    rows = read_csv_rows(tmp_path / "cws_s0" / "progress.csv")
    stages = [r["curriculum/voc_stage"] for r in rows]
    assert stages == sorted(stages) and len(set(stages)) == len(VOC_SCALES)  # every stage, in order
    reached = next(i for i, s in enumerate(stages) if s == LAST_STAGE) + 1
    assert reached <= 0.9 * first["iterations"]  # VOC 0 with training left at it (published: at 0.55 of the plan)

    # The checkpoints as written before the progress anchor existed: the resume fills it with (0, 0).
    for name in ("cws_s0", "none_s0"):
        _without_progress_anchor(latest_checkpoint(tmp_path / name / RUN_CHECKPOINTS))
    # Its setup reads the checkpoints and compiles the resumed envs' reset inside its budget (seconds on a loaded
    # CPU: with the first call's 0.08 minutes it once had no iteration left), so it gets a longer budget.
    second = train_variants(_budgeted(tmp_path, 0.3), env=env)
    assert second["resumed"] and second["iterations"] > first["iterations"]
    planned = second["planned_env_steps_per_run"]  # done + what fit this call
    assert planned > first["iterations"] * steps_per_iter and second["iterations"] * steps_per_iter <= planned
    rows = read_csv_rows(tmp_path / "cws_s0" / "progress.csv")
    after = [r for r in rows if r["iteration"] > first["iterations"]]
    assert after and all(r["curriculum/voc_stage"] == LAST_STAGE for r in after)  # the VOC never goes back up
    assert after[-1]["curriculum/plan_env_steps"] == planned
    # The schedule continues across the resume: progress (1 at the first call's end) and the frame-0 starts
    # never go back (before the anchor: progress fell to done / new plan and frame0_prob to 0).
    for key in ("curriculum/progress", "curriculum/frame0_prob"):
        values = [r[key] for r in rows if key in r]
        assert values == sorted(values), key
    before = [r for r in rows if r["iteration"] <= first["iterations"] and "curriculum/progress" in r]
    assert after[-1]["curriculum/progress"] > before[-1]["curriculum/progress"]
    assert after[-1]["curriculum/frame0_prob"] == 0.5


def _without_progress_anchor(checkpoint) -> None:
    """Rewrites `checkpoint` as one from before the progress anchor (no `curriculum/progress_anchor*` tensors)."""
    file = checkpoint / STATE_FILE
    saved = load_file(str(file))
    tensors = {k: v for k, v in saved.items() if k.removeprefix("curriculum/") not in PROGRESS_ANCHOR_DEFAULTS}
    assert len(tensors) == len(saved) - len(PROGRESS_ANCHOR_DEFAULTS)
    save_file(tensors, str(file))


def test_a_plan_shrunk_late_continues_the_schedule_and_still_reaches_voc_0():
    """`_replan_if_late` on the budget test's stall (seen 2026-12-25, a loaded CPU): planned 628 iterations, slow
    from iteration 213 on, re-planned to 232. The gated Sharpa schedule (constant gate metric: it converges)
    keeps its progress at the shrink and runs the stages left over the 19 iterations after it; rescaling the
    progress there (0.34 -> 0.92) had left the run at VOC stage 6 of 8."""
    steps_per_iter, planned, shrink_at, fits = 16, 628, 213, 232
    fn = residual_curriculum(sharpa_residual_config(str(BOX_LIFT)))
    cur = dict(task_curriculum(sharpa_residual_config(str(BOX_LIFT)).weights), plan_env_steps=jnp.asarray(float(planned * steps_per_iter)))
    stages, progress = [], []

    def iterate(cur, it):
        cur = fn(cur, CurriculumInfo(it, jnp.asarray(float(it * steps_per_iter)), {"env/contact_reward": jnp.asarray(0.5)}))
        stages.append(int(cur["voc_stage"]))
        progress.append(float(cur["progress"]))
        return cur

    for it in range(1, shrink_at + 1):
        cur = iterate(cur, it)
    assert 0 < stages[-1] < LAST_STAGE
    job = types.SimpleNamespace(steps_per_iter=steps_per_iter, cfg=PPOConfig(), console=types.SimpleNamespace(print=lambda *a: None))
    p = _Progress(
        ts=_State(curriculum=cur), resumed=False, iteration=shrink_at, plan=float(planned * steps_per_iter),
        plan_provisional=False, planned_iters=planned, loggers=[], deadline=100.0, t_compile=0.0, eval_future=None,
        budget_plan=(0.0, 2),
    )
    # The rate since the plan (made at iteration 2, time 0) at which 97 % of the time left fits 19.5 iterations.
    rate = p.deadline / (shrink_at - 2 + (fits - shrink_at + 0.5) / 0.97)
    _replan_if_late(job, p, now=(shrink_at - 2) * rate)
    assert p.planned_iters == fits
    cur = p.ts.curriculum
    assert float(schedule_progress(cur, shrink_at * steps_per_iter)) == pytest.approx(progress[-1], abs=1e-6)  # continuous
    for it in range(shrink_at + 1, fits + 1):
        cur = iterate(cur, it)
    assert progress[-1] == pytest.approx(1.0, abs=1e-5)
    assert np.all(np.diff(progress) > 0) and np.all(np.diff(stages) >= 0)
    reached = stages.index(LAST_STAGE) + 1
    assert shrink_at < reached < fits  # VOC 0 after the shrink, with iterations left at it


@dataclasses.dataclass(frozen=True)
class _State:
    curriculum: dict


def _host_state(**entries) -> _State:
    """Two variants' curricula on a plan of 1,000 env steps with a fresh run's anchor, `entries` over them."""
    cur = {
        "plan_env_steps": jnp.asarray([1000.0, 1000.0]),
        "progress_anchor": jnp.zeros(2),
        "progress_anchor_env_steps": jnp.zeros(2),
        "voc_stage": jnp.asarray([3, 5], jnp.int32),
        "voc_stage_start": jnp.asarray([0.2, 0.5]),  # progress units: env steps 200 and 500
    }
    return _State(curriculum={**cur, **{k: jnp.asarray(v) for k, v in entries.items()}})


def test_a_new_plan_keeps_the_stage_and_the_env_step_it_started_at():
    out = _set_plan(_host_state(), 4000.0)  # a fresh run's first plan
    np.testing.assert_allclose(np.asarray(out.curriculum["plan_env_steps"]), [4000.0, 4000.0])
    np.testing.assert_allclose(np.asarray(out.curriculum["voc_stage_start"]) * 4000.0, [200.0, 500.0], rtol=1e-6)
    np.testing.assert_array_equal(np.asarray(out.curriculum["voc_stage"]), [3, 5])
    np.testing.assert_array_equal(np.asarray(out.curriculum["progress_anchor"]), [0.0, 0.0])
    assert out.curriculum["voc_stage_start"].dtype == jnp.float32


def test_a_resumed_plan_continues_the_progress_where_it_stopped():
    # Resumed at 600 env steps of the 1,000 planned: progress 0.6, then the rest (0.6 -> 1) over a plan of 1,600.
    out = _set_plan(_host_state(), 1600.0, anchor_env_steps=600.0)
    cur = out.curriculum
    np.testing.assert_allclose(np.asarray(cur["progress_anchor"]), [0.6, 0.6], rtol=1e-6)
    np.testing.assert_array_equal(np.asarray(cur["progress_anchor_env_steps"]), [600.0, 600.0])
    np.testing.assert_allclose(np.asarray(schedule_progress(cur, 600.0)), [0.6, 0.6], rtol=1e-6)  # continuous
    np.testing.assert_allclose(np.asarray(schedule_progress(cur, 1100.0)), [0.8, 0.8], rtol=1e-6)
    np.testing.assert_allclose(np.asarray(schedule_progress(cur, 1600.0)), [1.0, 1.0], rtol=1e-6)
    np.testing.assert_allclose(np.asarray(cur["voc_stage_start"]), [0.2, 0.5])  # stages began before: kept
    # A run that had finished (1,000 of 1,000) trains on at its end; the same plan again moves nothing.
    done = _set_plan(_host_state(), 1500.0, anchor_env_steps=1000.0).curriculum
    assert np.all(np.asarray(schedule_progress(done, 1500.0)) >= 1.0)
    same = _set_plan(_host_state(), 1000.0, anchor_env_steps=600.0).curriculum
    np.testing.assert_array_equal(np.asarray(same["progress_anchor"]), [0.0, 0.0])


def _flashsac_state(cfg: FlashSACConfig, updates: int, planned_updates: float, anchor=(0.0, 0)) -> FlashSACState:
    """A FlashSAC state holding only what the lr schedule reads (two variants), the rest None."""
    fields = {f.name: None for f in dataclasses.fields(FlashSACState)}
    plan = planned_updates * cfg.num_envs / cfg.updates_per_collection  # env steps
    return FlashSACState(**{
        **fields,
        "updates": jnp.full((2,), updates, jnp.int32),
        "planned_env_steps": jnp.full((2,), plan, jnp.float32),
        "lr_anchor": LrAnchor(fraction=jnp.full((2,), anchor[0], jnp.float32), updates=jnp.full((2,), anchor[1], jnp.int32)),
        "curriculum": _host_state().curriculum,
    })


def _at(ts: FlashSACState, updates: int) -> FlashSACState:
    return dataclasses.replace(ts, updates=jnp.full_like(ts.updates, updates))


def test_a_resumed_plan_continues_the_cosine_lr_where_it_stopped():
    cfg = FlashSACConfig(num_envs=4, updates_per_collection=2, actor_every=2)
    env_steps = lambda updates: updates * cfg.num_envs / cfg.updates_per_collection
    fresh = _flashsac_state(cfg, 600, 1000.0)
    critic, actor = (np.asarray(f) for f in lr_fractions(cfg, fresh))
    np.testing.assert_array_equal(critic, np.float32(600) / np.float32(1000))  # upstream's u / U, bit for bit
    np.testing.assert_array_equal(actor, np.float32(300) / np.float32(1000))  # the actor's own clock a / U
    # Resumed at update 600 of the 1,000 planned (fraction 0.6) onto a plan of 1,600 updates: the lr is continuous
    # and the rest of the cosine (0.6 -> 1) runs over the new plan; before the anchor it read 600 / 1,600 (lr back up).
    resumed = _set_plan(fresh, env_steps(1600), anchor_env_steps=env_steps(600), cfg=cfg)
    np.testing.assert_allclose(np.asarray(resumed.lr_anchor.fraction), [0.6, 0.6], rtol=1e-6)
    np.testing.assert_array_equal(np.asarray(resumed.lr_anchor.updates), [600, 600])
    for updates, want_critic, want_actor in ((600, 0.6, 0.3), (1100, 0.8, 0.4), (1600, 1.0, 0.5)):
        critic, actor = lr_fractions(cfg, _at(resumed, updates))
        np.testing.assert_allclose(np.asarray(critic), want_critic, rtol=1e-6)
        np.testing.assert_allclose(np.asarray(actor), want_actor, rtol=1e-6)  # ends at 1 / actor_every, as a fresh run
    lrs = [float(cosine_lr(cfg, lr_fractions(cfg, _at(resumed, u))[0][0])) for u in range(600, 1700, 100)]
    assert lrs == sorted(lrs, reverse=True) and lrs[-1] == pytest.approx(cfg.lr_min)
    assert lrs[0] == pytest.approx(float(cosine_lr(cfg, lr_fractions(cfg, fresh)[0][0])))
    # The plan of the first call again moves nothing (the resume is exact); a plan made within a call keeps the
    # anchor and rescales what follows it (a fresh run's first plan: u / U as before).
    same = _set_plan(fresh, env_steps(1000), anchor_env_steps=env_steps(600), cfg=cfg)
    np.testing.assert_array_equal(np.asarray(same.lr_anchor.fraction), [0.0, 0.0])
    within = _set_plan(resumed, env_steps(2600), cfg=cfg)
    np.testing.assert_array_equal(np.asarray(within.lr_anchor.updates), [600, 600])
    np.testing.assert_allclose(np.asarray(lr_fractions(cfg, _at(within, 1600))[0]), 0.8, rtol=1e-6)
    # A finished schedule resumed on a longer plan stays at lr_min.
    done = _set_plan(_at(fresh, 1000), env_steps(1500), anchor_env_steps=env_steps(1000), cfg=cfg)
    assert float(cosine_lr(cfg, lr_fractions(cfg, _at(done, 1400))[0][0])) == pytest.approx(cfg.lr_min)
    with pytest.raises(TypeError, match="FlashSACConfig"):
        _set_plan(fresh, env_steps(1600), anchor_env_steps=env_steps(600))
