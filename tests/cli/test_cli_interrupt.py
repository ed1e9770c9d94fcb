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

ROOT = pathlib.Path(__file__).resolve().parents[2]


def test_ctrl_c_during_data_motions(tmp_path):
    lib = tmp_path / "lib"
    env = {k: v for k, v in os.environ.items() if k != "WBM_DEBUG"}
    env["PYTHONPATH"] = str(ROOT)
    cmd = [sys.executable, "-m", "wbm", "data", "motions", "--out", str(lib), "--num-clips", "400", "--num-table-clips", "0", "--workers", "2"]
    # Its own session, as a terminal's foreground job: Ctrl-C signals the whole group, workers included.
    proc = subprocess.Popen(cmd, cwd=ROOT, env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, start_new_session=True)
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
