"""One hypothesis's extended Kalman filter on the reduced model, as one CasADi Function per sample.

The filter's state is the reduced model's (reduced.ReducedSwitch) augmented with the slowly
varying parameters it tracks (``TRACKED``), each as theta, the logarithm of its ratio to the
hypothesis's value, a random walk. A constant that enters as a product with a state (K_e omega,
K_t i) drifts, held as the ratio itself, with the current's noise: the noise pushes K_e up and the
toe behind (docs/monitor.md); its logarithm drifts far less. Between samples (h seconds, the
supply held at the sample's value) x steps by reduced.rosenbrock_step and the covariance by that
step's Jacobian:

    F  = [[dx+/dx, dx+/dtheta], [0, I]],   P+ = F P F' + h Q

then each measured signal y_j (masked out when the sample has none) is taken in by a scalar
update with its innovation nu_j, variance S_j = H_j P H_j' + R_j and log-likelihood
-(nu_j^2 / S_j + ln 2 pi S_j) / 2: the evidence a bank of filters weighs hypotheses by. The
prediction and the update are separate Functions, so that a bank can judge a sample against every
filter's prediction before any filter takes it in (bank.py: a sample no hypothesis explains).
"""

from __future__ import annotations

from dataclasses import dataclass

import casadi as ca
import numpy as np

from ..errors import ParameterError
from .reduced import MEASURED, ReducedSwitch, rosenbrock_step

# the parameters every filter tracks: (name, prior standard deviation as a fraction of the baseline), a
# healthy machine's spread about its file; a fault hypothesis widens its own (PARAMETERS: all the monitor reports)
TRACKED = (("mu", 0.06), ("E", 0.03), ("K_e", 0.03), ("K_t", 0.02), ("R_m", 0.03), ("J_m", 0.03))
PARAMETERS = ("mu", "E", "K_e", "K_t", "R_m", "J_m")
TRACKABLE = (*PARAMETERS, "obstruction_gap", "obstruction_gap_b")    # and an obstruction's hypothesis its stone
# signals each filter reports with a standard deviation, and how they are named in the output vector
REPORTED = ("toe_a", "toe_b", "actuator_force")


@dataclass(frozen=True)
class NoiseSettings:
    """Measurement noise (standard deviation per MEASURED signal, SI units: A, m, m, rad/s, N), the
    model's own error added to it (same units) and in proportion to the signal (fraction), process
    noise densities (per sqrt(s)): the toe (m),
    the current (A), the motor speeds (rad/s), the nut (m), the tracked parameters' ratios (-), and
    the prior on the toes at the start (m), and the uncertainty of each sample's time (s: the
    logger's clock, the supply held over the interval), which weighs a fast transient less."""

    measurement: tuple = (0.1, 1e-4, 1e-4, 1.0, 50.0)
    model_error: tuple = (0.05, 2e-4, 2e-4, 2.0, 100.0)
    relative: tuple = (0.02, 0.0, 0.0, 0.03, 0.03)
    toe: float = 1e-5
    current: float = 0.03
    speed: float = 0.3
    nut: float = 1e-6
    parameter: float = 1e-4
    toe_start: float = 1e-4
    timing: float = 5e-4

    def __post_init__(self):
        for name in ("measurement", "model_error", "relative"):
            values = getattr(self, name)
            if len(values) != len(MEASURED) or not all(np.isfinite(v) and v >= 0 for v in values):
                raise ParameterError(f"{name} = {values!r}: give {len(MEASURED)} numbers >= 0 "
                                     f"({', '.join(MEASURED)})")
        for name in ("toe", "current", "speed", "nut", "parameter", "toe_start", "timing"):
            if not (np.isfinite(getattr(self, name)) and getattr(self, name) > 0):
                raise ParameterError(f"{name} = {getattr(self, name)!r} must be a number > 0")

    def variances(self) -> np.ndarray:
        return np.square(self.measurement) + np.square(self.model_error)


@dataclass(frozen=True)
class Prior:
    """The tracked parameters (names) and their prior: mean and standard deviation of each one's
    ratio to the hypothesis's value (the filter holds it as the log-normal of these moments)."""

    names: tuple
    mean: tuple
    sd: tuple

    @classmethod
    def healthy(cls, **changes) -> Prior:
        """TRACKED at the baseline, with some moved or added: {name: (mean ratio, sd ratio)}."""
        table = {name: (1.0, sd) for name, sd in TRACKED}
        for name, value in changes.items():
            if name not in TRACKABLE:
                raise ParameterError(f"tracked parameter {name!r} is not one of {', '.join(TRACKABLE)}")
            table[name] = value
        names = tuple(n for n in TRACKABLE if n in table)
        return cls(names, tuple(table[n][0] for n in names), tuple(table[n][1] for n in names))

    def log_moments(self) -> tuple[np.ndarray, np.ndarray]:
        """Mean and standard deviation of ln(ratio) for the log-normal with the prior's mean and sd."""
        mean, sd = np.array(self.mean, dtype=float), np.array(self.sd, dtype=float)
        var = np.log1p((sd / mean) ** 2)
        return np.log(mean) - var / 2, np.sqrt(var)


