"""Optimal supply-voltage profiles for a throw, designed so that their bounds hold on the full model.

Optimal control on the reduced model (reduced.py, validated against the full one), direct
multiple shooting (casadi Opti, IPOPT). The voltage is piecewise linear between N+1 knots,
exactly what a switch_casadi VoltageProfile replays; each interval is integrated by RK4 in
``substeps`` steps, and the path bounds hold at every RK4 step, not only at the knots (the
inrush current peaks between knots). From rest at switch-on:

    states   x = (nut, omega, current) in the throw's frame (reduced.py: either direction),
             x(0) = at rest at the start,  V(0) = 0,  omega >= 0 (the screw does not back-drive)
    bounds   |V| <= V_max,  |i| <= i_d,  toe <= stroke + delta before T
    landing  toe(T) = stroke + delta,  d toe/dt (T) <= v_d   (the nut's speed r omega less the
                                                           linkage's relaxation as the friction fades)
    objective  "energy":  int V i dt  (T given)     "peak_current": max |i|  (T given)
               "time":    T

``optimise`` solves it with the request's own bounds (i_d = i_max, v_d = v_land, delta = 0): the
fast design on the reduced model alone. ``design_on_plant`` closes the loop over the model error:
it replays the profile on the full model, measures what the plant did (peak current, landing
speed, closure time) and re-solves with the reduced model's bounds scaled by the measured ratio
and its toe target moved by the plant's lag (delta), until the plant keeps every bound within
``tolerance`` and closes within ``closure_tolerance_s`` of plan. The same check decides
``replay``'s verdict.

IPOPT has max_iter and max_cpu_time, so a request physics cannot meet (a throw faster than the
no-load speed allows) ends promptly with an unsuccessful status, never a hang.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass, field, replace

import casadi as ca
import numpy as np

from switch_casadi.errors import ParameterError
from switch_casadi.model import as_direction
from switch_casadi.supervisor import VoltageProfile

from .base import PlanningError
from .reduced import ReducedModel

OBJECTIVES = ("energy", "peak_current", "time")


@dataclass(frozen=True)
class ProfileRequest:
    """What to optimise. throw_time (s) is required for energy and peak_current, ignored for time.

    tolerance: the fraction by which the full model may exceed i_max and v_land; closure_tolerance_s:
    how far (s) the full model's closure may lie from the planned one. direction: "normal" or
    "reverse", from the end position the throw leaves (held, its toe just on the rail).
    """

    objective: str = "energy"
    throw_time: float | None = 3.4
    v_max: float = 120.0
    i_max: float = 20.0
    v_land: float = 5e-3
    intervals: int = 60
    substeps: int = 10
    max_iter: int = 300
    max_cpu_time: float = 30.0
    tolerance: float = 0.01
    closure_tolerance_s: float = 2e-3
    direction: str = "normal"

    def __post_init__(self):
        if self.objective not in OBJECTIVES:
            raise ParameterError(f"objective = {self.objective!r}; allowed: {', '.join(OBJECTIVES)}")
        if self.objective != "time" and not (isinstance(self.throw_time, int | float) and self.throw_time > 0):
            raise ParameterError(f"throw_time = {self.throw_time!r} s must be a positive number for "
                                 f"objective {self.objective!r}")
        for name in ("v_max", "i_max", "v_land", "max_cpu_time", "closure_tolerance_s"):
            if not getattr(self, name) > 0:
                raise ParameterError(f"{name} = {getattr(self, name)!r} must be > 0")
        if not 0 <= self.tolerance < 1:
            raise ParameterError(f"tolerance = {self.tolerance!r} must lie in [0, 1)")
        if not (isinstance(self.intervals, int) and 4 <= self.intervals <= 1000):
            raise ParameterError(f"intervals = {self.intervals!r} must be a whole number in 4..1000")
        if not (isinstance(self.substeps, int) and 1 <= self.substeps <= 100):
            raise ParameterError(f"substeps = {self.substeps!r} must be a whole number in 1..100")
        as_direction(self.direction)   # checks the name


@dataclass
class OptimalProfile:
    """An optimised profile: knot times (s from switch-on) and voltages, the solver's verdict,
    what the reduced model predicts for it, the reduced model's bounds it was solved with
    (``design``: i_max, v_land, toe_offset) and, from design_on_plant, each round's plant figures."""

    request: ProfileRequest
    success: bool
    status: str
    message: str
    throw_time: float
    t: np.ndarray
    V: np.ndarray
    predicted: dict = field(default_factory=dict)
    solve_s: float = 0.0
    states: np.ndarray | None = None
    design: dict = field(default_factory=dict)
    rounds: list = field(default_factory=list)

    def voltage_profile(self, t_start: float = 1.0) -> VoltageProfile:
        """The profile from t_start, the last voltage held on (it keeps the toe creeping onto the rail
        if the full model arrives a little later than the reduced one; the supervisor then cuts off)."""
        times = np.r_[0.0, t_start, t_start + self.t]
        return VoltageProfile(times, np.r_[0.0, 0.0, self.V], f"optimal ({self.request.objective})")


