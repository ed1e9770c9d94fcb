"""The residual installment's `wbm train residual` lines (tools/device/residual_installment.sh) parse through
the CLI into the run their comments promise, without a GPU or a compile: the script runs with a `python3`
that only records its arguments (the CPU preflight that trains, ~20 min, is tests/tools/test_device_preflight.py's
kind of test)."""

from __future__ import annotations

import os
import pathlib
import subprocess

import pytest

from wbm import cli
from wbm.residual.learners import flashsac_recipe

REPO = pathlib.Path(__file__).resolve().parents[2]
RECORDING_PYTHON = """#!/bin/sh
n=$(ls "$OUT" | grep -c '^argv_')
printf '%s\\0' "$@" > "$OUT/argv_$n"
"""


def _train_line(tmp_path, **env) -> list[str]:
    """The arguments of the script's `python3 -m wbm train residual` call under `env`."""
    bin_dir, out = tmp_path / "bin", tmp_path / "out"
    bin_dir.mkdir(exist_ok=True)
    out.mkdir(exist_ok=True)
    for old in out.glob("argv_*"):
        old.unlink()
    fake = bin_dir / "python3"
    fake.write_text(RECORDING_PYTHON)
    fake.chmod(0o755)
    run_env = {**os.environ, "PATH": f"{bin_dir}:{os.environ['PATH']}", "OUT": str(out), "WBM_SITE_READY": "1", **env}
    subprocess.run(["bash", "tools/device/residual_installment.sh"], cwd=REPO, env=run_env, check=True,
                   capture_output=True, timeout=60)
    calls = [p.read_bytes().split(b"\0")[:-1] for p in sorted(out.glob("argv_*"))]
    (line,) = [[a.decode() for a in c] for c in calls if c[:4] == [b"-m", b"wbm", b"train", b"residual"]]
    return line[2:]


@pytest.mark.parametrize("robot", ["sharpa", "g1_dex3"])
def test_the_installment_runs_the_robots_recipe_at_2048_envs(robot, tmp_path):
    name, command = cli.parse(_train_line(tmp_path, ROBOT=robot))
    command.check_options()
    assert name == "wbm train residual" and command.robot == robot and command.replay_to_device
    f = command.flashsac
    assert f.num_envs == 2048 and command.max_minutes == 7.4 and command.eval_episodes == 32
    recipe = flashsac_recipe(robot)
    if robot == "g1_dex3":  # the recipe but fp16 observations on every device
        assert f == type(f)(**{**recipe.__dict__, "replay_obs_dtype": "float16"})
        assert command.plan == pathlib.Path("data/plans/box_lift.plan.npz") and command.variants == "cws,none"
    else:
        assert f == recipe and command.variants == "cws,position,none"


@pytest.mark.parametrize("robot", ["sharpa", "g1_dex3"])
def test_the_dry_run_is_small_and_exact(robot, tmp_path):
    _, command = cli.parse(_train_line(tmp_path, ROBOT=robot, DRY_RUN="1"))
    command.check_options()
    f = command.flashsac
    assert (f.num_envs, f.buffer_capacity, f.batch_size, f.learning_starts, command.iterations) == (2, 2000, 32, 16, 2)
    assert not command.replay_to_device and command.eval_steps == 4
    if robot == "g1_dex3":
        assert (f.num_steps, f.network.actor_width, f.network.critic_width, f.n_step) == (4, 16, 16, 7)


def test_the_object_lever_of_the_scripts_comment_reaches_the_g1_task(tmp_path):
    lever = "--g1.weights.object-pos 10 --g1.object-pos-sigma 0.1 --g1.weights.object-rot 5 --g1.max-object-rot-err 0.70"
    assert lever in (REPO / "tools" / "device" / "residual_installment.sh").read_text()
    _, command = cli.parse(_train_line(tmp_path, ROBOT="g1_dex3", TASK_ARGS=lever))
    command.check_options()
    task = command.task_config("cws", plan="p.npz")
    assert (task.weights.object_pos, task.object_pos_sigma, task.weights.object_rot, task.max_object_rot_err) == (10.0, 0.1, 5.0, 0.70)