class HypothesisFilter:
    """The EKF of one hypothesis: its reduced model, its parameter values and the tracked prior.

    ``predict`` is (z, P, V, h) -> (z_pred, P_pred, y_hat, H, r): over h with the supply V held, the
    state, its covariance, and ``signals`` (the ones the machine has, of MEASURED, in that order)
    predicted with their Jacobian and noise variances; ``update`` is (z_pred, P_pred, y_hat, H, r, V,
    y, mask) -> (z+, P+, loglik, reported, reported_sd), the masked scalar updates, reported =
    REPORTED at the updated state, each with its standard deviation: the state's, and the signal's
    relative model error (NoiseSettings.relative: the constants no filter tracks) (ekf_functions).
    """

    def __init__(self, reduced: ReducedSwitch, params, prior: Prior, noise: NoiseSettings,
                 signals: tuple[str, ...] = ("current",)):
        self.reduced, self.prior, self.noise, self.signals = reduced, prior, noise, check_signals(signals)
        model = reduced.model
        self.p_values = model.parameter_vector(params)
        self.base = np.array([getattr(params, name) for name in prior.names])
        self.index = [model.parameters.index(name) for name in prior.names]
        self.nx, self.nt = reduced.nx, len(prior.names)
        self.nz = self.nx + self.nt
        self.predict, self.update = self._build()

    def parameters(self, theta):
        """The full parameter vector with the tracked ones at exp(theta) times their value."""
        p = ca.SX(ca.DM(self.p_values))
        for j, i in enumerate(self.index):
            p[i] = ca.exp(theta[j]) * self.base[j]
        return p

    def _build(self) -> tuple[ca.Function, ca.Function]:
        red = self.reduced
        z = ca.SX.sym("z", self.nz)
        V = ca.SX.sym("V")
        x, theta = z[:self.nx], z[self.nx:]
        symbols, values = ca.vertcat(red.x, red.V, red.p), ca.vertcat(x, V, self.parameters(theta))
        f, outputs = (ca.substitute(e, symbols, values) for e in (red.f, red.outputs))
        rows = [MEASURED.index(name) for name in self.signals]
        shown = [MEASURED.index(name) for name in REPORTED]
        return ekf_functions(z, V, self.nx, f, outputs[rows], outputs[shown], self.process_noise(),
                             self.noise.variances()[rows], self.noise.timing, np.array(self.noise.relative)[rows],
                             np.array(self.noise.relative)[shown])

    def process_noise(self) -> np.ndarray:
        """Q (per second): the toes' modal coordinates, their rates, the drives' states, the parameters."""
        n, red, r = self.noise, self.reduced, self.reduced.n_shapes
        toe_gain = np.max(np.abs(red.phi[[red.model.mesh.dof(b, red.model.n_elements) for b in ("A", "B")]]), axis=0)
        modal = (n.toe / np.max(toe_gain)) ** 2
        drive = {"current": n.current**2, "omega_m": n.speed**2, "omega_g": n.speed**2,
                 "shaft_twist": (n.speed * 1e-3) ** 2, "x_nut": n.nut**2}
        names = red.model.states.names[2 * red.model.mesh.n_dofs:]
        q = [modal] * r + [modal * 100.0] * r + [drive[name.split(".", 1)[1]] for name in names]
        return np.r_[q, np.full(self.nt, n.parameter**2)]

    def start(self, start_params=None) -> tuple[np.ndarray, np.ndarray]:
        """(z, P) at rest at the start of the throw, the parameters at their prior."""
        red, r = self.reduced, self.reduced.n_shapes
        x0 = red.start_state(start_params)
        toe_gain = np.max(np.abs(red.phi[[red.model.mesh.dof(b, red.model.n_elements) for b in ("A", "B")]]), axis=0)
        var_x = np.r_[np.full(r, (self.noise.toe_start / np.max(toe_gain)) ** 2), np.full(r, 1e-12),
                      np.full(red.nx - 2 * r, 1e-6)]
        mean, sd = self.prior.log_moments()
        return np.r_[x0, mean], np.diag(np.r_[var_x, sd**2])


