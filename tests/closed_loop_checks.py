"""What every closed-loop test asks of a controller, and a controller that does nothing to show
that each check fails without control (a 0 V controller must fail every controller test)."""

import numpy as np
import pytest

from switch_casadi.model import as_direction

OPEN_LOOP_CONTACT_N = 5752   # harness, open loop, nominal, 20 elements (README table): the baseline


class ZeroVolts:
    """A controller that never drives the motor."""

    name = "zero"

    def __init__(self):
        self.solve_times: list[float] = []

    def reset(self, context):
        pass

    def step(self, measurement):
        return 0.0


def assert_soft_closure(res, landing_max=0.010, contact_max=OPEN_LOOP_CONTACT_N / 5):
    """Closed on the rail and cut off at the end of stroke, softly."""
    row = res.row()
    assert row["success"], row
    assert res.sim.events.closed_at is not None and row["off_reason"] == "end of stroke", row
    assert row["landing_speed_m_s"] <= landing_max, row
    assert row["peak_contact_force_N"] < contact_max, row


def assert_stopped_at_obstruction(res):
    """The closing toe went to the obstruction in its gap, pressed on it without closing, and the
    stall watchdog stopped the motor after the toe got there."""
    ev, d = res.sim.events, as_direction(res.direction)
    obstruction_gap = res.sim.metadata["parameters"][d.obstruction]
    assert obstruction_gap > 0
    gap = res.sim[d.gap]
    assert np.min(gap) <= obstruction_gap, np.min(gap)               # reached the obstruction's face
    assert np.max(res.sim["obstruction_force"]) > 100.0              # and pushed on it
    assert ev.closed_at is None and ev.off_reason == "toe blocked", ev
    arrived = res.sim.t[np.argmax(gap <= obstruction_gap)]
    assert ev.obstruction_contact_at == pytest.approx(arrived, abs=2e-3)   # within a sample before it
    assert ev.motor_off_at > arrived, (ev.motor_off_at, arrived)
    assert res.success()
