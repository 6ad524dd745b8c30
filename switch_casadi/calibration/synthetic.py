"""Synthetic recordings: a simulated throw sampled like a data logger, with measurement noise.

For checking a calibration or a diagnosis against known parameters. The throw is simulate()'s,
supervisor and all (its cut-off then shows in the supply voltage, as in a real recording), on
its output grid (``rate`` samples per second, plus the cut-off instant), with independent
Gaussian noise of the given standard deviation added to each signal (seeded: reproducible).
"""

from __future__ import annotations

import numpy as np

from ..errors import ParameterError
from ..recording import Recording
from ..simulate import simulate

REALISTIC_NOISE = {"current": 0.1, "toe_a": 1e-4}   # 0.1 A, 0.1 mm


def synthetic_recording(model, params=None, voltage: float = 120.0, t_step: float = 0.5, t_end: float = 5.0,
                        rate: float = 1000.0, noise: dict | None = None, seed: int = 0,
                        signals=("supply_voltage", "current", "toe_a"), rtol: float = 1e-8,
                        source: str | None = None) -> Recording:
    """A Recording of the throw with ``params`` (default the model's): ``signals`` at ``rate`` Hz with
    noise {signal: standard deviation} (default REALISTIC_NOISE; {} for none)."""
    noise = REALISTIC_NOISE if noise is None else noise
    for name in noise:
        if name not in signals:
            raise ParameterError(f"noise: {name!r} is not among the recorded signals {signals}")
    res = simulate(model, voltage=voltage, t_step=t_step, t_end=t_end, dt=1.0 / rate, params=params, rtol=rtol,
                   atol=rtol)
    rng = np.random.default_rng(seed)
    values = {}
    for name in signals:
        y = np.array(res[name], dtype=float)
        if noise.get(name):
            y = y + rng.normal(0.0, noise[name], len(y))
        values[name] = y
    units = {name: res.units[name] for name in signals}
    metadata = {"synthetic": True, "voltage": voltage, "t_step": t_step, "noise": dict(noise), "seed": seed,
                "events": res.events_dict()}
    return Recording(np.array(res.t), values, units, source or f"synthetic {voltage:g} V, seed {seed}", metadata)
