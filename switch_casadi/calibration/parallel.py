"""The replays of several recordings evaluated in parallel, in forked worker processes.

The workers are forked after the first evaluation, so each inherits the built model and
integrators; worker w keeps recordings w, w + W, ... for the whole fit (their state, such as the
direction sizes, stays with them), so results do not depend on scheduling.
"""

from __future__ import annotations

import contextlib
import multiprocessing

from ..errors import SimulationError


def _reply(conn, work, *args) -> None:
    """Send work(*args)'s results, or its failure (a SimulationError whole: it pickles; anything else by
    its message, reported in the parent rather than lost in the worker)."""
    try:
        conn.send(("ok", work(*args)))
    except SimulationError as exc:
        conn.send(("simulation", exc))
    except Exception as exc:
        conn.send(("error", f"{type(exc).__name__}: {exc}"))


def _gather(replies, n: int, what: str) -> list:
    """Results of n items from (reply, indices) pairs, in item order; the first failure raised."""
    out: list = [None] * n
    failure = None
    for (status, payload), indices in replies:
        if status == "ok":
            for i, result in zip(indices, payload, strict=True):
                out[i] = result
        else:
            failure = failure or (status, payload)
    if failure is not None:
        status, payload = failure
        if status == "simulation":
            raise payload
        raise RuntimeError(f"{what} failed: {payload}")
    return out


def _evaluate(replays, p, seeds, shifts) -> list:
    if shifts is None:
        return [r.evaluate(p, seeds) for r in replays]
    return [r.evaluate(p, seeds, shifts[i]) for i, r in enumerate(replays)]


def _serve(conn, replays) -> None:
    while True:
        task = conn.recv()
        if task is None:
            return
        p, seeds, shifts = task
        _reply(conn, _evaluate, replays, p, seeds, shifts)


class ReplayPool:
    """workers processes, each evaluating a fixed share of the replays."""

    def __init__(self, replays, workers: int):
        context = multiprocessing.get_context("fork")
        self.n = len(replays)
        self._workers = []
        for w in range(min(workers, self.n)):
            mine = list(range(w, self.n, workers))
            parent, child = context.Pipe()
            process = context.Process(target=_serve, args=(child, [replays[i] for i in mine]), daemon=True)
            process.start()
            child.close()
            self._workers.append((parent, process, mine))

    def evaluate(self, p, seeds, shifts=None) -> list:
        """Each replay's (Y, dY) (``Replay.evaluate``); shifts: per replay, its events' (or None)."""
        for conn, _, mine in self._workers:
            conn.send((p, seeds, None if shifts is None else [shifts[i] for i in mine]))
        return _gather([(conn.recv(), mine) for conn, _, mine in self._workers], self.n, "a replay worker")

    def close(self) -> None:
        for conn, process, _ in self._workers:
            with contextlib.suppress(BrokenPipeError, OSError):
                conn.send(None)
            process.join(timeout=5)
            if process.is_alive():
                process.terminate()
        self._workers = []


def _run_group(conn, function, items) -> None:
    _reply(conn, lambda: [function(item) for item in items])
    conn.close()


def fork_map(function, items, workers: int, key=None) -> list:
    """[function(item) for item in items] on ``workers`` forked processes.

    Items with the same key(item) run in the same process, one after another (so what they share,
    a model and its integrators, is built once); the groups are dealt to the processes largest
    first (without a key, the items one by one in turn). Results come back in the order of items.
    """
    items = list(items)
    groups: dict = {}
    for i, item in enumerate(items):
        groups.setdefault(key(item) if key else i, []).append(i)
    shares: list[list[int]] = [[] for _ in range(max(1, min(workers, len(groups))))]
    for members in sorted(groups.values(), key=len, reverse=True):
        min(shares, key=len).extend(members)
    context = multiprocessing.get_context("fork")
    running = []
    for share in shares:
        parent, child = context.Pipe()
        process = context.Process(target=_run_group, args=(child, function, [items[i] for i in share]), daemon=True)
        process.start()
        child.close()
        running.append((parent, process, share))
    replies = []
    for conn, process, share in running:
        replies.append((conn.recv(), share))
        process.join()
    return _gather(replies, len(items), "a worker")
