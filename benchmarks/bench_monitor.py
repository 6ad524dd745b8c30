"""The online monitor on simulated recordings it has never seen: accuracy, false alarms, fault alarms, timing.

Run: .venv/bin/python benchmarks/bench_monitor.py [--healthy 40] [--faults 2] [--out FILE.json]

Recordings are full-model throws (20 elements, supervisor on) sampled at 500 Hz, 1 kHz or 2 kHz,
the current with 0.1 A of Gaussian noise, each with the machine's parameters drawn a few per cent
off the defaults (independent normal factors, PERTURBED), with seeds the tests never use (from
SEED0). The monitor sees the supply voltage and the current only and knows the defaults.

1. Healthy throws: the toes' and the load's RMS error during travel (switch-on to detection), the
   share of samples whose 2-sigma band covers the truth, and whether any alarm was raised; the same
   throws degraded (the current quantised, one sample in travel a spike: ``degraded``) too.
2. Faults (obstruction, dry chairs, a lost stretcher bar, a weak supply, stiff blades, at severities
   between the library's, and four faults of the motor outside the library, whose right class is "unexplained"):
   the alarm's class and time against the fault's onset (switch-on; for an obstruction the toe
   meeting the stone) and against the motor's cut-off.
3. What the current carries, from the full model alone (none of the monitor's code): for each fault
   case, the current's difference from healthy during travel and the expected log-likelihood ratio
   of one throw, with the machine's constants known and with them unknown (marginalised over the
   recordings' own spread, PERTURBED, to first order: sensitivities by finite differences). For
   the healthy recordings, the best estimate any estimator could make from the current, to first
   order: the Bayes estimate of the constants from the whole throw under the same prior, and its
   toe error and 2-sigma coverage (a smoother: it sees the throw's end, which a monitor cannot).
4. The reduced model against the full one (reduction.py) on the default switch and its variants.
5. Per-sample CPU time of the compiled step (every run above) and of the virtual machine (one run),
   and what an unscented filter would cost: 2n+1 model evaluations per filter and sample, with its
   covariance work, counted in CasADi instructions against the EKF step's and scaled by its time.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import casadi as ca
import numpy as np
from provenance import provenance, provenance_line, write_results

from switch_casadi.blade import StretcherBar
from switch_casadi.drivetrain import Actuator
from switch_casadi.model import SwitchModel
from switch_casadi.monitor import Monitor, ReducedSwitch, reduction_error
from switch_casadi.parameters import SwitchParameters
from switch_casadi.recording import Recording
from switch_casadi.simulate import simulate
from switch_casadi.studies.faults import Structure

RESULTS = Path(__file__).with_name("bench_monitor_results.json")
DEFAULTS = SwitchParameters()
PERTURBED = {"mu": 0.05, "E": 0.03, "R_m": 0.02, "K_e": 0.02, "K_t": 0.02, "D_m": 0.03, "J_m": 0.03, "mass": 0.03}
RATES_HZ = (500.0, 1000.0, 2000.0)
NOISE_A = 0.1
SEED0 = 9000
TOE_NOISE_M = 1e-4      # the toe B sensor of the one case that has it
DEGRADED_STEP_A, DEGRADED_SPIKE_A = 0.05, 500.0     # a coarser logger: its current's resolution, one bad sample
FAULT_CASES = (   # (name, class, structure, changes, voltage, signals beside the current)
    ("obstruction 6 mm", "obstruction", None, {"obstruction_gap": 0.006}, 120.0, ()),
    ("obstruction 9 mm", "obstruction", None, {"obstruction_gap": 0.009}, 120.0, ()),
    ("dry chairs mu 0.35", "chair_friction", None, {"mu": 0.35}, 120.0, ()),
    ("dry chairs mu 0.45", "chair_friction", None, {"mu": 0.45}, 120.0, ()),
    ("toe bar lost", "stretcher_bar", Structure(bars=(15,)), {}, 120.0, ()),
    ("toe bar lost, toe B measured", "stretcher_bar", Structure(bars=(15,)), {}, 120.0, ("toe_b",)),
    ("weak supply 100 V", "supply", None, {}, 100.0, ()),
    ("weak supply 90 V", "supply", None, {}, 90.0, ()),
    ("stiff blades E 3.0e11", "blade_stiffness", None, {"E": 3.0e11}, 120.0, ()),
    # outside the library (the right answer is "unexplained"): a winding fault, a drag on the rotor, weakened
    # magnets, a dragging motor bearing
    ("winding R_m x1.5", "unexplained", None, {"R_m": 1.5 * DEFAULTS.R_m}, 120.0, ()),
    ("rotor drag J_m x3", "unexplained", None, {"J_m": 3.0 * DEFAULTS.J_m}, 120.0, ()),
    ("magnets K_t, K_e x0.85", "unexplained", None, {"K_t": 0.85 * DEFAULTS.K_t, "K_e": 0.85 * DEFAULTS.K_e},
     120.0, ()),
    ("bearing D_m x3", "unexplained", None, {"D_m": 3.0 * DEFAULTS.D_m}, 120.0, ()),
)


OBSERVED = (   # (name, class, structure, changes): the faults whose evidence the current carries is measured
    ("toe bar lost", "stretcher_bar", Structure(bars=(15,)), {}),
    ("back bar lost", "stretcher_bar", Structure(bars=(20,)), {}),
    ("dry chairs mu 0.35", "chair_friction", None, {"mu": 0.35}),
    ("dry chairs mu 0.45", "chair_friction", None, {"mu": 0.45}),
)


def perturbed(base, rng):
    return base.replace(**{k: getattr(base, k) * (1 + sd * rng.standard_normal()) for k, sd in PERTURBED.items()})


def throw(model, params, voltage, rate, rng, t_end, extra=()):
    """(recording: supply, noisy current and any ``extra`` toes with TOE_NOISE_M, simulation result)."""
    res = simulate(model, voltage=voltage, t_step=0.3, t_end=t_end, dt=1.0 / rate, params=params)
    n = len(res.t)
    signals = {"supply_voltage": np.array(res["supply_voltage"], dtype=float),
               "current": np.array(res["current"], dtype=float) + rng.normal(0.0, NOISE_A, n)}
    signals.update({name: np.array(res[name], dtype=float) + rng.normal(0.0, TOE_NOISE_M, n) for name in extra})
    return Recording(np.array(res.t), signals, {name: res.units[name] for name in signals}, "bench"), res


class Linearised:
    """The full model's throw at the defaults and its first-order sensitivities to PERTURBED (one
    standard deviation each), per sampling rate: what the current says about the constants."""

    def __init__(self, model):
        self.model, self.runs = model, {}

    def at(self, rate):
        if rate not in self.runs:
            m = self.model
            base = simulate(m, voltage=120.0, t_step=0.3, t_end=4.5, dt=1.0 / rate)
            cols = {name: [] for name in ("current", "toe_a", "toe_b")}
            for k, sd in PERTURBED.items():
                res = simulate(m, voltage=120.0, t_step=0.3, t_end=4.5, dt=1.0 / rate,
                               params=m.params.replace(**{k: getattr(m.params, k) * (1 + sd)}))
                for name, col in cols.items():
                    col.append(np.asarray(res[name]) - np.asarray(base[name]))
            self.runs[rate] = (base, {name: np.array(col).T for name, col in cols.items()})
        return self.runs[rate]

    def travel(self, rate, other):
        """Samples from switch-on to the earlier detection of the nominal throw and ``other``."""
        base, _ = self.at(rate)
        end = min(t for t in (base.events.detected_at, other.events.detected_at, base.t[-1]) if t is not None)
        return (base.t >= base.events.switched_on_at) & (base.t <= end)

    def evidence(self, rate, other):
        """(RMS and largest current difference (A) of ``other`` from the nominal throw in travel, the
        log-likelihood ratio of one throw with the constants known, with them all marginalised, and
        with the chair friction alone marginalised: a calibrated machine, whose mu the weather moves)."""
        base, sens = self.at(rate)
        w = self.travel(rate, other)
        d = (np.asarray(other["current"]) - np.asarray(base["current"]))[w]
        S = sens["current"][w]

        def marginalised(S):
            small = NOISE_A**2 * np.eye(S.shape[1]) + S.T @ S          # Woodbury: (s^2 I + S S')^-1
            return float(0.5 * (d @ d - d @ S @ np.linalg.solve(small, S.T @ d)) / NOISE_A**2)
        known = 0.5 * d @ d / NOISE_A**2
        mu = list(PERTURBED).index("mu")
        return (float(np.sqrt(np.mean(d**2))), float(np.max(np.abs(d))), float(known), marginalised(S),
                marginalised(S[:, mu:mu + 1]))

    def recording_evidence(self, rate, rec, other, until):
        """The log-likelihood ratio of ``rec``'s current between the throw ``other`` (a fault at a known
        severity, the defaults otherwise) and the nominal one, the constants marginalised over PERTURBED
        (first order), from switch-on to the earlier detection or ``until``: what this recording carries."""
        base, sens = self.at(rate)
        w = self.travel(rate, other) & (base.t <= until)
        y = np.asarray(rec["current"])[: len(base.t)][w]
        S = sens["current"][w]
        small = NOISE_A**2 * np.eye(S.shape[1]) + S.T @ S

        def quad(r):
            return (r @ r - r @ S @ np.linalg.solve(small, S.T @ r)) / NOISE_A**2
        return 0.5 * float(quad(y - np.asarray(base["current"])[w]) - quad(y - np.asarray(other["current"])[w]))

    def best_estimate(self, rate, rec, res):
        """The first-order Bayes estimate of the constants (in prior standard deviations) from the
        recorded current over travel; the toes it gives against the truth: (RMS error (m), 2-sigma coverage)."""
        base, sens = self.at(rate)
        w = self.travel(rate, res)
        y = (np.asarray(rec["current"]) - np.asarray(base["current"]))[w]
        S = sens["current"][w]
        post = np.linalg.inv(np.eye(S.shape[1]) + S.T @ S / NOISE_A**2)
        z = post @ S.T @ y / NOISE_A**2
        rms, cover = [], []
        for b in ("toe_a", "toe_b"):
            T = sens[b][w]
            err = np.asarray(base[b])[w] + T @ z - np.asarray(res[b])[w]
            sd = np.sqrt(np.einsum("ij,jk,ik->i", T, post, T))
            rms.append(float(np.sqrt(np.mean(err**2))))
            cover.append(np.abs(err) <= 2 * sd)
        return max(rms), float(np.mean(cover))


def observability(lin, model, bank):
    """The evidence each OBSERVED fault leaves in the current, per rate, and what the alarm needs."""
    a = bank.settings.alarm_probability
    prior = {c: sum(bank.prior[k] for k, h in enumerate(bank.members) if h.label == c) for c in bank.classes}
    rows = []
    for name, label, structure, changes in OBSERVED:
        plant = structure.build(model.params) if structure else model
        for rate in RATES_HZ:
            res = simulate(plant, voltage=120.0, t_step=0.3, t_end=4.5, dt=1.0 / rate,
                           params=model.params.replace(**changes))
            rms, peak, known, unknown, mu_unknown = lin.evidence(rate, res)
            rows.append({"case": name, "class": label, "rate_hz": rate, "current_rms_mA": 1e3 * rms,
                         "current_max_mA": 1e3 * peak, "evidence_known_nats": known, "evidence_nats": unknown,
                         "evidence_mu_unknown_nats": mu_unknown,
                         "needed_nats": float(np.log(a / (1 - a)) + np.log(prior["healthy"] / prior[label]))})
            print(f"  observability {name} {rate:g} Hz: {rows[-1]}", file=sys.stderr)
    return rows


def degraded(rec, travel, rng):
    """The recording as a worse logger gives it: the current rounded to DEGRADED_STEP_A, and one
    sample in travel read as DEGRADED_SPIKE_A (a spike, a flipped bit)."""
    current = np.round(rec["current"] / DEGRADED_STEP_A) * DEGRADED_STEP_A
    current[rng.choice(np.flatnonzero(travel))] = DEGRADED_SPIKE_A
    return Recording(rec.t, {**rec.signals, "current": current}, rec.units, f"{rec.source} degraded")


def healthy_runs(monitor, model, n, rng, lin):
    rows, times = [], []
    for k in range(n):
        rate = RATES_HZ[k % len(RATES_HZ)]
        params = perturbed(model.params, rng)
        rec, res = throw(model, params, 120.0, rate, rng, 4.5)
        out = monitor.replay(rec)
        ev = res.events
        travel = (res.t >= ev.switched_on_at) & (res.t <= (ev.detected_at or res.t[-1]))
        err = {b: out[b] - res[b] for b in ("toe_a", "toe_b")}
        cover = np.mean([np.abs(err[b][travel]) <= 2 * out[f"{b}_sd"][travel] for b in ("toe_a", "toe_b")])
        band = np.median(np.r_[out["toe_a_sd"][travel], out["toe_b_sd"][travel]])
        load_err = (out["load"] - res["actuator_force"])[travel]
        best_rms, best_cover = lin.best_estimate(rate, rec, res)
        bad = monitor.replay(degraded(rec, travel, np.random.default_rng(SEED0 + 500 + k)))   # main stream untouched
        bad_err = max(float(np.sqrt(np.mean((bad[b] - res[b])[travel] ** 2))) for b in ("toe_a", "toe_b"))
        rows.append({"rate_hz": rate, "toe_a_rms_mm": 1e3 * float(np.sqrt(np.mean(err["toe_a"][travel] ** 2))),
                     "toe_b_rms_mm": 1e3 * float(np.sqrt(np.mean(err["toe_b"][travel] ** 2))),
                     "coverage_2sd": float(cover), "toe_sd_median_mm": 1e3 * float(band),
                     "load_rms_N": float(np.sqrt(np.mean(load_err**2))),
                     "load_true_rms_N": float(np.sqrt(np.mean(res["actuator_force"][travel] ** 2))),
                     "load_coverage_2sd": float(np.mean(np.abs(load_err) <= 2 * out["load_sd"][travel])),
                     "load_sd_median_N": float(np.median(out["load_sd"][travel])),
                     "alarm_at_s": out["alarm_at_s"], "alarm_fault": out["alarm_fault"],
                     "p_healthy_end": float(out["p_healthy"][-1]),
                     "best_rms_mm": 1e3 * best_rms, "best_coverage_2sd": best_cover,
                     "degraded": {"toe_rms_mm": 1e3 * bad_err, "alarm_fault": bad["alarm_fault"],
                                  "outliers": int(np.sum(bad["outlier"] > 0.5)),
                                  "outliers_clean": int(np.sum(out["outlier"] > 0.5))},
                     "params": {k: getattr(params, k) for k in PERTURBED}})
        times.append((out["per_sample_s"], out["wall_s"]))
        print(f"  healthy {k}: {rows[-1]['toe_a_rms_mm']:.2f} mm, cover {cover:.3f}, alarm {out['alarm_fault']}",
              file=sys.stderr)
    return rows, times


def fault_runs(monitors, model, repeats, rng, lin):
    """monitors: {signals beside the current: Monitor}; a dry-chair row has the evidence its recording
    carries (Linearised.recording_evidence, the severity known) up to the motor's cut-off."""
    rows, times = [], []
    for c, (name, label, structure, changes, voltage, extra) in enumerate(FAULT_CASES):
        plant = structure.build(model.params) if structure else model
        for r in range(repeats):
            rate = RATES_HZ[(c + r) % len(RATES_HZ)]
            params = perturbed(model.params, rng).replace(**changes)
            rec, res = throw(plant, params, voltage, rate, rng, 11.0 if label == "obstruction" else 5.0, extra)
            out = monitors[extra].replay(rec)
            ev = res.events
            onset = ev.obstruction_contact_at if label == "obstruction" else ev.switched_on_at
            at = out["alarm_at_s"]
            evidence = None
            if label == "chair_friction":
                nominal = simulate(model, voltage=120.0, t_step=0.3, t_end=4.5, dt=1.0 / rate,
                                   params=model.params.replace(**changes))
                evidence = lin.recording_evidence(rate, rec, nominal, ev.motor_off_at)
            rows.append({"evidence_nats": evidence, "case": name, "class": label, "rate_hz": rate, "alarm_at_s": at,
                         "alarm_fault": out["alarm_fault"],
                         "onset_s": onset, "motor_off_s": ev.motor_off_at, "off_reason": ev.off_reason,
                         "right_class": out["alarm_fault"] == label,
                         "before_cutoff": at is not None and ev.motor_off_at is not None and at < ev.motor_off_at,
                         "latency_s": None if at is None or onset is None else at - onset})
            if not extra:
                times.append((out["per_sample_s"], out["wall_s"]))
            print(f"  {name}: alarm {out['alarm_fault']} at {at}, onset {onset}, off {ev.motor_off_at}",
                  file=sys.stderr)
    return rows, times