def _interval_function(reduced: ReducedModel, substeps: int, rest_toe: float) -> ca.Function:
    """One shooting interval: RK4 in ``substeps`` steps with the voltage linear from v0 to v1 over h
    (the VoltageProfile's interpolation) and the energy V i as a quadrature; returns the end state,
    the states after every RK4 step (where the path bounds are imposed) and the energy (J)."""
    x, v0, v1, h = ca.SX.sym("x", 3), ca.SX.sym("v0"), ca.SX.sym("v1"), ca.SX.sym("h")

    def rate(xe, v):
        return ca.vertcat(reduced.f(xe[:3], ca.vertcat(v, 0.0, rest_toe)), v * xe[2])
    hs, xe, steps = h / substeps, ca.vertcat(x, 0.0), []
    for j in range(substeps):
        va, vb = v0 + (v1 - v0) * j / substeps, v0 + (v1 - v0) * (j + 1) / substeps
        vm = (va + vb) / 2
        k1 = rate(xe, va)
        k2 = rate(xe + hs / 2 * k1, vm)
        k3 = rate(xe + hs / 2 * k2, vm)
        k4 = rate(xe + hs * k3, vb)
        xe = xe + hs / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
        steps.append(xe[:3])
    return ca.Function("profile_interval", [x, v0, v1, h], [xe[:3], ca.horzcat(*steps), xe[3]],
                       ["x", "v0", "v1", "h"], ["x_end", "x_steps", "energy"])


