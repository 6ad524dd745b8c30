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

ENERGY_IN = ("supply", "conversion_mismatch", "external_work")   # energy put in (J); every other term is lost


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
    """Signals on the output grid: ``res.t``, ``res["toe_a"]``, ``res.summary()``, ``res.to_csv()``.

    events: the throw's ThrowEvents (the last throw's, for a sequence); throws: every throw's.
    quadratures: (n_t, n_terms) energy terms integrated from the start (J, by model.powers), or
    None where the run did not integrate them.
    """

    def __init__(self, t, signals, units, X, Z, U, events, metadata, deflection, quadratures=None,
                 energy_terms=None):
        self.t = t
        self.signals, self.units = signals, units
        self.X, self.Z, self.U = X, Z, U
        self.throws = list(events) if isinstance(events, list | tuple) else [events]
        self.events = self.throws[-1]
        self.metadata = metadata
        self.quadratures = quadratures
        self._deflection = deflection   # a dict, or a function of X that makes it on first use
        self._energy_terms = energy_terms   # (power names, stored names, stored energy of a state x)

    @property
    def deflection(self) -> dict:
        """{"A": (n_t, N+1), "B": ...}: node deflections, heel first, metres (computed when first asked)."""
        if callable(self._deflection):
            self._deflection = self._deflection(self.X)
        return self._deflection

    @classmethod
    def from_run(cls, model, t, X, Z, U, T0, p, params, events, integ, wall, profile, quadratures=None):
        """A result from a run's arrays; events: a ThrowEvents, or a list of them (one per throw);
        quadratures: the energy terms on the grid (Integrator.run's Q), if the run has them."""
        signals = Signals(model, t, X, Z, U, T0, p)
        units = {**model.outputs.units, **model.states.units}
        evaluate = sample_evaluator(model, "deflection_function", (True,))

        def deflection(X):
            return {b: d.T for b, d in zip(("A", "B"), evaluate(X), strict=True)}

        def stored(x):
            return np.asarray(model.stored_energy_function(x, p)).ravel()
        metadata = {"solver": integ.solver, "rtol": integ.rtol, "atol": integ.atol,
                    "solver_stats": dict(integ.stats), "wall_time_s": wall, "n_elements": model.n_elements,
                    "voltage_profile": profile, "parameters": params.as_dict(),
                    "states": len(model.states), "algebraics": len(model.algebraics)}
        usable = quadratures is not None and np.all(np.isfinite(quadratures[-1]))
        return cls(t, signals, units, X, Z, U, events, metadata, deflection, quadratures if usable else None,
                   (model.powers.names, model.stored.names, stored))

    def __getitem__(self, name: str) -> np.ndarray:
        try:
            return self.signals[name]
        except KeyError:
            raise KeyError(f"no signal {name!r}; outputs: {', '.join(list(self.signals)[:16])}, ...") from None

    def signal_at(self, name: str, time: float) -> float:
        return float(np.interp(time, self.t, self[name]))

    def final_state(self) -> np.ndarray:
        """The state at the last sample (a copy): where a next throw starts (simulate(start=...))."""
        return self.X[-1].copy()

    def _window(self, events=None) -> slice:
        """The samples of one throw (its window [started_at, ended_at]), or of the whole run."""
        if events is None or events.ended_at is None:
            return slice(0, len(self.t))
        first = int(np.searchsorted(self.t, events.started_at - 1e-12))
        return slice(first, int(np.searchsorted(self.t, events.ended_at + 1e-12)))

    def energy_balance(self, events=None) -> dict:
        """Where the energy went, J (JSON-ready), over the run or one throw's window (its ThrowEvents).

        Energy in: the supply, the motor's conversion mismatch (K_t - K_e) i omega_m (mechanical
        power its back EMF does not draw from the circuit; 0 for a power-consistent motor) and
        the work of external loads. Lost: every dissipation term (copper, viscous drive losses,
        dampers, the lock, chair friction, Rayleigh damping, contact and obstruction damping), each
        integrated as a quadrature with the states (see drivetrain.drive_equations and
        model.SwitchModel for their derivation from eqs 1-9 and 24-28). Stored: magnetic, kinetic
        and elastic energy (contact springs included) at the start and end of the window.
        residual = energy in - lost - (stored at the end - stored at the start): zero for the
        exact solution, so it measures the integration error; relative_residual is it over the
        supply energy.
        """
        if self.quadratures is None:
            raise ValueError("this result carries no energy terms (run it with an Integrator(energy=True), "
                             "simulate()'s default)")
        powers, stored_names, stored = self._energy_terms
        window = self._window(events)
        first, last = window.start, window.stop - 1
        terms = dict(zip(powers, self.quadratures[last] - self.quadratures[first], strict=True))
        start = dict(zip(stored_names, stored(self.X[first]), strict=True))
        end = dict(zip(stored_names, stored(self.X[last]), strict=True))
        put_in = sum(terms[name] for name in ENERGY_IN)
        lost = {name: float(value) for name, value in terms.items() if name not in ENERGY_IN}
        residual = put_in - sum(lost.values()) - sum(end[k] - start[k] for k in stored_names)
        supply = float(terms["supply"])
        return {**{f"{name}_J": float(terms[name]) for name in ENERGY_IN},
                "dissipated_J": lost, "stored_start_J": {k: float(v) for k, v in start.items()},
                "stored_end_J": {k: float(v) for k, v in end.items()},
                "residual_J": float(residual), "relative_residual": float(residual / supply) if supply else None}

    def summary(self) -> dict:
        """The throw's key figures (JSON-ready): events, peaks, energy and its balance, final positions
        (toe positions and penetrations in mm). A sequence of throws gives each throw's under "throws",
        with the whole run's energy balance and final positions."""
        run = {"final_toe_a_mm": 1e3 * float(self["toe_a"][-1]), "final_toe_b_mm": 1e3 * float(self["toe_b"][-1]),
               "simulated_s": float(self.t[-1] - self.t[0]), "wall_time_s": self.metadata["wall_time_s"],
               "realtime_factor": float((self.t[-1] - self.t[0]) / self.metadata["wall_time_s"]),
               "solver": self.metadata["solver"],
               "energy_balance": None if self.quadratures is None else self.energy_balance()}
        if len(self.throws) == 1:
            return {**self._throw_summary(self.throws[0]), **run}
        return {"throws": [self._throw_summary(ev) for ev in self.throws], **run}

    def _throw_summary(self, ev) -> dict:
        window = self._window(ev if len(self.throws) > 1 else None)
        contact = np.maximum.reduce([self[n][window] for n in ("contact_force_a", "contact_force_b",
                                                                "obstruction_force")])
        penetration = max(np.max(self["penetration_a"][window]), np.max(self["penetration_b"][window]))
        energy = (float(self.quadratures[window.stop - 1, 0] - self.quadratures[window.start, 0])
                  if self.quadratures is not None else float(np.trapezoid(self["power"][window], self.t[window])))
        out = {
            "direction": ev.direction, "closed": ev.closed_at is not None,
            "closed_at_s": ev.closed_at, "detected_at_s": ev.detected_at,
            "motor_off_at_s": ev.motor_off_at, "off_reason": ev.off_reason,
            "throw_time_s": None if ev.closed_at is None else ev.closed_at - ev.switched_on_at,
            "landing_speed_m_s": ev.landing_speed_m_s,
            "obstruction_contact_at_s": ev.obstruction_contact_at,
            "obstruction_released_at_s": ev.obstruction_released_at,
            "peak_current_A": float(np.max(np.abs(self["current"][window]))),
            "energy_J": energy,
            "peak_contact_force_N": float(np.max(contact)),
            "peak_penetration_mm": 1e3 * max(0.0, float(penetration)),   # a gap (negative) is no penetration
        }
        if len(self.throws) > 1:
            out.update(started_at_s=ev.started_at, ended_at_s=ev.ended_at,
                       end_toe_a_mm=1e3 * float(self["toe_a"][window][-1]),
                       end_toe_b_mm=1e3 * float(self["toe_b"][window][-1]),
                       energy_balance=None if self.quadratures is None else self.energy_balance(ev))
        return out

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
    from .supervisor import first_crossing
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
