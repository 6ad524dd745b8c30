"""The result of a simulated throw: named signals with units, events, metadata, summary, CSV, plot."""

from __future__ import annotations

import io
from collections.abc import Mapping
from dataclasses import asdict

import numpy as np

from .errors import ParameterError
from .integrate import sample_evaluator
from .io import output_file, write_text_atomic
from .recording import metadata_line
from .supervisor import ThrowEvents


class Signals(Mapping):
    """Signal name -> samples over the run. Outputs that are states as they are (toe positions,
    current, ...) and the states themselves are columns of X; the other outputs are evaluated
    together when one of them is first read, so a throw costs nothing for what is never used."""

    def __init__(self, model, t, X, Z, U, T0, p):
        self._columns = {**{name: i for i, name in enumerate(model.states)}, **model.output_states}
        self._names = list(model.outputs) + [n for n in model.states if n not in model.outputs]
        self._derived = [n for n in model.outputs if n not in model.output_states]
        self._model, self._args = model, (t - T0, X, Z, U, p)
        self._values: dict[str, np.ndarray] = {}

    def __getitem__(self, name: str) -> np.ndarray:
        if name in self._columns:
            return self._args[1][:, self._columns[name]]
        if name in self._derived and not self._values:
            rows = tuple(self._model.outputs.index(n) for n in self._derived)
            evaluate = sample_evaluator(self._model, "output_function", (True, True, True, True, False), rows)
            self._values = dict(zip(self._derived, evaluate(*self._args)[0], strict=True))
        return self._values[name]

    def __iter__(self):
        return iter(self._names)

    def __len__(self):
        return len(self._names)