class _ProfileNLP:
    """The transcription of one request, with the reduced model's bounds as NLP parameters so that
    design_on_plant re-solves it (warm-started) without rebuilding."""

    def __init__(self, request: ProfileRequest, reduced: ReducedModel):
        self.request, self.reduced = request, reduced
        c, N, rq = reduced.c, request.intervals, request
        opti = self.opti = ca.Opti()
        self.X, self.V = opti.variable(3, N + 1), opti.variable(N + 1)
        self.i_max, self.v_land, self.offset = opti.parameter(), opti.parameter(), opti.parameter()
        self.T = opti.variable() if rq.objective == "time" else opti.parameter()
        X, V, T = self.X, self.V, self.T
        _, rest = reduced.frame(rq.direction)
        x_end, steps, energy = _interval_function(reduced, rq.substeps, rest).map(N)(
            X[:, :N], V[:N].T, V[1:].T, ca.repmat(T / N, 1, N))
        xs, vs = ca.SX.sym("x", 3), ca.SX.sym("v")
        toe_x = reduced.toe(xs, None, rest)
        toe = ca.Function("toe", [xs], [toe_x]).map(N * rq.substeps)(steps)
        toe_rate = ca.Function("toe_rate", [xs, vs], [ca.jtimes(toe_x, xs, reduced.f(xs, ca.vertcat(vs, 0.0, rest)))])
        self.landing = toe_rate(X[:, N], V[N])
        self.x_start = reduced.start_state(rq.direction)
        opti.subject_to(X[:, 0] == self.x_start)
        opti.subject_to(V[0] == 0)   # a ramp from 0 V: a step's inrush would exceed any current bound
        opti.subject_to(X[:, 1:] == x_end)
        opti.subject_to(opti.bounded(-rq.v_max, V, rq.v_max))
        opti.subject_to(opti.bounded(-self.i_max, steps[2, :], self.i_max))
        opti.subject_to(steps[1, :] >= 0)
        opti.subject_to(toe[:-1] <= c.stroke + self.offset)
        opti.subject_to(toe[-1] == c.stroke + self.offset)
        opti.subject_to(self.landing <= self.v_land)
        self.energy, self.peak = ca.sum2(energy), None
        if rq.objective == "energy":
            opti.minimize(self.energy / 100)
        elif rq.objective == "peak_current":
            self.peak = opti.variable()
            opti.subject_to(opti.bounded(-self.peak, steps[2, :], self.peak))
            opti.minimize(self.peak)
        else:
            opti.subject_to(opti.bounded(0.1, T, 60.0))
            opti.minimize(T)
        self.steps, self._lam_g = steps, None
        self._solver_options()

    def _solver_options(self, warm: bool = False):
        """IPOPT; warm: from the previous solution's primal and dual values (a re-solve takes a few
        iterations instead of tens)."""
        rq = self.request
        opts = {"print_level": 0, "sb": "yes", "max_iter": rq.max_iter, "max_cpu_time": rq.max_cpu_time,
                "tol": 1e-8}
        if warm:
            opts.update(warm_start_init_point="yes", mu_init=1e-5, warm_start_bound_push=1e-6,
                        warm_start_mult_bound_push=1e-6, warm_start_slack_bound_push=1e-6)
        self.opti.solver("ipopt", {"print_time": False}, opts)

    def solve(self, design: dict, guess: OptimalProfile | None = None) -> OptimalProfile:
        """Solve with the reduced model's bounds ``design`` (i_max, v_land, toe_offset), from ``guess``
        (a previous solution) or a constant-speed throw."""
        opti, rq, c = self.opti, self.request, self.reduced.c
        opti.set_value(self.i_max, design["i_max"])
        opti.set_value(self.v_land, design["v_land"])
        opti.set_value(self.offset, design["toe_offset"])
        if rq.objective != "time":
            opti.set_value(self.T, rq.throw_time)
        self._initial_guess(guess)
        t0 = time.perf_counter()
        try:
            sol, ok = opti.solve(), True
        except RuntimeError:
            sol, ok = opti.debug, False
        wall = time.perf_counter() - t0
        status = opti.stats()["return_status"]
        T = float(sol.value(self.T))
        Xv, steps = np.atleast_2d(sol.value(self.X)), sol.value(self.steps)
        Vv = np.clip(np.asarray(sol.value(self.V)).ravel(), -rq.v_max, rq.v_max)   # IPOPT's bound tolerance
        predicted = {"peak_current_A": float(np.max(np.abs(steps[2]))), "energy_J": float(sol.value(self.energy)),
                     "landing_speed_m_s": float(sol.value(self.landing)), "throw_time_s": T}
        N = rq.intervals
        if ok and self._lam_g is None:
            self._solver_options(warm=True)
        self._lam_g = sol.value(opti.lam_g) if ok else None
        return OptimalProfile(rq, ok, status, _message(ok, status, rq, c), T, np.linspace(0.0, T, N + 1), Vv,
                              predicted, wall, Xv, dict(design))

    def _initial_guess(self, guess: OptimalProfile | None):
        opti, rq, c, N = self.opti, self.request, self.reduced.c, self.request.intervals
        if guess is not None and guess.states is not None:
            if self._lam_g is not None:
                opti.set_initial(opti.lam_g, self._lam_g)
            opti.set_initial(self.X, guess.states)
            opti.set_initial(self.V, guess.V)
            T = guess.throw_time
        else:
            T = rq.throw_time if rq.objective != "time" else 3.5
            speed = c.stroke / T / c.r
            opti.set_initial(self.X[0, :], np.linspace(self.x_start[0], c.stroke, N + 1))
            opti.set_initial(self.X[1, :], speed)
            opti.set_initial(self.X[2, :], 0.0)
            opti.set_initial(self.V, c.K_e * speed)
        if rq.objective == "time":
            opti.set_initial(self.T, T)
        if self.peak is not None:
            opti.set_initial(self.peak, guess.predicted["peak_current_A"] if guess is not None else rq.i_max)


def _request_design(request: ProfileRequest) -> dict:
    return {"i_max": request.i_max, "v_land": request.v_land, "toe_offset": 0.0}


def optimise(request: ProfileRequest, reduced: ReducedModel | None = None) -> OptimalProfile:
    """Solve the request on the reduced model with its own bounds; an unsuccessful solve is returned
    with its status. Its bounds hold on the reduced model; design_on_plant makes them hold on the plant."""
    reduced = reduced or ReducedModel()
    return _ProfileNLP(request, reduced).solve(_request_design(request))


@dataclass(frozen=True)
class PlantFigures:
    """What a plant did with a profile: peak |current| (A), landing speed (m/s, None if it did not
    close) and closure time after switch-on (s, None if it did not close)."""

    peak_current_A: float
    landing_speed_m_s: float | None
    throw_time_s: float | None


