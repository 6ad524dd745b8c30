"""Sweep cases run in a child process of their worker, so that a case over its time limit can be stopped.

A case inside SUNDIALS cannot be interrupted from Python, but a process can be killed. Each
worker thread keeps one child process (``python -m switch_casadi.studies.runner``) that runs
case after case and keeps its models and integrators between them. The worker waits for a
case's answer for at most its time limit; a child that overruns is killed at once (the worker
is free again), the case is recorded as failed with the reason, and the next case starts a new
child. The limit counts from when the child has the case's model built: a fresh child first
imports and builds, which is not the case's doing.

A child whose parent is gone (the worker was killed) exits by itself. Children, like the local
Dask workers (``dask_setup``, their preload), ignore SIGINT: Ctrl-C at a terminal reaches the
whole process group, and only the sweep's own process answers it (closing the workers).
"""

from __future__ import annotations

import atexit
import contextlib
import os
import signal
import socket
import subprocess
import sys
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass
from multiprocessing.connection import Connection


@dataclass
class Outcome:
    """What became of one call: "done" (value: the result), "timeout" or "died" (value: how)."""

    state: str
    value: object
    pid: int
    elapsed_s: float


class Runner:
    """One child process that calls functions for this process, each call with a time limit."""

    def __init__(self):
        self._proc: subprocess.Popen | None = None
        self._conn: Connection | None = None

    def call(self, prepare: Callable, run: Callable, args: tuple, limit: float | None) -> Outcome:
        """prepare(*args) (untimed; its errors are left for run to meet), then run(*args)
        within limit seconds (None: no limit). The functions must be importable by name."""
        if self._proc is None or self._proc.poll() is not None:
            self._start()
        pid = self._proc.pid
        try:
            self._conn.send((prepare, run, args))
        except OSError:
            return Outcome("died", self._stop(), pid, 0.0)
        if self._receive(None) is _DIED:                 # the model is built
            return Outcome("died", self._stop(), pid, 0.0)
        start = time.monotonic()
        reply = self._receive(limit)
        elapsed = time.monotonic() - start
        if reply is _LATE:
            self._stop()
            return Outcome("timeout", limit, pid, elapsed)
        if reply is _DIED:
            return Outcome("died", self._stop(), pid, elapsed)
        state, value = reply
        return Outcome(state, value, pid, elapsed)

    def _start(self) -> None:
        mine, theirs = socket.socketpair()
        with theirs:
            self._proc = subprocess.Popen([sys.executable, "-m", __name__, str(theirs.fileno())],
                                          pass_fds=(theirs.fileno(),), stdin=subprocess.DEVNULL)
        self._conn = Connection(mine.detach())

    def _receive(self, timeout: float | None):
        try:
            return self._conn.recv() if self._conn.poll(timeout) else _LATE
        except (EOFError, OSError):
            return _DIED

    def _stop(self) -> str:
        """Kill the child (if it still runs) and forget it; how it ended."""
        proc, self._proc = self._proc, None
        if self._conn is not None:
            self._conn.close()
            self._conn = None
        if proc is None:
            return "not started"
        if proc.poll() is None:
            proc.kill()
        code = proc.wait()
        return f"killed by {signal.Signals(-code).name}" if code < 0 else f"exit status {code}"

    def close(self) -> None:
        self._stop()


_LATE, _DIED = object(), object()
_LOCAL = threading.local()
_ALL: list[Runner] = []


def runner() -> Runner:
    """This thread's runner (one child process per worker thread)."""
    if getattr(_LOCAL, "runner", None) is None:
        _LOCAL.runner = Runner()
        _ALL.append(_LOCAL.runner)
    return _LOCAL.runner


@atexit.register
def _close_all() -> None:
    for r in _ALL:
        r.close()


# ----------------------------------------------------------------------------- the child
def serve(conn: Connection) -> None:
    """Answer calls until the parent closes the connection."""
    while True:
        try:
            prepare, run, args = conn.recv()
        except (EOFError, OSError):
            return
        with contextlib.suppress(Exception):   # run() meets the same error and records it
            prepare(*args)
        try:
            conn.send(("ready", None))
        except OSError:
            return
        try:
            reply = ("done", run(*args))
        except Exception as exc:
            reply = ("error", f"{type(exc).__name__}: {exc}")
        try:
            conn.send(reply)
        except OSError:   # the parent stopped waiting (timeout, or its worker is closing): nothing to answer
            return


def _exit_with(parent: int) -> None:
    """Exit as soon as the parent process is gone (CasADi releases the GIL while it computes)."""
    def watch():
        while os.getppid() == parent:
            time.sleep(1.0)
        os._exit(1)
    threading.Thread(target=watch, daemon=True).start()


def dask_setup(worker) -> None:
    """Preload of the sweep's local Dask workers: SIGINT is the sweep process's to answer."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)


if __name__ == "__main__":
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    _exit_with(os.getppid())
    serve(Connection(int(sys.argv[1])))
