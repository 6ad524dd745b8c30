"""Forked workers of the calibration: results in item order, items that share a key in one process,
a worker's failure raised in the parent (a SimulationError whole, anything else by its message)."""

import os

import pytest

from switch_casadi import SimulationError
from switch_casadi.calibration.parallel import ReplayPool, fork_map


def square_and_pid(x):
    return x * x, os.getpid()


def fails_on_three(x):
    if x == 3:
        raise SimulationError(1.25, "idas", "IDA_CONV_FAIL at t = 1.25 s")
    if x == 4:
        raise ValueError("four is not allowed")
    return x


class Replay:
    """Stands in for a calibration replay: evaluate(p, seeds) -> (its index, p + seeds, its process)."""

    def __init__(self, index, fail=None):
        self.index, self.fail = index, fail

    def evaluate(self, p, seeds):
        if self.fail:
            raise self.fail
        return self.index, p + seeds, os.getpid()


def test_fork_map_keeps_the_order_and_groups_by_key():
    items = list(range(7))
    out = fork_map(square_and_pid, items, workers=2, key=lambda x: x % 2)
    assert [value for value, _ in out] == [x * x for x in items]
    pids: dict[int, set] = {}
    for x, (_, pid) in zip(items, out, strict=True):
        pids.setdefault(x % 2, set()).add(pid)
    assert all(len(p) == 1 for p in pids.values())               # a key's items run in one process
    assert pids[0] != pids[1] and os.getpid() not in pids[0] | pids[1]   # two forked workers, not this one


def test_fork_map_raises_a_workers_failure():
    with pytest.raises(SimulationError) as err:
        fork_map(fails_on_three, [1, 2, 3], workers=2)
    assert err.value.t_reached == 1.25 and err.value.solver == "idas"
    assert err.value.solver_message == "IDA_CONV_FAIL at t = 1.25 s"
    with pytest.raises(RuntimeError, match="a worker failed: ValueError: four is not allowed"):
        fork_map(fails_on_three, [4, 5], workers=2)


def test_replay_pool_deals_the_replays_for_the_whole_fit():
    pool = ReplayPool([Replay(i) for i in range(5)], workers=2)
    try:
        first, second = pool.evaluate(10, 1), pool.evaluate(20, 2)
    finally:
        pool.close()
    assert [r[:2] for r in first] == [(i, 11) for i in range(5)] and [r[1] for r in second] == [22] * 5
    assert [r[2] for r in first] == [r[2] for r in second]        # each replay stays with its worker
    assert len({r[2] for r in first}) == 2 and first[0][2] == first[2][2] == first[4][2]   # 0, 2, 4 in one


def test_replay_pool_raises_a_workers_failure():
    pool = ReplayPool([Replay(0), Replay(1, SimulationError(2.5, "idas", "too much work"))], workers=2)
    try:
        with pytest.raises(SimulationError, match="too much work"):
            pool.evaluate(0, 0)
    finally:
        pool.close()
    pool = ReplayPool([Replay(0, KeyError("mu"))], workers=2)
    try:
        with pytest.raises(RuntimeError, match="a replay worker failed: KeyError: 'mu'"):
            pool.evaluate(0, 0)
    finally:
        pool.close()