def plant_checks(request: ProfileRequest, profile: OptimalProfile, figures: PlantFigures) -> dict:
    """The request's bounds checked on a plant's figures, with the request's tolerances."""
    tol = 1 + request.tolerance
    delay = None if figures.throw_time_s is None else figures.throw_time_s - profile.throw_time
    return {"closed": figures.throw_time_s is not None,
            "current_within": figures.peak_current_A <= request.i_max * tol,
            "landing_within": figures.landing_speed_m_s is not None
            and figures.landing_speed_m_s <= request.v_land * tol,
            "closure_within": delay is not None and abs(delay) <= request.closure_tolerance_s}


def back_off(request: ProfileRequest, measure: Callable[[OptimalProfile], PlantFigures],
             reduced: ReducedModel | None = None, rounds: int = 8) -> OptimalProfile:
    """Re-optimise on the reduced model until ``measure`` (a replay on the plant) keeps every bound.

    Each round moves the reduced model's bounds so that the plant lands on its own: the current
    bound (when it binds) scaled by request bound / plant figure, the landing speed by a secant
    step on the plant's landing speed (a plain ratio in the first round), both aimed at the bound
    less half the tolerance, and the toe target moved by the plant's lag at closure (landing speed
    x closure delay), so that the plant closes when planned. The returned profile records every
    round; success is False if the plant's checks still fail after ``rounds``.
    """
    if not (isinstance(rounds, int) and rounds >= 1):
        raise ParameterError(f"rounds = {rounds!r} must be a whole number >= 1")
    reduced = reduced or ReducedModel()
    nlp, design, profile, history = _ProfileNLP(request, reduced), _request_design(request), None, []
    for _ in range(rounds):
        profile = nlp.solve(design, profile)
        if not profile.success:
            break
        figures = measure(profile)
        checks = plant_checks(request, profile, figures)
        history.append({"design": dict(design), "plant": figures, "checks": checks,
                        "binding_current": profile.predicted["peak_current_A"] >= design["i_max"] * (1 - 1e-3),
                        "throw_time_s": profile.throw_time})
        if all(checks.values()) or figures.throw_time_s is None:
            break
        design = _next_design(request, history)
    profile.rounds = history
    if profile.success and not all(history[-1]["checks"].values()):
        failed = [k for k, v in history[-1]["checks"].items() if not v]
        profile.success = False
        profile.message = (f"the plant does not meet {', '.join(failed)} after {len(history)} rounds "
                           f"({history[-1]['plant']})")
    return profile


def _next_design(request: ProfileRequest, history: list) -> dict:
    """The reduced model's bounds for the next round, from the rounds so far (see back_off)."""
    last = history[-1]
    design, plant = last["design"], last["plant"]
    aim = 1 - request.tolerance / 2
    i_max = design["i_max"] * (request.i_max * aim / plant.peak_current_A if last["binding_current"] else 1.0)
    v_target = request.v_land * aim
    v_land = design["v_land"] * v_target / plant.landing_speed_m_s
    if len(history) > 1 and history[-2]["plant"].landing_speed_m_s is not None:
        dv = design["v_land"] - history[-2]["design"]["v_land"]
        dl = plant.landing_speed_m_s - history[-2]["plant"].landing_speed_m_s
        if dv != 0 and dl / dv > 0:
            v_land = design["v_land"] + (v_target - plant.landing_speed_m_s) * dv / dl
    lag = plant.landing_speed_m_s * (plant.throw_time_s - last["throw_time_s"])
    return {"i_max": min(i_max, request.i_max),
            "v_land": float(np.clip(v_land, 0.5 * request.v_land, 1.5 * request.v_land)),
            "toe_offset": design["toe_offset"] + lag}


def below_physical_minimum(rq: ProfileRequest, c) -> str | None:
    """Why no profile can meet the request, if it asks for a throw faster than stroke / no-load speed at
    v_max (c: the reduced model's constants); None if it does not."""
    fastest = c.stroke / c.no_load_speed(rq.v_max)
    if rq.objective == "time" or rq.throw_time >= fastest:
        return None
    return (f"a throw of {c.stroke * 1e3:.0f} mm cannot take less than stroke / no-load speed = {fastest:.2f} s "
            f"at {rq.v_max:g} V (requested {rq.throw_time:g} s)")


