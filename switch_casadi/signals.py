"""SIGTERM as a clean exit, so that a terminated command still removes its temporary folders.

By default SIGTERM ends Python at once: no ``finally`` runs and every temporary build folder stays
in TMPDIR. Within ``terminate_cleanly()`` it raises SystemExit(143) (128 + SIGTERM, what a shell
reports) after one line on stderr; the with-blocks unwind, a running compiler is killed by
subprocess, and the folders go.
"""

from __future__ import annotations

import signal
import sys
import threading
from contextlib import contextmanager


@contextmanager
def terminate_cleanly(prog: str = "switch-casadi"):
    """Within the block, SIGTERM exits with status 143 through the normal unwinding (main thread only;
    elsewhere the block runs as it is)."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return

    def stop(signum, frame):
        print(f"{prog}: terminated", file=sys.stderr, flush=True)
        raise SystemExit(128 + signum)

    previous = signal.signal(signal.SIGTERM, stop)
    try:
        yield
    finally:
        signal.signal(signal.SIGTERM, previous)