def ekf_functions(z, u, nx: int, f, measured, reported, q, r, timing: float = 0.0,
                  relative=None, reported_relative=None) -> tuple[ca.Function, ca.Function]:
    """The EKF of the module docstring, as predict (z, P, u, h) -> (z_pred, P_pred, y_hat, H, r) and
    update (z_pred, P_pred, y_hat, H, r, u, y, mask) -> (z+, P+, loglik, nis, reported, reported_sd)
    (nis: the sum of the squared normalised innovations nu_j^2 / S_j of the signals taken in), for
    a state z whose first nx entries follow x' = f(z, u) and the rest are random walks, measured as
    ``measured`` (SX of z and u) with noise variances r; q: Q's diagonal (per s).
    timing: the standard deviation (s) of when a sample was taken relative to its time stamp: each
    measurement's variance grows by (timing * its rate of change)^2; relative: a model error in
    proportion to each measurement (the few per cent the machine's constants may be off), whose
    variance (relative * predicted value)^2 is added too; reported_relative: the same for the reported
    signals, whose standard deviations then hold what the filter's constants leave out as well."""
    nz, nt, ny = z.numel(), z.numel() - nx, measured.numel()
    P, h = ca.SX.sym("P", nz, nz), ca.SX.sym("h")
    x, theta = z[:nx], z[nx:]
    x_next, F_x, F_theta = rosenbrock_step(f, x, h, theta)
    F = ca.blockcat([[F_x, F_theta], [ca.SX.zeros(nt, nx), ca.SX.eye(nt)]]) if nt else F_x
    z_pred = ca.vertcat(x_next, theta)
    P_pred = ca.mtimes([F, P, F.T]) + h * ca.diag(q)
    out = ca.Function("out", [z, u], [measured])
    H_all = ca.Function("H", [z, u], [ca.densify(ca.jacobian(measured, z))])
    y_hat, H = out(z_pred, u), H_all(z_pred, u)
    rate = ca.mtimes(H[:, :nx], ca.substitute(f, z, z_pred))
    r_pred = r + (timing * rate) ** 2 + (np.zeros(ny) if relative is None else relative * y_hat) ** 2
    predict = ca.Function("ekf_predict", [z, P, u, h], [z_pred, P_pred, y_hat, H, r_pred],
                          ["z", "P", "V", "h"], ["z_pred", "P_pred", "y_hat", "H", "r"])

    zp, Pp = ca.SX.sym("z_pred", nz), ca.SX.sym("P_pred", nz, nz)
    yh, Hs, rs = ca.SX.sym("y_hat", ny), ca.SX.sym("H", ny, nz), ca.SX.sym("r", ny)
    y, mask = ca.SX.sym("y", ny), ca.SX.sym("mask", ny)
    zk, Pk, loglik, nis = zp, Pp, 0, 0
    for j in range(ny):
        Hj = Hs[j, :]
        PH = ca.mtimes(Pk, Hj.T)
        S = ca.mtimes(Hj, PH) + rs[j]
        nu = y[j] - yh[j] - ca.mtimes(Hj, zk - zp)
        gain = mask[j] * PH / S
        zk = zk + gain * nu
        Pk = Pk - ca.mtimes(gain, PH.T)
        loglik += mask[j] * -0.5 * (nu**2 / S + ca.log(2 * np.pi * S))
        nis += mask[j] * nu**2 / S
    Pk = (Pk + Pk.T) / 2
    shown = ca.Function("shown", [z, u], [reported, ca.jacobian(reported, z)])
    value, Hr = shown(zk, u)
    extra = np.zeros(reported.numel()) if reported_relative is None else reported_relative * value
    sd = ca.sqrt(ca.diag(ca.mtimes([Hr, Pk, Hr.T])) + extra**2)
    update = ca.Function("ekf_update", [zp, Pp, yh, Hs, rs, u, y, mask], [zk, Pk, loglik, nis, value, sd],
                         ["z_pred", "P_pred", "y_hat", "H", "r", "V", "y", "mask"],
                         ["z_next", "P_next", "loglik", "nis", "reported", "sd"])
    return predict, update


def check_signals(signals) -> tuple[str, ...]:
    """The measured signals in MEASURED's order; the current is always one of them."""
    signals = tuple(signals)
    unknown = [s for s in signals if s not in MEASURED]
    if unknown or "current" not in signals:
        raise ParameterError(f"signals = {signals!r}: give the current and any of {', '.join(MEASURED[1:])}")
    return tuple(s for s in MEASURED if s in signals)