def _message(ok: bool, status: str, rq: ProfileRequest, c) -> str:
    """The solver's verdict, and the physical reason only where it is one (below_physical_minimum)."""
    if ok:
        return f"IPOPT: {status}"
    reason = below_physical_minimum(rq, c)
    if reason:
        return f"no profile found (IPOPT: {status}): {reason}"
    return (f"no profile found (IPOPT: {status}) with |i| <= {rq.i_max:g} A and landing <= {1e3 * rq.v_land:g} mm/s"
            + (f" for a {rq.throw_time:g} s throw" if rq.objective != "time" else ""))


def replay(model, profile: OptimalProfile, t_start: float = 1.0, params=None, integrator=None, start=None) -> dict:
    """Run the profile open-loop on the full model (supervised, in the request's direction, from
    ``start`` as simulate() takes it: default the end position the throw leaves) and check the
    request's bounds there (plant_checks: the request's tolerance on current and landing speed,
    closure_tolerance_s on the closure) and that the supply stays within v_max."""
    from switch_casadi.simulate import simulate
    rq = profile.request
    res = simulate(model, profile.voltage_profile(t_start), t_step=t_start,
                   t_end=t_start + profile.throw_time + 1.5, params=params, integrator=integrator,
                   direction=rq.direction, start=start)
    s = res.summary()
    figures = PlantFigures(s["peak_current_A"], s["landing_speed_m_s"], s["throw_time_s"])
    checks = {**plant_checks(rq, profile, figures),
              "voltage_within": bool(np.max(np.abs(res["supply_voltage"])) <= rq.v_max * (1 + 1e-9))}
    return {"summary": s, "checks": checks, "result": res, "figures": figures,
            "closure_delay_s": None if s["throw_time_s"] is None else s["throw_time_s"] - profile.throw_time}


def design_on_plant(request: ProfileRequest, model, reduced: ReducedModel | None = None, t_start: float = 1.0,
                    params=None, integrator=None, rounds: int = 8) -> OptimalProfile:
    """A profile whose bounds hold on the full ``model`` (replayed open loop by replay()), by back_off."""
    reduced = reduced or ReducedModel(model.params if params is None else params, model.n_elements)
    return back_off(request, lambda prof: replay(model, prof, t_start, params, integrator)["figures"],
                    reduced, rounds)


class ProfilePlayer:
    """An optimal profile as a 'controller' for the harness: open loop, the profile's voltage at each sample.

    For each throw direction the profile is designed once, at the first reset in that direction,
    against the nominal plant as the harness drives it (the voltage held over each control period),
    so that its bounds hold there; a profile given is used for its own direction.
    """

    name = "optimal"

    def __init__(self, request: ProfileRequest | None = None, profile: OptimalProfile | None = None):
        self.request = request or ProfileRequest("energy")
        self.profiles = {} if profile is None else {profile.request.direction: profile}
        self.solve_times: list[float] = []

    @property
    def profile(self) -> OptimalProfile | None:
        """The profile of the last reset's direction (before any reset: the request's)."""
        return self.profiles.get(getattr(self, "direction", self.request.direction))

    @profile.setter
    def profile(self, profile: OptimalProfile) -> None:
        """Use ``profile`` for throws in its own direction."""
        self.profiles[profile.request.direction] = profile

    def reset(self, context) -> None:
        self.direction = as_direction(context.direction).name
        if self.direction not in self.profiles:
            self.profiles[self.direction] = self._design(context)
        if not self.profile.success:
            raise PlanningError(f"no {self.direction} plan: {self.profile.message}")
        self.voltage = self.profile.voltage_profile(context.t_start)

    def _design(self, context) -> OptimalProfile:
        from switch_casadi.integrate import Integrator

        from .harness import HarnessConfig, run_closed_loop
        from .scenarios import SCENARIOS
        model = context.model
        integ = Integrator(model)
        request = replace(self.request, v_max=min(self.request.v_max, context.v_max), direction=self.direction)
        config = HarnessConfig(rate_hz=1.0 / context.dt, t_start=context.t_start,
                               t_end=context.t_start + 2 * (request.throw_time or 4.0) + 1.0,
                               current_limit_A=context.current_limit_A)

        def measure(profile):
            player = ProfilePlayer(request, profile)
            s = run_closed_loop(model, player, SCENARIOS["nominal"], config, integ, request.direction).sim.summary()
            return PlantFigures(s["peak_current_A"], s["landing_speed_m_s"], s["throw_time_s"])
        return back_off(request, measure, ReducedModel(model.params, model.n_elements))

    def step(self, m) -> float:
        return self.voltage.value_right(m.t)