def reductions(model):
    variants = {"default, normal": (model, "normal"), "default, reverse": (model, "reverse"),
                "toe bar lost": (Structure(bars=(15,)).build(model.params), "normal"),
                "rigid bars": (SwitchModel(model.params, bars=(StretcherBar(20, True), StretcherBar(15, True))),
                               "normal"),
                "two drives": (SwitchModel(model.params, actuators=(Actuator("A", 20), Actuator("B", 20))), "normal")}
    out = {}
    for name, (m, d) in variants.items():
        out[name] = reduction_error(m, ReducedSwitch(m, d))
        print(f"  reduction {name}: {out[name]}", file=sys.stderr)
    return out


def estimator_costs(monitor, rec):
    """The per-sample time of the virtual machine on one recording, and the time of one model
    evaluation (what an unscented filter needs 2n+1 of per filter and sample)."""
    vm = Monitor(monitor.bank.model, monitor.bank.direction, compiled=False)
    t0 = time.perf_counter()
    out = vm.replay(Recording(rec.t[:400], {k: v[:400] for k, v in rec.signals.items()}, rec.units, "vm"))
    vm_s = np.median(out["per_sample_s"])
    f = monitor.bank.filters[0]
    fun = ca.Function("f", [f.reduced.x, f.reduced.V], [ca.substitute(f.reduced.f, f.reduced.p, ca.DM(f.p_values))])
    ekf, model, n = f.predict.n_instructions() + f.update.n_instructions(), fun.n_instructions(), f.nz
    # an unscented step: 2n + 1 model evaluations, the Cholesky factor, the sigma points' covariance
    ukf = (2 * n + 1) * model + n**3 // 3 + 2 * (2 * n + 1) * n * n
    return {"vm_per_sample_us_median": 1e6 * float(vm_s), "filters": len(monitor.bank.filters), "filter_states": n,
            "ekf_instructions": ekf, "model_instructions": model, "ukf_instructions_estimate": ukf,
            "vm_wall_s": time.perf_counter() - t0}


