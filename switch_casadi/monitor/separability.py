"""What the measured signals can tell: the evidence one throw carries against healthy, per hypothesis.

Each hypothesis's reduced model, its tracked parameters at their prior mean, is stepped through a
nominal throw: the rated supply from rest until the healthy toe is within the detection gap,
sampled at ``RATE_HZ``. So are the healthy model and its sensitivities s_j to each of the healthy
filter's tracked parameters (at one prior standard deviation). With d the difference of the
measured signals from healthy and R their variances (sensor and model error), the expected
log-likelihood ratio of one throw, the healthy machine's constants marginalised over their prior,
is the Kullback-Leibler divergence of the two Gaussian predictions (their common covariance aside):

    E = d' (R + S S')^-1 d / 2.

Sampling k times faster gives k times the samples of the same noise: on the nominal grid, R / k.
With the constants known (S = 0) E would grow in proportion to the rate; unknown, the part of d
that S can take up carries no evidence at any rate. A class none of whose hypotheses carries, at
``rate_hz``, the evidence the alarm needs to lift it from its prior to ``alarm_probability``
(ln(alpha / (1 - alpha)) + ln(pi_healthy / pi_class)) cannot be told from healthy by these signals:
the bank reports it as ambiguous with healthy and never raises its alarm.
"""

from __future__ import annotations

import casadi as ca
import numpy as np

from .reduced import MEASURED, closing_gap, rosenbrock_step

RATE_HZ = 1000.0        # the nominal throw's sampling (the evidence is scaled to the rate asked for)
T_MAX_S = 8.0           # the longest nominal throw stepped


def throw_outputs(filt, theta, voltage: float, t_max: float = T_MAX_S) -> np.ndarray:
    """MEASURED (rows) of ``filt``'s reduced model, its tracked parameters at theta (ratios), over a
    nominal throw from rest at ``voltage`` (as recorded), sampled at RATE_HZ: one CasADi call."""
    red = filt.reduced
    p = np.array(filt.p_values, dtype=float)
    for j, i in enumerate(filt.index):
        p[i] = theta[j] * filt.base[j]
    f, y = (ca.substitute(e, ca.vertcat(red.V, red.p), ca.DM(np.r_[voltage, p])) for e in (red.f, red.outputs))
    x_next, _, _ = rosenbrock_step(f, red.x, 1.0 / RATE_HZ)
    step = ca.Function("step", [red.x], [x_next, ca.substitute(y, red.x, x_next)])
    _, y = step.mapaccum("throw", round(t_max * RATE_HZ))(red.start_state())
    return np.asarray(y)


def evidence(bank, voltage: float, rate_hz: float) -> dict[str, float]:
    """{hypothesis name: E (nats, module docstring) of a throw sampled at rate_hz} for the bank's filters."""
    healthy = bank.filters[0]
    rows = [MEASURED.index(name) for name in bank.signals]
    base = throw_outputs(healthy, healthy.prior.mean, voltage)
    gap = closing_gap(healthy.reduced.model, bank.direction, base)
    closed = np.flatnonzero(gap <= healthy.reduced.model.params.detection_gap)
    n = closed[0] + 1 if len(closed) else base.shape[1]
    y0 = base[rows, :n]
    R = np.repeat(bank.noise.variances()[rows][:, None], n, axis=1).ravel() * RATE_HZ / rate_hz
    S = []
    for j, sd in enumerate(healthy.prior.sd):
        theta = np.array(healthy.prior.mean, dtype=float)
        theta[j] += sd
        S.append((throw_outputs(healthy, theta, voltage)[rows, :n] - y0).ravel())
    S = np.array(S).T
    small = np.eye(S.shape[1]) + S.T @ (S / R[:, None])          # Woodbury: (R + S S')^-1
    out = {}
    for h, f in zip(bank.hypotheses, bank.filters, strict=True):
        d = (throw_outputs(f, f.prior.mean, voltage)[rows, :n] - y0).ravel()
        w = d / R
        out[h.name] = 0.5 * float(d @ w - (S.T @ w) @ np.linalg.solve(small, S.T @ w))
    return out


def needed(bank, label: str) -> float:
    """The evidence (nats) that lifts ``label`` from its prior to the alarm's probability against healthy."""
    a = bank.settings.alarm_probability
    prior = {c: sum(bank.prior[k] for k, h in enumerate(bank.members) if h.label == c) for c in (label, "healthy")}
    return float(np.log(a / (1 - a)) + np.log(prior["healthy"] / prior[label]))
