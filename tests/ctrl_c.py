"""Ctrl-C for the subprocesses the interrupt tests start, whatever the suite itself was started with.

A suite started in the background of a non-interactive shell (`pytest ... &`, a nohup'd job) runs with SIGINT
ignored, and every child inherits that across exec: Python then installs no KeyboardInterrupt handler and the
test's Ctrl-C is lost (2026-12-25: the four interrupt tests failed that way, one waiting 445 s for its command
to finish instead). The children get the default action back, as a terminal's foreground job has it.
"""

from __future__ import annotations

import contextlib
import signal


def default_sigint() -> None:
    """A `subprocess.Popen(preexec_fn=...)`: SIGINT back to its default action in the child, before exec."""
    signal.signal(signal.SIGINT, signal.SIG_DFL)


@contextlib.contextmanager
def python_sigint_handler():
    """This process's SIGINT as an interactive Python's (KeyboardInterrupt) for the block, then restored: the
    children it starts inherit the default action, not an ignored signal. Main thread only (`signal.signal`)."""
    before = signal.signal(signal.SIGINT, signal.default_int_handler)
    try:
        yield
    finally:
        signal.signal(signal.SIGINT, before)
