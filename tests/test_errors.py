"""The package's exceptions survive a process boundary: a worker's failure reaches the parent whole."""

import pickle
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

import pytest

from switch_casadi.errors import SimulationError
from switch_casadi.locks import LockHeldError


def _fail(t: float) -> None:
    raise SimulationError(t, "idas", "IDA_CONV_FAIL: the corrector did not converge")


def test_a_simulation_error_raised_in_a_worker_process_keeps_its_fields():
    with ProcessPoolExecutor(1) as pool, pytest.raises(SimulationError) as err:
        pool.submit(_fail, 2.5).result()
    assert (err.value.t_reached, err.value.solver) == (2.5, "idas")
    assert err.value.solver_message == "IDA_CONV_FAIL: the corrector did not converge"
    assert str(err.value) == "idas failed after t = 2.5 s: IDA_CONV_FAIL: the corrector did not converge"


def test_a_held_lock_pickles_with_its_holder():
    held = pickle.loads(pickle.dumps(LockHeldError(Path("/tmp/x.lock"), {"pid": 7, "host": "h", "started": "s"})))
    assert held.path == Path("/tmp/x.lock") and held.holder["pid"] == 7 and "pid 7 on host h" in str(held)
