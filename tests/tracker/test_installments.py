"""Tracker installments: counters across resumed runs, the results table, the committed state without envs."""

import csv
import gzip
import io
import json
import math

import numpy as np
import pytest
from safetensors.numpy import load_file, save_file

from wbm.tracker import installments as inst


def _csv(path, rows):
    keys = ["iteration", "time/elapsed_s"]
    path.write_text(",".join(keys) + "\n" + "".join(f"{i},{t}\n" for i, t in rows))


def test_progress_sums_the_wall_time_of_each_installment(tmp_path):
    # Three installments: the clock restarts at each resume (60 + 90 + 30 s).
    _csv(tmp_path / "p.csv", [(1, 20.0), (2, 60.0), (3, 10.0), (4, 90.0), (5, 30.0)])
    p = inst.read_progress(tmp_path / "p.csv", steps_per_iteration=4096 * 24)
    assert (p.iterations, p.env_steps, p.installments) == (5, 5 * 4096 * 24, 3)
    assert p.train_minutes == pytest.approx((60 + 90 + 30) / 60)


def test_rows_go_under_the_markers_and_are_counted(tmp_path):
    md = tmp_path / "results.md"
    md.write_text("# Results\n\nSome text.\n")
    progress = inst.Progress(iterations=10, env_steps=983_040, train_minutes=7.25, installments=1)
    summary = {"clips": 35, "success_rate": 0.5, "mpjpe_local_mm": 51.23, "mpjpe_global_mm": 120.0,
               "wrist_err_global_mm": 150.04}
    assert inst.installments_so_far(md) == 0
    assert inst.append_installment_row(md, inst.installment_row(1, "2026-12-21", "H100", progress, summary)) == 1
    assert inst.append_installment_row(md, inst.installment_row(2, "2026-12-22", "H200", progress, None)) == 2
    text = md.read_text()
    assert text.startswith("# Results\n\nSome text.\n") and inst.installments_so_far(md) == 2
    rows = [line for line in text.splitlines() if line.startswith("| 1 ") or line.startswith("| 2 ")]
    assert rows[0] == "| 1 | 2026-12-21 | H100 | 983,040 | 7.2 | 35 | 0.500 | 51.2 | 120.0 | 150.0 |"
    assert rows[1].endswith("| – | – | – | – | – |")
    assert text.index(inst.INSTALLMENTS_BEGIN) < text.index(rows[0]) < text.index(inst.INSTALLMENTS_END)


def _run_with_a_checkpoint(tmp_path):
    """A run folder (`RUN_FILES`) with one checkpoint, iteration 7, whose train state holds no env batch."""
    run = tmp_path / "run"
    ckpt = run / "checkpoints" / "iter_00000007"
    ckpt.mkdir(parents=True)
    for name in inst.RUN_FILES:
        (run / name).write_text("x\n")
    header = {"format": "wbm.rl.checkpoint", "version": 1, "algo": "ppo", "ppo_config": {}, "obs_sizes": {},
              "action_size": 1, "iteration": 7, "env_steps": 7}
    (ckpt / "config.json").write_text(json.dumps(header))
    save_file({"params/w": np.zeros(2, np.float32), "opt/mu": np.ones(3, np.float32)}, str(ckpt / "train_state.safetensors"))
    return run, ckpt