class SimulationResult:
    """Signals on the output grid: ``res.t``, ``res["toe_a"]``, ``res.summary()``, ``res.to_csv()``."""

    def __init__(self, t, signals, units, X, Z, U, events, metadata, deflection):
        self.t = t
        self.signals, self.units = signals, units
        self.X, self.Z, self.U = X, Z, U
        self.events = events
        self.metadata = metadata
        self._deflection = deflection   # a dict, or a function of X that makes it on first use

    @property
    def deflection(self) -> dict:
        """{"A": (n_t, N+1), "B": ...}: node deflections, heel first, metres (computed when first asked)."""
        if callable(self._deflection):
            self._deflection = self._deflection(self.X)
        return self._deflection

    @classmethod
    def from_run(cls, model, t, X, Z, U, T0, p, params, events, integ, wall, profile):
        signals = Signals(model, t, X, Z, U, T0, p)
        units = {**model.outputs.units, **model.states.units}
        evaluate = sample_evaluator(model, "deflection_function", (True,))

        def deflection(X):
            return {b: d.T for b, d in zip(("A", "B"), evaluate(X), strict=True)}
        metadata = {"solver": integ.solver, "rtol": integ.rtol, "atol": integ.atol,
                    "solver_stats": dict(integ.stats), "wall_time_s": wall, "n_elements": model.n_elements,
                    "voltage_profile": profile, "parameters": params.as_dict(),
                    "states": len(model.states), "algebraics": len(model.algebraics)}
        return cls(t, signals, units, X, Z, U, events, metadata, deflection)

    def __getitem__(self, name: str) -> np.ndarray:
        try:
            return self.signals[name]
        except KeyError:
            raise KeyError(f"no signal {name!r}; outputs: {', '.join(list(self.signals)[:16])}, ...") from None

    def signal_at(self, name: str, time: float) -> float:
        return float(np.interp(time, self.t, self[name]))

    def summary(self) -> dict:
        """The throw's key figures (JSON-ready): events, peaks, energy, final positions."""
        ev = self.events
        throw = None if ev.closed_at is None else ev.closed_at - ev.switched_on_at
        landing = None if ev.closed_at is None else self.signal_at("toe_a_velocity", ev.closed_at)
        contact = np.maximum.reduce([self["contact_force_a"], self["contact_force_b"], self["obstruction_force"]])
        return {
            "closed": ev.closed_at is not None,
            "closed_at_s": ev.closed_at, "detected_at_s": ev.detected_at,
            "motor_off_at_s": ev.motor_off_at, "off_reason": ev.off_reason,
            "throw_time_s": throw,
            "peak_current_A": float(np.max(np.abs(self["current"]))),
            "energy_J": float(np.trapezoid(self["power"], self.t)),
            "peak_contact_force_N": float(np.max(contact)),
            "peak_penetration_m": float(max(np.max(self["penetration_a"]), np.max(self["penetration_b"]))),
            "landing_speed_m_s": landing,
            "final_toe_a_m": float(self["toe_a"][-1]), "final_toe_b_m": float(self["toe_b"][-1]),
            "simulated_s": float(self.t[-1] - self.t[0]),
            "wall_time_s": self.metadata["wall_time_s"],
            "realtime_factor": float((self.t[-1] - self.t[0]) / self.metadata["wall_time_s"]),
            "solver": self.metadata["solver"],
        }

    def events_dict(self) -> dict:
        return asdict(self.events)

    def to_csv(self, path, signals: list[str] | None = None, *, metadata: bool = False) -> None:
        """CSV with a header naming each signal with its unit, e.g. ``toe_a [m]``; written atomically.

        metadata: start the file with a ``# switch-casadi: {...}`` line holding the events and the run's
        settings, so that ``from_csv`` gives back the events exactly (readers must then skip '#' lines,
        e.g. pandas' ``comment="#"``); without it the first line is the header, as any tool expects.
        """
        target = output_file(path, what="CSV file")
        names = signals or [n for n in self.signals if "." not in n or n.startswith("act")]
        data = np.column_stack([self.t] + [self[n] for n in names])
        header = ",".join(["t [s]"] + [f"{n} [{self.units.get(n, '-')}]" for n in names])
        buf = io.StringIO()
        if metadata:
            meta = {k: v for k, v in self.metadata.items() if k not in ("columns", "rows", "nan_counts", "converted")}
            buf.write(metadata_line({"events": asdict(self.events), **meta}) + "\n")
        np.savetxt(buf, data, delimiter=",", header=header, comments="", fmt="%.10g")
        write_text_atomic(target, buf.getvalue(), make_parents=False)

    @classmethod
    def from_csv(cls, path) -> SimulationResult:
        """A result read back from a CSV that ``to_csv`` wrote (or any recording with ``name [unit]`` columns).

        Events come from the metadata line (``to_csv(..., metadata=True)``); without it, switch-on and
        the cut-off are read from ``supply_voltage`` (its first and last non-zero sample) and closure and
        detection from ``gap_a`` as the supervisor finds them; the cut-off's reason is then unknown (None).
        The states and node deflections are not in a CSV: ``X``, ``Z``, ``U`` are None.
        """
        from .recording import read_recording
        rec = read_recording(path)
        meta = dict(rec.metadata)
        events = meta.pop("events", None)
        events = ThrowEvents(**events) if isinstance(events, dict) else _events_from_signals(rec, meta)
        meta.setdefault("wall_time_s", float("nan"))
        meta.setdefault("solver", "recording")
        meta["source"] = rec.source

        def no_deflection(_):
            raise ParameterError(f"{rec.source} holds no node deflections (a CSV has the signals only)")
        return cls(rec.t, dict(rec.signals), dict(rec.units), None, None, None, events, meta, no_deflection)

    def plot(self, path=None):
        """Toe displacement, supply voltage and motor current against time (the paper's Fig 7); saved
        if path given (the format follows the extension)."""
        from .plotting import save_figure, throw_figure
        fig = throw_figure(self)
        if path is not None:
            save_figure(fig, path)
        return fig


def _events_from_signals(rec, meta) -> ThrowEvents:
    """Switch-on, detection and closure from the signals of a recording without an events line."""
    from .parameters import SwitchParameters
    from .supervisor import _first_crossing as first_crossing
    p = meta.get("parameters") or {}
    detection_gap = p.get("detection_gap", SwitchParameters.detection_gap)
    events = ThrowEvents(switched_on_at=float("nan"))
    if "supply_voltage" in rec:
        supplied = np.flatnonzero(np.nan_to_num(rec["supply_voltage"]) != 0)
        if len(supplied):
            # the step's first sample is at the switch-on instant; the last supplied one at the cut-off
            events.switched_on_at = float(rec.t[max(supplied[0] - 1, 0)])
            if supplied[-1] < len(rec.t) - 1:
                events.motor_off_at = float(rec.t[supplied[-1]])
    if "gap_a" in rec:
        gap = np.nan_to_num(rec["gap_a"], nan=np.inf)
        events.closed_at = first_crossing(rec.t, -gap)
        events.detected_at = first_crossing(rec.t, detection_gap - gap)
    return events