DRIVER = r"""
#define _POSIX_C_SOURCE 199309L
#include <stdio.h>
#include <stdlib.h>
#include <time.h>
#include "switch_monitor.h"
/* reads rows "t V current" from stdin, prints each step's time in ns */
int main(void) {
    double t, v, y[1], mask[1] = {1.0}, out[SWITCH_MONITOR_N_OUT];
    int first = 1;
    struct timespec a, b;
    while (scanf("%lf %lf %lf", &t, &v, &y[0]) == 3) {
        if (first) { switch_monitor_reset(t); first = 0; }
        clock_gettime(CLOCK_THREAD_CPUTIME_ID, &a);
        if (switch_monitor_step(t, v, y, mask, out)) return 1;
        clock_gettime(CLOCK_THREAD_CPUTIME_ID, &b);
        printf("%ld\n", (long)((b.tv_sec - a.tv_sec) * 1000000000L + (b.tv_nsec - a.tv_nsec)));
    }
    return 0;
}
"""


def c_timing(monitor, rec) -> dict:
    """The exported C step (export-controller monitor) alone: CPU time per step on one recording."""
    import subprocess
    import tempfile

    from switch_casadi.monitor.export import C_FLAGS, export_monitor
    with tempfile.TemporaryDirectory() as tmp:
        exported = export_monitor(monitor.bank, tmp)
        driver = Path(tmp) / "driver.c"
        driver.write_text(DRIVER)
        exe = Path(tmp) / "driver"
        subprocess.run(["cc", *C_FLAGS, "-o", str(exe), str(driver), str(exported.files["api_source"]),
                        str(exported.files["eval_source"]), "-lm"], check=True, capture_output=True)
        rows = "\n".join(f"{t:.12g} {v:.12g} {i:.12g}" for t, v, i in zip(rec.t, rec["supply_voltage"], rec["current"],
                                                                   strict=True))
        ns = np.array(subprocess.run([str(exe)], input=rows, capture_output=True, text=True, check=True).stdout.split(),
                      dtype=float)
    return {"c_step_us_median": float(np.median(ns)) / 1e3, "c_step_us_max": float(np.max(ns)) / 1e3}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--healthy", type=int, default=40, help="healthy recordings (default 40)")
    ap.add_argument("--faults", type=int, default=2, help="recordings per fault case")
    ap.add_argument("--out", default=str(RESULTS))
    args = ap.parse_args(argv)
    settings = {"healthy": args.healthy, "faults_per_case": args.faults, "rates_hz": RATES_HZ, "noise_A": NOISE_A,
                "perturbed_sd": PERTURBED, "seed0": SEED0, "elements": 20, "signals": ["supply_voltage", "current"]}
    prov = provenance(settings)   # the code measured: taken before the run
    rng = np.random.default_rng(SEED0)
    model = SwitchModel()
    t0 = time.perf_counter()
    monitor = Monitor(model, "normal")
    build_s = time.perf_counter() - t0
    lin = Linearised(model)
    healthy, times = healthy_runs(monitor, model, args.healthy, rng, lin)
    with_toe = Monitor(model, "normal", signals=("current", "toe_b"))
    faults, fault_times = fault_runs({(): monitor, ("toe_b",): with_toe}, model, args.faults, rng, lin)
    allt = np.concatenate([cpu for cpu, _ in times + fault_times]) * 1e6
    wall = np.concatenate([w for _, w in times + fault_times]) * 1e6
    rec, _ = throw(model, model.params, 120.0, 1000.0, rng, 1.0)
    costs = estimator_costs(monitor, rec)
    costs.update(c_timing(monitor, throw(model, model.params, 120.0, 1000.0, rng, 4.5)[0]))
    costs["ukf_per_sample_us_estimate"] = float(np.median(allt)) * costs["ukf_instructions_estimate"] / costs[
        "ekf_instructions"]
    results = {"provenance": prov, "build_s": build_s, "healthy": healthy, "faults": faults,
               "timing": {"per_sample_us_median": float(np.median(allt)),
                          "per_sample_us_p99": float(np.percentile(allt, 99)),
                          "per_sample_us_max": float(np.max(allt)), "samples": len(allt),
                          "wall_us_median": float(np.median(wall)), "wall_us_max": float(np.max(wall)), **costs},
               "observability": observability(lin, model, monitor.bank),
               "ambiguous": {"current": list(monitor.bank.ambiguous), "current, toe_b": list(with_toe.bank.ambiguous)},
               "separability_nats": {"current": monitor.bank.evidence, "current, toe_b": with_toe.bank.evidence},
               "reduction": reductions(model)}
    write_results(args.out, results)
    for name, table in markdown_tables(results).items():
        print(f"\n## {name}\n\n{table}")
    return 0


