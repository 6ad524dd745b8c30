"""The result of a simulated throw: named signals with units, events, metadata, summary, CSV, plot."""

from __future__ import annotations

import io
import os
import re
from collections.abc import Callable, Mapping
from dataclasses import asdict
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from .errors import ParameterError, SimulationError
from .integrate import sample_evaluator
from .io import output_file, write_text_atomic
from .recording import metadata_line
from .supervisor import ThrowEvents

if TYPE_CHECKING:
    import pandas as pd
    from matplotlib.figure import Figure

_NODE = re.compile(r"([AB])\.w(\d+)")   # a node's lateral deflection, the state A.w10
ENERGY_IN = ("supply", "conversion_mismatch", "external_work")   # energy put in (J); every other term is lost
ENERGY_TOLERANCE = 1e-3   # largest |energy residual| of a trusted run, as a fraction of the energy at hand
ENERGY_FLOOR_J = 1e-6     # energies below this are round-off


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

    def __init__(self, t: np.ndarray, signals: Mapping[str, np.ndarray], units: dict[str, str],
                 X: np.ndarray | None, Z: np.ndarray | None, U: np.ndarray | None,
                 events: ThrowEvents | list[ThrowEvents], metadata: dict, deflection: dict | Callable,
                 quadratures: np.ndarray | None = None, energy_terms: tuple | None = None) -> None:
        self.t = t
        self.signals, self.units = signals, units
        self.X, self.Z, self.U = X, Z, U
        self.throws = list(events) if isinstance(events, list | tuple) else [events]
        self.events = self.throws[-1]
        self.metadata = metadata
        self.quadratures = quadratures
        self._deflection = deflection   # a dict, or a function of X that makes it on first use
        self._energy_terms = energy_terms   # (power names, stored names, stored energy of a state x)

    def __repr__(self) -> str:
        ev = self.events
        closed = f"closed at {ev.closed_at:.4g} s" if ev.closed_at is not None else "not closed"
        throws = f"{len(self.throws)} throws" if len(self.throws) > 1 else f"{ev.direction} throw"
        return (f"<SimulationResult: {throws}, {self.metadata.get('voltage_profile', '?')}, "
                f"{self.metadata.get('n_elements', '?')} elements/blade, t = {self.t[0]:g}..{self.t[-1]:g} s "
                f"({len(self.t)} samples), {closed}, {len(self.signals)} signals>")

    def to_pandas(self, signals: list[str] | None = None) -> pd.DataFrame:
        """The signals as a pandas DataFrame indexed by time (column ``t [s]``'s values), one column per
        signal named as in the CSV (``toe_a [m]``); pandas is optional (the [studies] extra has it)."""
        try:
            import pandas as pd
        except ModuleNotFoundError:
            raise ModuleNotFoundError("SimulationResult.to_pandas needs pandas: pip install pandas") from None
        names = signals or self._csv_signals()
        frame = pd.DataFrame({f"{n} [{self.units.get(n, '-')}]": self[n] for n in names},
                             index=pd.Index(self.t, name="t [s]"))
        frame.attrs = {"events": asdict(self.events), "units": {n: self.units.get(n, "-") for n in names}}
        return frame

    def _csv_signals(self) -> list[str]:
        """The signals a CSV holds by default: the outputs and the drives' states, not every node's."""
        return [n for n in self.signals if "." not in n or n.startswith("act")]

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
                    "states": len(model.states), "algebraics": len(model.algebraics),
                    "bars": [bar.node for bar in model.mesh.bars],
                    "actuators": [[a.blade, a.node] for a in model.actuators]}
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

    def energy_balance(self, events: ThrowEvents | None = None) -> dict:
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

    def check_energy(self, tolerance: float = ENERGY_TOLERANCE, check_residual: bool = True) -> None:
        """Raise SimulationError if the run's energy balance shows it is not a solution of the model.

        The residual may be at most ``tolerance`` (or 10 rtol, for a run at looser tolerances) of
        the energy at hand: the supply energy plus what the switch stored at the start. The supply
        energy may not be negative: a drive that returns energy to its supply over a throw is
        being pushed by a start state no switch is in (a blade inside an obstacle). Parameters
        each valid alone can together make such a start, or a system too stiff for the
        tolerances (e.g. every parameter at its upper limit); the signals are then garbage.
        Nothing to check where the run carries no energy terms; check_residual=False checks the supply
        only (energy terms integrated outside the error test: their residual measures them, not
        the states).
        """
        if self.quadratures is None:
            return
        b = self.energy_balance()
        supply, stored, residual = b["supply_J"], sum(b["stored_start_J"].values()), b["residual_J"]
        limit = max(tolerance, 10 * self.metadata["rtol"])
        at_hand = abs(supply) + stored
        if supply < -ENERGY_FLOOR_J:
            problem = f"the supply energy is negative ({supply:.4g} J; residual {residual:.4g} J)"
        elif check_residual and abs(residual) > limit * at_hand + ENERGY_FLOOR_J:
            problem = (f"the energy balance residual is {residual:.4g} J, {abs(residual) / at_hand:.3g} of the energy "
                       f"at hand (supply {supply:.4g} J + stored at the start {stored:.4g} J; allowed {limit:g})")
        else:
            return
        raise SimulationError(float(self.t[-1]), self.metadata["solver"],
                              f"{problem}: the run does not solve the model. The parameters, each valid alone, "
                              "may together make a start state or a system these tolerances do not integrate: "
                              "check the parameter set (or tighten rtol/atol)")

    def summary(self) -> dict:
        """The throw's key figures (JSON-ready): events, peaks, energy and its balance, final positions
        (SI units, each key ending in its unit). A sequence of throws gives each throw's under "throws",
        with the whole run's energy balance and final positions."""
        run = {"final_toe_a_m": float(self["toe_a"][-1]), "final_toe_b_m": float(self["toe_b"][-1]),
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
            "peak_penetration_m": max(0.0, float(penetration)),   # a gap (negative) is no penetration
        }
        if len(self.throws) > 1:
            out.update(started_at_s=ev.started_at, ended_at_s=ev.ended_at,
                       end_toe_a_m=float(self["toe_a"][window][-1]),
                       end_toe_b_m=float(self["toe_b"][window][-1]),
                       energy_balance=None if self.quadratures is None else self.energy_balance(ev))
        return out

    def events_dict(self) -> dict:
        return asdict(self.events)

    def node_signals(self) -> list[str]:
        """The blades' node deflections as signal names (A.w1 ... B.wN, heel to toe), for the CSV."""
        return [n for n in self.signals if _NODE.fullmatch(n)]

    def to_csv(self, path: str | os.PathLike, signals: list[str] | None = None, *, metadata: bool = False,
               nodes: bool = False) -> None:
        """CSV with a header naming each signal with its unit, e.g. ``toe_a [m]``; written atomically.

        nodes: add every node's deflection (A.w1 ... B.wN), which ``from_csv`` reads back as
        ``deflection`` (what ``animate`` draws).
        metadata: start the file with a ``# switch-casadi: {...}`` line holding the events and the run's
        settings, so that ``from_csv`` gives back the events exactly (readers must then skip '#' lines,
        e.g. pandas' ``comment="#"``); without it the first line is the header, as any tool expects.
        """
        target = output_file(path, what="CSV file")
        names = (signals or self._csv_signals()) + (self.node_signals() if nodes else [])
        data = np.column_stack([self.t] + [self[n] for n in names])
        header = ",".join(["t [s]"] + [f"{n} [{self.units.get(n, '-')}]" for n in names])
        buf = io.StringIO()
        if metadata:
            meta = {k: v for k, v in self.metadata.items() if k not in ("columns", "rows", "nan_counts", "converted")}
            buf.write(metadata_line({"events": asdict(self.events), **meta}) + "\n")
        np.savetxt(buf, data, delimiter=",", header=header, comments="", fmt="%.10g")
        write_text_atomic(target, buf.getvalue(), make_parents=False)

    @classmethod
    def from_csv(cls, path: str | os.PathLike) -> SimulationResult:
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

        return cls(rec.t, dict(rec.signals), dict(rec.units), None, None, None, events, meta,
                   _deflection_from_columns(rec))

    def animate(self, path: str | os.PathLike, **options) -> Path:
        """Write the throw as an animated GIF (or MP4 where ffmpeg exists): both blades' deflected
        shapes heel to toe, the stock rails, stretcher bars and drive, with time and current
        (options: switch_casadi.animation.animate's). Returns the path written."""
        from .animation import animate
        return animate(self, path, **options)

    def plot(self, path: str | os.PathLike | None = None) -> Figure:
        """Toe displacement, supply voltage and motor current against time (the paper's Fig 7); saved
        if path given (the format follows the extension)."""
        from .plotting import save_figure, throw_figure
        fig = throw_figure(self)
        if path is not None:
            save_figure(fig, path)
        return fig


def _deflection_from_columns(rec):
    """The node deflections held by a recording's A.w1 ... B.wN columns (``to_csv(nodes=True)``), or a
    function that says they are missing when asked for."""
    nodes = {b: sorted(int(m.group(2)) for n in rec.names if (m := _NODE.fullmatch(n)) and m.group(1) == b)
             for b in ("A", "B")}
    n = len(nodes["A"])
    if n and all(nodes[b] == list(range(1, n + 1)) for b in ("A", "B")):
        return {b: np.column_stack([np.zeros(len(rec.t))] + [rec[f"{b}.w{k}"] for k in range(1, n + 1)])
                for b in ("A", "B")}

    def missing(_):
        raise ParameterError(f"{rec.source} holds no node deflections: write it with "
                             "'simulate --out FILE.csv --nodes' (SimulationResult.to_csv(..., nodes=True))")
    return missing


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
