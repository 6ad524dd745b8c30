"""Optimal supply-voltage profiles for a throw, replayed on the full model.

Optimal control on the reduced model (reduced.py, validated against the full one), direct
multiple shooting with RK4 (casadi Opti, IPOPT). The voltage is piecewise linear between N+1
knots, exactly what a switch_casadi VoltageProfile replays. From rest at switch-on:

    states   x = (nut, omega, current),  x(0) = 0,  V(0) = 0,  omega >= 0 (the screw does not back-drive)
    bounds   |V| <= V_max,  |i| <= i_max,  toe <= stroke before T
    landing  toe(T) = stroke,  0 <= r omega(T) <= v_land
    objective  "energy":  int V i dt  (T given)     "peak_current": max |i|  (T given)
               "time":    T

IPOPT has max_iter and max_cpu_time, so a request physics cannot meet (a throw faster than the
no-load speed allows) ends promptly with an unsuccessful status, never a hang.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import casadi as ca
import numpy as np

from switch_casadi.errors import ParameterError
from switch_casadi.supervisor import VoltageProfile

from .reduced import ReducedModel

OBJECTIVES = ("energy", "peak_current", "time")


@dataclass(frozen=True)
class ProfileRequest:
    """What to optimise. throw_time (s) is required for energy and peak_current, ignored for time."""

    objective: str = "energy"
    throw_time: float | None = 3.4
    v_max: float = 120.0
    i_max: float = 20.0
    v_land: float = 5e-3
    intervals: int = 60
    substeps: int = 5
    max_iter: int = 300
    max_cpu_time: float = 30.0

    def __post_init__(self):
        if self.objective not in OBJECTIVES:
            raise ParameterError(f"objective = {self.objective!r}; allowed: {', '.join(OBJECTIVES)}")
        if self.objective != "time" and not (isinstance(self.throw_time, int | float) and self.throw_time > 0):
            raise ParameterError(f"throw_time = {self.throw_time!r} s must be a positive number for "
                                 f"objective {self.objective!r}")
        for name in ("v_max", "i_max", "v_land", "max_cpu_time"):
            if not getattr(self, name) > 0:
                raise ParameterError(f"{name} = {getattr(self, name)!r} must be > 0")
        if not (isinstance(self.intervals, int) and 4 <= self.intervals <= 1000):
            raise ParameterError(f"intervals = {self.intervals!r} must be a whole number in 4..1000")


@dataclass
class OptimalProfile:
    """An optimised profile: knot times (s from switch-on) and voltages, the solver's verdict,
    and what the reduced model predicts for it."""

    request: ProfileRequest
    success: bool
    status: str
    message: str
    throw_time: float
    t: np.ndarray
    V: np.ndarray
    predicted: dict = field(default_factory=dict)
    solve_s: float = 0.0

    def voltage_profile(self, t_start: float = 1.0) -> VoltageProfile:
        """The profile from t_start, the last voltage held on (it keeps the toe creeping onto the rail
        if the full model arrives a little later than the reduced one; the supervisor then cuts off)."""
        times = np.r_[0.0, t_start, t_start + self.t]
        return VoltageProfile(times, np.r_[0.0, 0.0, self.V], f"optimal ({self.request.objective})")


def _rk4_linear_input(f, x, v0, v1, d, h, substeps):
    """RK4 over h with the voltage linear from v0 to v1 (the VoltageProfile's interpolation)."""
    hs = h / substeps
    for j in range(substeps):
        va, vb = v0 + (v1 - v0) * j / substeps, v0 + (v1 - v0) * (j + 1) / substeps
        vm = (va + vb) / 2
        k1 = f(x, ca.vertcat(va, d))
        k2 = f(x + hs / 2 * k1, ca.vertcat(vm, d))
        k3 = f(x + hs / 2 * k2, ca.vertcat(vm, d))
        k4 = f(x + hs * k3, ca.vertcat(vb, d))
        x = x + hs / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
    return x


def optimise(request: ProfileRequest, reduced: ReducedModel | None = None) -> OptimalProfile:
    """Solve the request on the reduced model; an unsuccessful solve is returned with its status."""
    reduced = reduced or ReducedModel()
    c, N, rq = reduced.c, request.intervals, request
    opti = ca.Opti()
    X, V = opti.variable(3, N + 1), opti.variable(N + 1)
    T = opti.variable() if rq.objective == "time" else rq.throw_time
    h = T / N
    toe = [reduced.toe(X[:, k], 1.0) for k in range(N + 1)]
    opti.subject_to(X[:, 0] == 0)
    opti.subject_to(V[0] == 0)   # a ramp from 0 V: a step's inrush would peak between the knots
    for k in range(N):
        opti.subject_to(X[:, k + 1] == _rk4_linear_input(reduced.f, X[:, k], V[k], V[k + 1], 0.0, h, rq.substeps))
    opti.subject_to(opti.bounded(-rq.v_max, V, rq.v_max))
    opti.subject_to(opti.bounded(-rq.i_max, X[2, :], rq.i_max))
    opti.subject_to(X[1, :] >= 0)
    opti.subject_to(ca.vertcat(*toe[1:N]) <= c.stroke)
    opti.subject_to(toe[N] == c.stroke)
    opti.subject_to(c.r * X[1, N] <= rq.v_land)

    power = V * X[2, :].T
    energy = h * (ca.sum1(power) - (power[0] + power[N]) / 2)
    if rq.objective == "energy":
        opti.minimize(energy / 100)
    elif rq.objective == "peak_current":
        peak = opti.variable()
        opti.subject_to(opti.bounded(-peak, X[2, :], peak))
        opti.minimize(peak)
        opti.set_initial(peak, rq.i_max)
    else:
        opti.subject_to(opti.bounded(0.1, T, 60.0))
        opti.minimize(T)
    _initial_guess(opti, X, V, T, reduced, rq)
    opti.solver("ipopt", {"print_time": False}, {"print_level": 0, "sb": "yes", "max_iter": rq.max_iter,
                                                 "max_cpu_time": rq.max_cpu_time, "tol": 1e-8})
    t0 = time.perf_counter()
    try:
        sol, ok = opti.solve(), True
    except RuntimeError:
        sol, ok = opti.debug, False
    wall = time.perf_counter() - t0
    status = opti.stats()["return_status"]
    T_val = float(sol.value(T)) if rq.objective == "time" else float(T)
    Xv, Vv = np.atleast_2d(sol.value(X)), np.asarray(sol.value(V)).ravel()
    predicted = {"peak_current_A": float(np.max(np.abs(Xv[2]))), "energy_J": float(sol.value(energy)),
                 "landing_speed_m_s": float(c.r * Xv[1, -1]), "throw_time_s": T_val}
    return OptimalProfile(rq, ok, status, _message(ok, status, rq, c), T_val, np.linspace(0.0, T_val, N + 1),
                          Vv, predicted, wall)


def _initial_guess(opti, X, V, T, reduced, rq):
    """A constant-speed throw over the requested (or a 3.5 s) time."""
    c, N = reduced.c, rq.intervals
    T_guess = rq.throw_time if rq.objective != "time" else 3.5
    speed = c.stroke / T_guess / c.r
    opti.set_initial(X[0, :], np.linspace(0.0, c.stroke, N + 1))
    opti.set_initial(X[1, :], speed)
    opti.set_initial(V, c.K_e * speed)
    if rq.objective == "time":
        opti.set_initial(T, T_guess)


def _message(ok: bool, status: str, rq: ProfileRequest, c) -> str:
    if ok:
        return f"IPOPT: {status}"
    fastest = c.stroke / c.no_load_speed(rq.v_max)
    return (f"no profile found (IPOPT: {status}); a throw of {c.stroke * 1e3:.0f} mm cannot take less than "
            f"stroke / no-load speed = {fastest:.2f} s at {rq.v_max:g} V"
            + (f" (requested {rq.throw_time:g} s)" if rq.objective != "time" else ""))


def replay(model, profile: OptimalProfile, t_start: float = 1.0, params=None, integrator=None) -> dict:
    """Run the profile open-loop on the full model (supervised) and check the request's bounds there."""
    from switch_casadi.simulate import simulate
    rq = profile.request
    res = simulate(model, profile.voltage_profile(t_start), t_step=t_start,
                   t_end=t_start + profile.throw_time + 1.5, params=params, integrator=integrator)
    s = res.summary()
    landing = s["landing_speed_m_s"]
    checks = {"closed": s["closed"],
              "voltage_within": bool(np.max(np.abs(res["supply_voltage"])) <= rq.v_max * (1 + 1e-6)),
              "current_within": s["peak_current_A"] <= rq.i_max * 1.05,
              "landing_within": landing is not None and landing <= rq.v_land * 1.5}
    return {"summary": s, "checks": checks, "result": res,
            "closure_delay_s": None if s["closed_at_s"] is None else s["closed_at_s"] - (t_start + profile.throw_time)}


class ProfilePlayer:
    """An optimal profile as a 'controller' for the harness: open loop, the profile's voltage at each sample.

    The profile is optimised on the nominal design model at reset (unless one is given).
    """

    name = "optimal"

    def __init__(self, request: ProfileRequest | None = None, profile: OptimalProfile | None = None):
        self.request = request or ProfileRequest("energy")
        self.profile = profile
        self.solve_times: list[float] = []

    def reset(self, context) -> None:
        if self.profile is None:
            self.profile = optimise(self.request, ReducedModel(context.model.params, context.model.n_elements))
            if not self.profile.success:
                raise ParameterError(self.profile.message)
        self.voltage = self.profile.voltage_profile(context.t_start)

    def step(self, m) -> float:
        return self.voltage.value_right(m.t)
