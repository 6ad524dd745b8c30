"""The bank of filters as one CasADi Function per sample: estimates, class probabilities, alarm.

Each hypothesis (hypotheses.py) has its EKF (filter.py); the supply over the interval from the last
sample is the new sample's (a logger sees a switch-on first at the sample after it). After each sample the hypotheses'
probabilities are updated by Bayes' rule with the filters' innovation likelihoods, then mixed
with the prior by a forgetting rate: p <- (1 - eps) p + eps pi0, eps = 1 - exp(-rate h). That is a
Markov chain that can switch to any hypothesis at ``rate`` per second: it keeps every hypothesis
alive (a fault that starts mid-throw is taken up at once) and bounds how sure the bank can become,
so one burst of bad samples cannot lock it. The supply class's evidence is the recorded voltage's
level while the motor is fed: normal about the rated voltage within the regulation tolerance for
every other class, about a weak supply for it (diagnosis.py's reading). The reported toes, load and
parameters are the probability-weighted mixture of the filters' (mean and variance of the mixture).

A sample that no hypothesis explains is set aside before any filter takes it in: a signal whose
innovation at every filter's prediction is beyond ``outlier_sigma`` standard deviations (a logger's
spike, a dropped bit) updates neither the states nor the probabilities, and the sample is reported
as an ``outlier``. Such a run that lasts ``outlier_hold_s`` is no longer one bad sample but a machine
the bank does not explain: its samples are taken in again, for the probabilities to show it.

The probabilities move only while the motor is fed, and are held while it is not (before the switch-on,
after the cut-off): the hypotheses differ in how the motor drives the switch, the alarm is decided on
that evidence alone, and the braking and coasting after the cut-off moved the probabilities of replayed
healthy throws towards a fault with no fault to find. The filters' states go on with every sample.

One more class, ``unexplained``, is the throw no class of the library explains (a winding fault, a
drag in the gearbox, a sensor gone wrong). Besides its filter of the drive's constants off their file
(hypotheses.py) it has a catch-all member without a filter: its likelihood of a sample is that of
the filter that predicted it best with its innovation variance widened ``unexplained_width``^2 times,
ln L_u = max_i (ln L_i + (1 - 1/w^2) nis_i / 2) - n ln w (nis: the squared normalised innovations of
the n signals taken in). Where some hypothesis explains the samples (nis about 1 per signal) it loses
ln w - (1 - 1/w^2) / 2 nats per signal and sample to it; where none does (nis above
2 ln w / (1 - 1/w^2) for every filter) it gains, and the bank can say that nothing it knows fits.

The alarm is raised when, with the motor fed, a fault class's probability has stayed at or above
``alarm_probability`` for ``alarm_hold_s``, for the likeliest fault, and stays raised (with that class) until the
monitor is reset. A class the measured signals cannot tell from healthy (separability.py: a throw
sampled at ``separation_rate_hz`` carries less evidence than the alarm needs) is ``ambiguous``: its
probability is reported, its alarm never raised.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import casadi as ca
import numpy as np

from ..errors import ParameterError
from ..model import SwitchModel, as_direction
from . import separability
from .filter import PARAMETERS, REPORTED, HypothesisFilter, NoiseSettings, check_signals
from .hypotheses import OWN_EVIDENCE, SHARED, UNEXPLAINED, Hypothesis, classes, hypotheses
from .reduced import ReducedSwitch

FED_FRACTION = 0.3      # a supply above this fraction of the rating feeds the motor


@dataclass(frozen=True)
class BankSettings:
    """Prior probabilities of the healthy and the unexplained class (the rest shared equally by the
    fault classes), the forgetting rate (1/s), the alarm's probability and hold time (s), the rated supply (V), its
    regulation tolerance (fraction), the weak supply's level and spread (fractions of the rating),
    the sampling rate (Hz) at which a class must be separable from healthy to raise an alarm, the
    outlier gate: standard deviations, and how long (s) a run of outliers is set aside, and how many
    times wider than the best filter's the unexplained class's innovations are."""

    prior_healthy: float = 0.79
    prior_unexplained: float = 0.01
    forgetting_rate: float = 0.02      # a fault gaining 1 nat/s can still reach 1 - 0.02 * 0.8 = 0.98
    alarm_probability: float = 0.9
    alarm_hold_s: float = 0.03
    rated_voltage: float = 120.0
    supply_tolerance: float = 0.03
    weak_supply: float = 0.8
    weak_supply_spread: float = 0.1
    separation_rate_hz: float = 2000.0
    outlier_sigma: float = 6.0
    outlier_hold_s: float = 0.02
    unexplained_width: float = 4.0

    def __post_init__(self):
        for name in ("prior_healthy", "prior_unexplained", "alarm_probability"):
            if not 0 < getattr(self, name) < 1:
                raise ParameterError(f"{name} = {getattr(self, name)!r} must lie strictly between 0 and 1")
        if self.prior_healthy + self.prior_unexplained >= 1:
            raise ParameterError(f"prior_healthy + prior_unexplained = {self.prior_healthy + self.prior_unexplained!r} "
                                 "must be below 1 (the fault classes share the rest)")
        for name in ("forgetting_rate", "alarm_hold_s", "outlier_hold_s"):
            if not (math.isfinite(getattr(self, name)) and getattr(self, name) >= 0):
                raise ParameterError(f"{name} = {getattr(self, name)!r} must be a number >= 0")
        for name in ("rated_voltage", "supply_tolerance", "weak_supply", "weak_supply_spread", "separation_rate_hz",
                     "outlier_sigma"):
            if not (math.isfinite(getattr(self, name)) and getattr(self, name) > 0):
                raise ParameterError(f"{name} = {getattr(self, name)!r} must be a number > 0")
        if not (math.isfinite(self.unexplained_width) and self.unexplained_width > 1):
            raise ParameterError(f"unexplained_width = {self.unexplained_width!r} must be a number > 1")


class _Layout:
    """The bank's memory as one vector: each filter's z and P, the hypotheses' log-probabilities,
    the last sample's time, the supply level's running sum and count, the alarm clock and class, and
    how long the samples have been outliers."""

    def __init__(self, sizes: list[int], n_hyp: int):
        parts = [(f"z{i}", n) for i, n in enumerate(sizes)] + [(f"P{i}", n * n) for i, n in enumerate(sizes)]
        parts += [("logw", n_hyp), ("t", 1), ("level_sum", 1), ("level_count", 1), ("above", 1),
                  ("alarm_class", 1), ("outlying", 1)]
        self.slices, start = {}, 0
        for name, n in parts:
            self.slices[name] = slice(start, start + n)
            start += n
        self.size = start

    def split(self, m) -> dict:
        return {name: m[s] for name, s in self.slices.items()}


class FilterBank:
    """The bank for ``model`` throwing in ``direction``, measuring ``signals`` (the current and any of
    filter.MEASURED): ``step`` (memory, t, V, y, mask) -> (memory_next, out) with y and mask in the
    order of ``signals``, ``start`` (t0) -> memory; ``out`` is laid out by ``output_names``."""

    def __init__(self, model: SwitchModel, direction="normal", noise: NoiseSettings | None = None,
                 settings: BankSettings | None = None, params=None, n_elements: int | None = None,
                 bank: list[Hypothesis] | None = None, signals: tuple[str, ...] = ("current",)):
        self.model, self.direction, self.signals = model, as_direction(direction), check_signals(signals)
        self.noise, self.settings = noise or NoiseSettings(), settings or BankSettings()
        self.baseline = params if params is not None else model.params
        self.hypotheses = bank if bank is not None else hypotheses(model, self.direction)
        known = [*classes(model), UNEXPLAINED]
        unknown = {h.label for h in self.hypotheses} - set(known)
        if unknown or self.hypotheses[0].label != "healthy":
            raise ParameterError(f"hypotheses of unknown classes {sorted(unknown)} or not healthy first; known: "
                                 f"{', '.join(known)}")
        reduced: dict[int, ReducedSwitch] = {}
        self.filters = []
        for h in self.hypotheses:
            m = h.model or model
            key = id(m)
            if key not in reduced:
                reduced[key] = ReducedSwitch(m, self.direction, n_elements)
            self.filters.append(HypothesisFilter(reduced[key], self.baseline.replace(**h.changes),
                                                 h.prior, self.noise, self.signals))
        # classes whose physics does not act during a throw's travel share the healthy filter (hypotheses.SHARED)
        self.members = self.hypotheses + [Hypothesis(label, name) for label, name in SHARED.items() if label in known]
        self.members.append(Hypothesis(UNEXPLAINED, "no hypothesis within its noise"))
        self.classes = [c for c in known if any(h.label == c for h in self.members)]
        self.prior = self._prior()
        self.evidence = separability.evidence(self, self.direction.sign * self.settings.rated_voltage,
                                              self.settings.separation_rate_hz)
        self.ambiguous = self._ambiguous()
        self.layout = _Layout([f.nz for f in self.filters], len(self.members))
        self.output_names = (["toe_a", "toe_a_sd", "toe_b", "toe_b_sd", "load", "load_sd"]
                             + list(PARAMETERS) + [f"{n}_sd" for n in PARAMETERS]
                             + [f"p_{c}" for c in self.classes] + ["alarm", "alarm_class", "outlier"])
        self.step = self._build_step()
        self._start = self._start_memory()

    def _prior(self) -> np.ndarray:
        """pi0: healthy prior_healthy, unexplained prior_unexplained, each fault class an equal share of
        the rest, split equally in the class."""
        st = self.settings
        faults = [c for c in self.classes if c not in ("healthy", UNEXPLAINED)]
        share = {c: (1 - st.prior_healthy - st.prior_unexplained) / len(faults) for c in faults}
        share.update(healthy=st.prior_healthy, **{UNEXPLAINED: st.prior_unexplained})
        counts = {c: sum(h.label == c for h in self.members) for c in self.classes}
        return np.array([share[h.label] / counts[h.label] for h in self.members])

    def _ambiguous(self) -> tuple[str, ...]:
        """The fault classes none of whose hypotheses the signals separate from healthy (separability.py);
        the classes with evidence of their own (hypotheses.OWN_EVIDENCE, unexplained) never are."""
        return tuple(c for c in self.classes[1:] if c not in (*OWN_EVIDENCE, UNEXPLAINED)
                     and all(self.evidence.get(h.name, 0.0) < separability.needed(self, c)
                             for h in self.members if h.label == c))

    def start(self, t0: float) -> np.ndarray:
        """The memory before the first sample (at t0): every filter at rest with its prior."""
        mem = self._start.copy()
        mem[self.layout.slices["t"]] = t0
        return mem

    def _start_memory(self) -> np.ndarray:
        mem = np.zeros(self.layout.size)
        s = self.layout.slices
        for i, f in enumerate(self.filters):
            z, P = f.start()
            mem[s[f"z{i}"]], mem[s[f"P{i}"]] = z, P.ravel(order="F")
        mem[s["logw"]] = np.log(self.prior)
        return mem

    def _build_step(self) -> ca.Function:
        L, st = self.layout, self.settings
        mem, t, V, y, mask = (ca.MX.sym("memory", L.size), ca.MX.sym("t"), ca.MX.sym("V"),
                              ca.MX.sym("y", len(self.signals)), ca.MX.sym("mask", len(self.signals)))
        m = L.split(mem)
        h = t - m["t"]
        new, loglik, nis, reported, sds, thetas, theta_sds = {}, [], [], [], [], [], []
        predicted = [f.predict(m[f"z{i}"], ca.reshape(m[f"P{i}"], f.nz, f.nz), V, h)
                     for i, f in enumerate(self.filters)]
        used, outlier, new["outlying"] = self._gate(predicted, y, mask, m["outlying"], h)
        for i, f in enumerate(self.filters):
            z, P, ll, nis_i, rep, sd = f.update(*predicted[i], V, y, used)
            new[f"z{i}"], new[f"P{i}"] = z, ca.vec(P)
            loglik.append(ll)
            nis.append(nis_i)
            reported.append(rep)
            sds.append(sd)
            value, sd = self._parameters(f, z, P)
            thetas.append(value)
            theta_sds.append(sd)
        for _ in self.members[len(self.filters):]:          # the shared hypotheses: the healthy filter's
            for lst in (loglik, reported, sds, thetas, theta_sds):
                lst.append(lst[0])
        loglik[-1] = self._unexplained(loglik[:len(self.filters)], nis, ca.sum1(used))
        logw = m["logw"] + ca.vertcat(*loglik)
        logw = logw - _logsumexp(logw)
        eps = 1 - ca.exp(-st.forgetting_rate * h)
        fed = ca.fabs(V) > FED_FRACTION * st.rated_voltage
        # the weights move only while the motor is fed (module doc): after the cut-off they are held
        new["logw"] = ca.if_else(fed, ca.log((1 - eps) * ca.exp(logw) + eps * self.prior), m["logw"])
        p = ca.exp(new["logw"])
        new["level_sum"] = m["level_sum"] + ca.if_else(fed, ca.fabs(V), 0)
        new["level_count"] = m["level_count"] + ca.if_else(fed, 1, 0)
        q = p * ca.exp(self._supply_evidence(new["level_sum"], new["level_count"]))
        q = q / ca.sum1(q)
        mix = _mixture(q, reported, sds)
        theta, theta_sd = _moments(q, ca.horzcat(*thetas), ca.horzcat(*theta_sds))
        p_class = ca.vertcat(*[sum(q[k] for k, h in enumerate(self.members) if h.label == c) for c in self.classes])
        fault_p = p_class[1:] * np.array([c not in self.ambiguous for c in self.classes[1:]], dtype=float)
        worst = ca.mmax(fault_p)
        new["above"] = ca.if_else(ca.logic_and(worst >= st.alarm_probability, fed), m["above"] + h, 0)
        raised = m["alarm_class"] > 0                       # latched: an alarm stays until reset
        new["alarm_class"] = ca.if_else(raised, m["alarm_class"],
                                        ca.if_else(new["above"] >= st.alarm_hold_s, _argmax(fault_p) + 1, 0))
        alarm = new["alarm_class"] > 0
        which = new["alarm_class"]
        new["t"] = t
        out = ca.vertcat(mix, theta, theta_sd, p_class, alarm, which, outlier)
        memory_next = ca.vertcat(*[new[name] for name in L.slices])
        return ca.Function("monitor_step", [mem, t, V, y, mask], [memory_next, out],
                           ["memory", "t", "V", "y", "mask"], ["memory_next", "out"])

    def _unexplained(self, loglik, nis, n):
        """ln L of the unexplained class (module docstring) from the filters' ln L and nis over n signals."""
        w = self.settings.unexplained_width
        widened = ca.vertcat(*[ll + (1 - w**-2) * s / 2 for ll, s in zip(loglik, nis, strict=True)])
        return ca.mmax(widened) - n * math.log(w)

    def _gate(self, predicted, y, mask, outlying, h):
        """The signals of this sample to take in (mask without the outliers), whether any was an
        outlier, and how long the samples have now been outliers: a signal is one when its
        squared innovation at every filter's prediction exceeds outlier_sigma^2 times its variance
        there, set aside until such a run has lasted outlier_hold_s."""
        st = self.settings
        d2 = ca.horzcat(*[(y - y_hat) ** 2 / (ca.sum2(ca.mtimes(H, P) * H) + r) for _, P, y_hat, H, r in predicted])
        unexplained = ca.vertcat(*[mask[j] * (ca.mmin(d2[j, :]) > st.outlier_sigma**2) for j in range(y.numel())])
        rejected = unexplained * (outlying < st.outlier_hold_s)
        return mask * (1 - rejected), ca.mmax(rejected), ca.if_else(ca.mmax(unexplained) > 0, outlying + h, 0)

    def _parameters(self, f: HypothesisFilter, z, P):
        """PARAMETERS as a filter sees them (SI units): its estimates' means where it tracks them, else
        its own values (standard deviation 0)."""
        values, sds = [], []
        for name in PARAMETERS:
            if name in f.prior.names:
                j = f.prior.names.index(name)
                var = P[f.nx + j, f.nx + j]                  # theta = ln(ratio): the log-normal's moments
                mean = ca.exp(z[f.nx + j] + var / 2) * f.base[j]
                values.append(mean)
                sds.append(mean * ca.sqrt(ca.expm1(var)))
            else:
                values.append(float(f.p_values[f.reduced.model.parameters.index(name)]))
                sds.append(0.0)
        return ca.vertcat(*values), ca.vertcat(*sds)

    def _supply_evidence(self, level_sum, count):
        """log N(level; weak supply) - log N(level; rated) for the supply hypothesis, 0 for the others
        and while the motor has not been fed."""
        st = self.settings
        level = level_sum / ca.fmax(count, 1)
        rated, weak = st.rated_voltage, st.weak_supply * st.rated_voltage
        s_r, s_w = st.supply_tolerance * rated, st.weak_supply_spread * rated
        weak_log = -0.5 * ((level - weak) / s_w) ** 2 - math.log(s_w)
        ratio = weak_log - (-0.5 * ((level - rated) / s_r) ** 2 - math.log(s_r))
        is_supply = np.array([h.label == "supply" for h in self.members], dtype=float)
        return ca.if_else(count > 0, ratio, 0) * is_supply


def _logsumexp(v):
    top = ca.mmax(v)
    return top + ca.log(ca.sum1(ca.exp(v - top)))


def _moments(q, means, sds):
    """Mean and standard deviation of a mixture (rows: quantities, columns: components)."""
    mean = ca.mtimes(means, q)
    second = ca.mtimes(means**2 + sds**2, q)
    return mean, ca.sqrt(ca.fmax(second - mean**2, 0))


def _mixture(q, reported, sds):
    mean, sd = _moments(q, ca.horzcat(*reported), ca.horzcat(*sds))
    return ca.vertcat(*[v for k in range(len(REPORTED)) for v in (mean[k], sd[k])])


def _argmax(v):
    """The index of the largest entry (the first of equals), as an expression."""
    best, index = v[0], 0
    for k in range(1, v.numel()):
        better = v[k] > best
        index = ca.if_else(better, k, index)
        best = ca.if_else(better, v[k], best)
    return index
