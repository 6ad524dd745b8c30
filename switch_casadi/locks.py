"""Exclusive locks on files shared between processes (a sweep's output folder, a compiled library).

The lock is the kernel's (``flock``): it is held while the lock file is open in the holding
process and released when that process ends, however it ends, so a lock file left behind by a
killed process is free and is simply taken over. The holder writes who it is (pid, host, start
time) into the file, which lets a refused caller name it; the record is cleared on release.
"""

from __future__ import annotations

import json
import logging
import os
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from datetime import datetime
from pathlib import Path

try:
    import fcntl
except ImportError:   # not POSIX: no locks (held() says so)
    fcntl = None

log = logging.getLogger(__name__)


class LockHeldError(Exception):
    """Another process holds the lock; ``holder`` is its record (possibly empty)."""

    def __init__(self, path: Path, holder: dict):
        self.path, self.holder = path, holder
        super().__init__(f"{path} is held by {describe(holder)}")

    def __reduce__(self):
        return type(self), (self.path, self.holder)


def describe(holder: dict) -> str:
    """'pid 123 on host h since 2026-12-15 07:20:53', or what is known of it."""
    if not holder:
        return "another process (it has not written its record yet)"
    return f"pid {holder.get('pid')} on host {holder.get('host')} since {holder.get('started')}"


@contextmanager
def held(path: Path, wait: bool = True, on_wait: Callable[[dict], None] | None = None) -> Iterator[None]:
    """Hold the exclusive lock of ``path`` (created if missing) for the with block.

    wait=False: raise LockHeldError at once if another process holds it; else block until it is
    free, calling on_wait(holder record) once first. On a file system without locks the block
    runs unlocked, with a warning.
    """
    fd = os.open(path, os.O_RDWR | os.O_CREAT, 0o666)
    try:
        locked = _acquire(fd, Path(path), wait, on_wait)
        if locked:
            import socket  # imported here: only a lock taken (a compilation) needs it, not every import
            _write(fd, {"pid": os.getpid(), "host": socket.gethostname(),
                        "started": datetime.now().astimezone().isoformat(timespec="seconds")})
        try:
            yield
        finally:
            if locked:
                os.ftruncate(fd, 0)
    finally:
        os.close(fd)   # releases the lock


def _acquire(fd: int, path: Path, wait: bool, on_wait) -> bool:
    """Take the lock (True), or find that the system has none (False, with a warning)."""
    if fcntl is None:
        log.warning("cannot lock %s (no file locks on this system): concurrent use is not detected", path)
        return False
    try:
        fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        return True
    except BlockingIOError:
        holder = _read(fd)
        if not wait:
            raise LockHeldError(path, holder) from None
        if on_wait is not None:
            on_wait(holder)
        fcntl.flock(fd, fcntl.LOCK_EX)
        return True
    except OSError as exc:   # e.g. ENOLCK on a file system that does not lock
        log.warning("cannot lock %s (%s): concurrent use is not detected", path, exc.strerror or exc)
        return False


def _read(fd: int) -> dict:
    try:
        record = json.loads(os.pread(fd, 4096, 0) or b"{}")
    except (OSError, ValueError):
        return {}
    return record if isinstance(record, dict) else {}


def _write(fd: int, record: dict) -> None:
    data = json.dumps(record).encode()
    os.ftruncate(fd, 0)
    os.pwrite(fd, data, 0)