def _load(results):
    if results is None:
        import json
        results = json.loads(RESULTS.read_text())
    return results


def markdown_tables(results: dict | None = None) -> dict[str, str]:
    """The stored results as Markdown tables (healthy accuracy, fault alarms, timing, reduction)."""
    r = _load(results)
    prov = provenance_line(r["provenance"])
    h = r["healthy"]

    def stats(rms, cover):
        return (f"{np.sqrt(np.mean(np.square(rms))):.2f} / {np.median(rms):.2f} / {max(rms):.2f} "
                f"| {np.mean(cover):.3f} / {np.median(cover):.3f} / {min(cover):.3f}")

    rms = [max(row["toe_a_rms_mm"], row["toe_b_rms_mm"]) for row in h]
    alarms = sum(row["alarm_at_s"] is not None for row in h)
    worst = int(np.argmax(rms))
    band = np.median([row["toe_sd_median_mm"] for row in h])
    bad_rms = [row["degraded"]["toe_rms_mm"] for row in h]
    bad_alarms = sum(row["degraded"]["alarm_fault"] is not None for row in h)
    bad_out = [row["degraded"]["outliers"] for row in h]
    load_rms = np.sqrt(np.mean([row["load_rms_N"] ** 2 for row in h]))
    load_true = np.sqrt(np.mean([row["load_true_rms_N"] ** 2 for row in h]))
    load_cover = np.mean([row["load_coverage_2sd"] for row in h])
    load_cover_min = min(row["load_coverage_2sd"] for row in h)
    load_sd = np.median([row["load_sd_median_N"] for row in h])
    healthy = ("| estimate | toe RMS error in travel, mm (all / median / worst) "
               "| 2-sigma coverage (all / median / worst) | toe standard deviation in travel, mm (median) "
               "| recordings with an alarm |\n|---|---|---|---|---|\n"
               f"| the monitor, {len(h)} recordings | {stats(rms, [row['coverage_2sd'] for row in h])} "
               f"| {band:.2f} | {alarms} |\n"
               f"| first-order Bayes estimate from the current, the same recordings "
               f"| {stats([row['best_rms_mm'] for row in h], [row['best_coverage_2sd'] for row in h])} | | |\n"
               f"| the monitor, the same recordings degraded (current in {DEGRADED_STEP_A:g} A steps, one sample "
               f"{DEGRADED_SPIKE_A:g} A) | {np.sqrt(np.mean(np.square(bad_rms))):.2f} / {np.median(bad_rms):.2f} / "
               f"{max(bad_rms):.2f} | | | {bad_alarms} |\n\n"
               f"*The load (actuator force) in travel: RMS error {load_rms:.0f} N pooled, against the force's own "
               f"RMS of {load_true:.0f} N; its standard deviation {load_sd:.0f} N (median); 2-sigma coverage "
               f"{load_cover:.3f} pooled, {load_cover_min:.3f} on the worst recording.* "
               f"*Degraded: samples set aside as outliers per recording {min(bad_out)}-{max(bad_out)} "
               f"({max(row['degraded']['outliers_clean'] for row in h)} at most in the recordings as they were).* "
               "*All: the recordings pooled (each weighted alike); a recording's error is the larger of its two toes'. "
               "First-order Bayes estimate: the constants estimated from the whole throw's current, linearised "
               "about the defaults, under the recordings' own prior (a reference computed from the full model alone). "
               f"The monitor's worst recording ({h[worst]['rate_hz']:g} Hz): "
               f"{rms[worst]:.2f} mm, coverage {h[worst]['coverage_2sd']:.3f}; the reference on it: "
               f"{h[worst]['best_rms_mm']:.2f} mm, coverage {h[worst]['best_coverage_2sd']:.3f}.*\n\n{prov}")
    lines = ["| fault | rate, Hz | alarm class | alarm at, s | onset, s | latency, ms | motor off, s "
             "| right class before cut-off | evidence in the recording, nats |",
             "|---|---|---|---|---|---|---|---|---|"]
    for row in r["faults"]:
        lat = "-" if row["latency_s"] is None else f"{1e3 * row['latency_s']:.0f}"
        at = "-" if row["alarm_at_s"] is None else f"{row['alarm_at_s']:.3f}"
        off = "-" if row["motor_off_s"] is None else f"{row['motor_off_s']:.3f}"
        onset = "-" if row["onset_s"] is None else f"{row['onset_s']:.3f}"
        nats = "-" if row.get("evidence_nats") is None else f"{row['evidence_nats']:.1f}"
        lines.append(f"| {row['case']} | {row['rate_hz']:g} | {row['alarm_fault'] or 'none'} | {at} | {onset} | {lat} "
                     f"| {off} | {'yes' if row['before_cutoff'] and row['right_class'] else 'no'} | {nats} |")
    needed = {row["class"]: row["needed_nats"] for row in r["observability"]}
    faults = ("\n".join(lines) + "\n\n*Evidence in the recording (dry chairs): the log-likelihood ratio of its "
              "current up to the cut-off between the fault at its severity and healthy, the constants marginalised "
              "over the recordings' own spread, to first order (the full model alone, none of the monitor's code); "
              f"the alarm needs {needed['chair_friction']:.1f} nats.*\n\n{prov}")
    t = r["timing"]
    timing = ("| step | CPU per sample, us (median) | p99 | max |\n|---|---|---|---|\n"
              f"| compiled C, {t['filters']} filters of {t['filter_states']} states | {t['per_sample_us_median']:.0f} "
              f"| {t['per_sample_us_p99']:.0f} | {t['per_sample_us_max']:.0f} |\n"
              f"| same, wall clock (shared machine) | {t['wall_us_median']:.0f} | | {t['wall_us_max']:.0f} |\n"
              f"| the exported C step alone (cc -O2) | {t['c_step_us_median']:.0f} | | {t['c_step_us_max']:.0f} |\n"
              f"| CasADi virtual machine | {t['vm_per_sample_us_median']:.0f} | | |\n"
              f"| unscented filter instead (estimate: {t['ukf_instructions_estimate']} instructions per filter "
              f"against the EKF's {t['ekf_instructions']}) | {t['ukf_per_sample_us_estimate']:.0f} | | |\n\n{prov}")
    lines = ["| switch | states (full / reduced) | toe A error, mm | toe B error, mm | current RMS / max error, A "
             "| detection, full / reduced, s |", "|---|---|---|---|---|---|"]
    for name, e in r["reduction"].items():
        det = " / ".join("-" if v is None else f"{v:.3f}" for v in (e["detected_full_s"], e["detected_reduced_s"]))
        lines.append(f"| {name} | {e['states_full']} / {e['states_reduced']} | {1e3 * e['toe_a_max_error_m']:.3f} "
                     f"| {1e3 * e['toe_b_max_error_m']:.3f} "
                     f"| {e['current_rms_error_A']:.3f} / {e['current_max_error_A']:.3f} "
                     f"| {det} |")
    reduction = "\n".join(lines) + f"\n\n{prov}"
    lines = ["| fault | rate, Hz | current difference in travel, RMS / max, mA | evidence of one throw, "
             "constants known, nats | the same, only μ unknown (a calibrated machine), nats "
             "| the same, constants unknown, nats | the alarm needs, nats |",
             "|---|---|---|---|---|---|---|"]
    for row in r["observability"]:
        lines.append(f"| {row['case']} | {row['rate_hz']:g} "
                     f"| {row['current_rms_mA']:.1f} / {row['current_max_mA']:.1f} "
                     f"| {row['evidence_known_nats']:.2f} | {row['evidence_mu_unknown_nats']:.2f} "
                     f"| {row['evidence_nats']:.2f} | {row['needed_nats']:.1f} |")
    amb = r["ambiguous"]
    observability = ("\n".join(lines) + "\n\n*Ambiguous with healthy for the monitor (its own reckoning, "
                     "separability.py): from the current alone " + (", ".join(amb["current"]) or "none")
                     + "; with toe B measured " + (", ".join(amb["current, toe_b"]) or "none") + f".*\n\n{prov}")
    return {"healthy": healthy, "faults": faults, "timing": timing, "reduction": reduction,
            "observability": observability}


if __name__ == "__main__":
    sys.exit(main())

