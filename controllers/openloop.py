"""The paper's baseline throw through the closed-loop harness.

Full supply voltage from switch-on until the supervisor cuts the motor off (0.05 s after the
closing toe reaches its stock rail, Li et al. 2023 section "Simulation results": "once the blade
closes the gap ... the current will rise and the motor will be switched off").
"""

from __future__ import annotations


class OpenLoop:
    """Full supply voltage (the actuator saturates it to the scenario's supply)."""

    name = "open-loop"

    def __init__(self):
        self.solve_times: list[float] = []
        self.v_max = 120.0

    def reset(self, context) -> None:
        self.v_max = context.v_max

    def step(self, measurement) -> float:
        return self.v_max