def test_the_committed_state_refuses_a_checkpoint_with_the_env_batch(tmp_path):
    run, ckpt = _run_with_a_checkpoint(tmp_path)
    # As the run writes it: every float at 17 digits, a metric that appears late (an empty cell before).
    (run / "progress.csv").write_text(
        "iteration,late_metric,loss,step\n"
        + "".join(f"{i},{'' if i < 300 else repr(1 / i)},{repr(math.pi * i / 7)},{16 * i + 2**40}\n" for i in range(1, 500))
    )
    state = inst.save_training_state(run, tmp_path / "state")
    assert sorted(p.name for p in (state / "checkpoints" / "iter_00000007").iterdir()) == ["config.json", "train_state.safetensors"]
    # The progress is kept gzipped, every row and cell, integers exact and the rest to 4 significant digits, and the
    # same progress gives the same bytes (no change for git to see).
    assert sorted(p.name for p in state.iterdir()) == ["checkpoints", inst.STATE_PROGRESS, "run.json"]
    packed = (state / inst.STATE_PROGRESS).read_bytes()
    with open(run / "progress.csv") as f:
        written = list(csv.reader(f))
    kept = list(csv.reader(io.StringIO(gzip.decompress(packed).decode())))
    assert kept[0] == written[0] and len(kept) == len(written) == 500
    for w, k in zip(written[1:], kept[1:]):
        assert k[0] == w[0] and k[3] == w[3]  # iteration, step: exact (the step above 2**40)
        assert (k[1] == "") == (w[1] == "") and float(k[2]) == pytest.approx(float(w[2]), rel=5e-4)
        assert k[1] == "" or float(k[1]) == pytest.approx(float(w[1]), rel=5e-4)
    assert len(packed) < (run / "progress.csv").stat().st_size / 4
    assert inst.save_training_state(run, tmp_path / "again").joinpath(inst.STATE_PROGRESS).read_bytes() == packed
    save_file({"envs/qpos": np.zeros(2, np.float32)}, str(ckpt / "train_state.safetensors"))
    with pytest.raises(inst.InstallmentError, match="env batch"):
        inst.save_training_state(run, tmp_path / "state")
    assert (tmp_path / "state" / "checkpoints" / "iter_00000007").is_dir()  # the earlier state is untouched


def test_the_committed_state_links_its_policy_to_the_identical_shipped_one(tmp_path):
    run, ckpt = _run_with_a_checkpoint(tmp_path)
    save_file({"params/w": np.ones(2, np.float32)}, str(ckpt / "policy.safetensors"))
    shipped = tmp_path / "data" / "checkpoints" / "tracker"
    shipped.mkdir(parents=True)
    (shipped / "policy.safetensors").write_bytes((ckpt / "policy.safetensors").read_bytes())
    state = inst.save_training_state(run, tmp_path / "data" / "training" / "tracker", shipped_policy=shipped / "policy.safetensors")
    kept = state / "checkpoints" / "iter_00000007" / "policy.safetensors"
    assert kept.is_symlink() and not kept.readlink().is_absolute()  # relative: the repository can move
    assert kept.read_bytes() == (ckpt / "policy.safetensors").read_bytes()
    # The state's params/w differs from the policy's (zeros vs ones): kept; nothing is left to the policy file.
    assert sorted(load_file(str(kept.parent / "train_state.safetensors"))) == ["opt/mu", "params/w"]
    # A shipped policy that differs (another checkpoint shipped) is no reason to link: the state keeps its own file.
    (shipped / "policy.safetensors").write_bytes(b"other")
    state = inst.save_training_state(run, tmp_path / "data" / "training" / "tracker", shipped_policy=shipped / "policy.safetensors")
    kept = state / "checkpoints" / "iter_00000007" / "policy.safetensors"
    assert not kept.is_symlink() and kept.read_bytes() == (ckpt / "policy.safetensors").read_bytes()


def test_the_committed_state_leaves_the_policy_tensors_to_the_policy_file(tmp_path):
    from wbm.rl.checkpoint import read_train_state_tensors

    run, ckpt = _run_with_a_checkpoint(tmp_path)
    save_file({"params/w": np.zeros(2, np.float32)}, str(ckpt / "policy.safetensors"))  # the state's params/w, bit for bit
    state = inst.save_training_state(run, tmp_path / "state")
    kept = state / "checkpoints" / "iter_00000007"
    assert sorted(load_file(str(kept / "train_state.safetensors"))) == ["opt/mu"]
    assert json.loads((kept / "config.json").read_text())["files"]["state_in_policy"] == ["params/w"]
    tensors = read_train_state_tensors(kept)
    assert sorted(tensors) == ["opt/mu", "params/w"] and np.array_equal(tensors["params/w"], np.zeros(2, np.float32))
    assert sorted(load_file(str(ckpt / "train_state.safetensors"))) == ["opt/mu", "params/w"]  # the run's own is untouched
