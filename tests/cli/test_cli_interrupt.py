"""Ctrl-C in `wbm data motions` with worker processes: one line, status 130, and the unfinished
library (clips without index.json) is refused by the commands that read it."""

import os
import pathlib
import signal
import subprocess
import sys
import time

import pytest

from wbm.motion.format import MotionFormatError
from wbm.motion.loaders import load_motion_library

from ctrl_c import default_sigint, python_sigint_handler

ROOT = pathlib.Path(__file__).resolve().parents[2]


def test_ctrl_c_during_data_motions(tmp_path):
    lib = tmp_path / "lib"
    env = {k: v for k, v in os.environ.items() if k != "WBM_DEBUG"}
    env["PYTHONPATH"] = str(ROOT)
    cmd = [sys.executable, "-m", "wbm", "data", "motions", "--out", str(lib), "--num-clips", "400", "--num-table-clips", "0", "--workers", "2"]
    # Its own session, as a terminal's foreground job: Ctrl-C signals the whole group, workers included.
    proc = subprocess.Popen(cmd, cwd=ROOT, env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, start_new_session=True,
                            preexec_fn=default_sigint)
    try:
        deadline = time.monotonic() + 120
        while len(list(lib.glob("*.npz"))) < 2 and time.monotonic() < deadline and proc.poll() is None:
            time.sleep(0.5)
        assert proc.poll() is None, proc.communicate()
        os.killpg(proc.pid, signal.SIGINT)
        out, err = proc.communicate(timeout=120)
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
    assert proc.returncode == 130 and err == "wbm data motions: interrupted\n", err
    assert not (lib / "index.json").exists()
    with pytest.raises(MotionFormatError, match="run that did not finish"):
        load_motion_library(lib)


def test_the_library_workers_start_with_ctrl_c_ignored():
    """A spawned worker imports wbm before its initializer runs; a Ctrl-C then printed a traceback beside the
    command's one line (the test above, once, on a loaded machine). Processes started inside the guard begin with
    SIGINT ignored (inherited across exec: Python installs no KeyboardInterrupt handler); the parent's is restored."""
    from wbm.motion.synth import _children_start_ignoring_sigint

    probe = [sys.executable, "-c", "import signal; print(signal.getsignal(signal.SIGINT) == signal.SIG_IGN)"]
    with python_sigint_handler():  # as a terminal's command has it, even when the suite runs with SIGINT ignored
        before = signal.getsignal(signal.SIGINT)
        with _children_start_ignoring_sigint():
            inside = subprocess.run(probe, capture_output=True, text=True, check=True).stdout.strip()
        outside = subprocess.run(probe, capture_output=True, text=True, check=True).stdout.strip()
        assert signal.getsignal(signal.SIGINT) is before
    assert (inside, outside) == ("True", "False")


def test_ctrl_c_while_the_tracker_compiles_ends_at_once_and_leaves_nothing(tmp_path):
    """Ctrl-C waited for the XLA compile (minutes on a CPU), then exited 139 (a segfault) and left run.json;
    now it ends within seconds, status 130, one line, and the new run folder is gone."""
    import shutil

    lib = tmp_path / "lib"
    lib.mkdir()
    for clip in sorted((ROOT / "data" / "motions").glob("*.npz"))[:4]:
        shutil.copy(clip, lib / clip.name)
    run = tmp_path / "run"
    env = {k: v for k, v in os.environ.items() if k != "WBM_DEBUG"}
    env["PYTHONPATH"] = str(ROOT)
    env["PYTHONUNBUFFERED"] = "1"  # the "tracker: ..." line, printed as the learner starts compiling
    cmd = [sys.executable, "-m", "wbm", "train", "tracker", "--motions", str(lib), "--out", str(run),
           "--ppo.num-envs", "2", "--train.iterations", "2", "--jax-cache", "None", "--no-progress-bar"]
    proc = subprocess.Popen(cmd, cwd=ROOT, env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, start_new_session=True,
                            preexec_fn=default_sigint)
    try:
        first = proc.stdout.readline()
        assert first.startswith("tracker: "), (first, proc.poll())
        # Inside the learner's init (its trace, then compiles that take minutes here without a cache); 15 s until
        # 2026-12-25, which kept a compile running beside the other worker for 10 s more than the point needs.
        time.sleep(5.0)
        assert proc.poll() is None, proc.communicate()
        os.killpg(proc.pid, signal.SIGINT)
        out, err = proc.communicate(timeout=60)  # a hang guard: the compile alone takes minutes here
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
    assert proc.returncode == 130 and err.endswith("wbm train tracker: interrupted; nothing was written\n"), (proc.returncode, err)
    assert not run.exists()
