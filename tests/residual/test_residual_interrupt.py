"""Ctrl-C while `wbm train residual` compiles (minutes on a CPU) ends the command at once and writes nothing."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import threading
import time

from ctrl_c import default_sigint
from residual_data import BOX_LIFT


def test_ctrl_c_while_compiling_ends_at_once_with_nothing_written(tmp_path):
    out = tmp_path / "run"
    # The README's CPU smoke command.
    cmd = [sys.executable, "-m", "wbm", "train", "residual", "--demo", str(BOX_LIFT), "--variants", "cws,none",
           "--iterations", "2", "--flashsac.num-envs", "2", "--flashsac.buffer-capacity", "2000",
           "--flashsac.learning-starts", "16", "--flashsac.batch-size", "32", "--out", str(out)]
    env = dict(os.environ, PYTHONUNBUFFERED="1", JAX_PLATFORMS="cpu")
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, env=env, preexec_fn=default_sigint)
    watchdog = threading.Timer(600.0, proc.kill)  # a hang fails the test instead of the suite
    watchdog.start()
    lines = []
    try:
        for line in proc.stdout:
            lines.append(line)
            if line.startswith("compiling"):
                break
        assert lines and lines[-1].startswith("compiling"), "".join(lines)
        time.sleep(3.0)  # well inside the compile
        assert out.is_dir() and proc.poll() is None
        proc.send_signal(signal.SIGINT)
        rest = proc.stdout.read()
        rc = proc.wait(timeout=60)  # the compile alone takes minutes here: an ignored Ctrl-C times out
    finally:
        watchdog.cancel()
        proc.kill()
    assert rc == 130, "".join(lines) + rest
    assert "nothing was written" in rest and "Traceback" not in rest
    assert not out.exists()
