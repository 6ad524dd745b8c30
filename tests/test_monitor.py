"""The online monitor: its reduced model against the full one, the bank's probabilities, alarms and bad input."""

import math

import numpy as np
import pytest

from switch_casadi import SwitchModel
from switch_casadi.errors import ParameterError
from switch_casadi.monitor import BankSettings, Monitor, NoiseSettings, ReducedSwitch, reduction_error
from switch_casadi.monitor.hypotheses import OFF_FILE, SHARED, Hypothesis, hypotheses
from switch_casadi.monitor.reduced import coarse_elements, static_shapes
from switch_casadi.recording import Recording
from switch_casadi.simulate import simulate


@pytest.fixture(scope="module")
def model():
    return SwitchModel(n_elements=8, bars=None)


def _recording(model, params=None, voltage=120.0, rate=250.0, t_end=1.2, seed=11):
    res = simulate(model, voltage=voltage, t_step=0.1, t_end=t_end, dt=1.0 / rate, params=params)
    rng = np.random.default_rng(seed)
    current = np.array(res["current"]) + rng.normal(0.0, 0.1, len(res.t))
    rec = Recording(np.array(res.t), {"supply_voltage": np.array(res["supply_voltage"]), "current": current},
                    {"supply_voltage": "V", "current": "A"}, "test")
    return rec, res


@pytest.fixture(scope="module")
def small_monitor(model):
    """Healthy, one obstruction and the shared supply and lock hypotheses, in the virtual machine."""
    bank = [Hypothesis("healthy", "healthy"), Hypothesis("obstruction", "stone 7 mm", {"obstruction_gap": 0.007})]
    return Monitor(model, "normal", compiled=False, bank=bank)


def test_static_shapes_are_mass_orthonormal_and_span_the_toe_loads(model):
    import casadi as ca
    phi = static_shapes(model)
    M = np.array(ca.Function("M", [model.p], [model._M])(model.parameter_vector()))
    K = np.array(ca.Function("K", [model.p], [model._K])(model.parameter_vector()))
    np.testing.assert_allclose(phi.T @ M @ phi, np.eye(phi.shape[1]), atol=1e-10)
    for bar in model.mesh.bars:                    # the bars as links, by a stiff penalty spring
        d = np.zeros(model.mesh.n_dofs)
        d[model.mesh.dof("A", bar.node)], d[model.mesh.dof("B", bar.node)] = 1.0, -1.0
        K = K + 1e13 * np.outer(d, d)
    for blade in ("A", "B"):                       # the static deflection under a toe load lies in the span
        toe = np.zeros(model.mesh.n_dofs)
        toe[model.mesh.dof(blade, model.n_elements)] = 1.0
        w = np.linalg.solve(K, toe)
        coeff = np.linalg.lstsq(phi, w, rcond=None)[0]
        np.testing.assert_allclose(phi @ coeff, w, rtol=1e-6, atol=1e-6 * np.abs(w).max())
    assert phi.shape[1] == 1                       # both toes tied by the toe bar: one shape


def test_coarse_mesh_keeps_every_drive_and_bar_node():
    assert coarse_elements(SwitchModel(n_elements=20)) == 4          # bars at 20 and 15: nodes 4 and 3 of 4
    assert coarse_elements(SwitchModel(n_elements=8, bars=None)) == 4  # bars at 8 and 6
    assert coarse_elements(SwitchModel(n_elements=7, bars=None)) == 7  # bar at 5 of 7: no coarser mesh has it


def test_reduced_model_follows_the_full_throw(model):
    err = reduction_error(model, ReducedSwitch(model), t_end=4.0, rate=1000.0)
    assert err["states_reduced"] < err["states_full"] / 5
    assert err["toe_a_max_error_m"] < 2e-4 and err["toe_b_max_error_m"] < 2e-4
    assert err["current_rms_error_A"] < 0.05
    assert abs(err["detected_reduced_s"] - err["detected_full_s"]) < 0.01


def test_reduced_model_of_a_reverse_throw_starts_at_the_normal_end(model):
    red = ReducedSwitch(model, "reverse")
    y = np.asarray(red.output_function()(red.start_state(), 0.0)).ravel()
    assert y[1] == pytest.approx(model.params.stroke, abs=1e-4)      # toe A on its rail


def test_bank_for_the_default_switch_covers_every_class():
    m = SwitchModel(n_elements=8)
    labels = {h.label for h in hypotheses(m)} | set(SHARED)
    assert labels == {"healthy", "chair_friction", "obstruction", "stretcher_bar", "lock", "supply", "blade_stiffness",
                      "unexplained"}


def test_a_class_the_current_cannot_separate_is_ambiguous():
    from switch_casadi.monitor import FilterBank
    from switch_casadi.studies.faults import Structure
    m = SwitchModel(n_elements=8)                       # bars at the toe (node 8) and node 6
    small = [h for h in hypotheses(m) if h.label in ("healthy", "stretcher_bar", "obstruction")]
    bank = FilterBank(m, bank=small)
    assert bank.ambiguous == ("stretcher_bar", "lock")
    assert bank.evidence["obstruction (gap tracked)"] > 15
    # the same evidence from the full model: the toe bar's loss moves the current by a few mA, and the
    # healthy machine's constants, unknown within the healthy filter's prior, take most of that up
    healthy = bank.filters[0]

    def current(model, **changes):
        res = simulate(model, voltage=120.0, t_step=0.3, t_end=4.0, dt=2e-3, params=m.params.replace(**changes))
        return res, np.asarray(res["current"])

    base, i0 = current(m)
    lost, i1 = current(Structure(bars=(6,), n_elements=8).build(m.params))
    travel = (base.t >= 0.3) & (base.t <= min(base.events.detected_at, lost.events.detected_at))
    S = np.array([current(m, **{n: getattr(m.params, n) * (1 + sd)})[1] - i0
                  for n, sd in zip(healthy.prior.names, healthy.prior.sd, strict=True)]).T[travel]
    d, r = (i1 - i0)[travel], bank.noise.variances()[0] / 4        # 2 kHz on a 500 Hz grid
    full = 0.5 * d @ np.linalg.solve(r * np.eye(len(d)) + S @ S.T, d)
    assert 0.1 < full < 1.0 and bank.evidence["bar at node 8 lost"] == pytest.approx(full, rel=0.5)
    assert 0.5 * d @ d / r > 2 * full                 # with the constants known it would carry more
    toe_b = ("current", "toe_b")
    assert "stretcher_bar" not in FilterBank(m, signals=toe_b, bank=small).ambiguous      # a toe sensor does
    fast = BankSettings(separation_rate_hz=1e6)
    assert "stretcher_bar" in FilterBank(m, settings=fast, bank=small).ambiguous          # at any rate
    fine = NoiseSettings(measurement=(1e-3, 1e-4, 1e-4, 1.0, 50.0), model_error=(0.0, 2e-4, 2e-4, 2.0, 100.0))
    assert "stretcher_bar" not in FilterBank(m, noise=fine, bank=small).ambiguous         # a current 100x finer does


def test_the_probabilities_hold_after_the_cut_off(small_monitor, model):
    """The braking after the cut-off moved a healthy throw's probabilities towards a fault (no alarm is
    decided there); they are now the motor-fed throw's evidence, and the toe is still tracked."""
    rec, res = _recording(model, t_end=4.0)
    out = small_monitor.replay(rec)
    after = res.t >= res.events.motor_off_at + 0.01
    assert after.sum() > 100 and np.ptp(out["p_healthy"][after]) == 0.0
    assert np.ptp(out["p_healthy"][(res.t > 0.2) & ~after]) > 0.0          # they moved while the motor was fed
    assert np.max(np.abs(out["toe_a"][after] - res["toe_a"][after])) < 2e-3


def test_healthy_throw_tracks_the_toe_with_no_alarm(small_monitor, model):
    rec, res = _recording(model)
    out = small_monitor.replay(rec)
    p = np.column_stack([out[f"p_{c}"] for c in small_monitor.classes])
    np.testing.assert_allclose(p.sum(axis=1), 1.0, atol=1e-9)
    assert out["alarm_at_s"] is None and out["p_healthy"][-1] > 0.6
    moving = res.t > 0.4
    err = out["toe_a"][moving] - res["toe_a"][moving]
    assert np.sqrt(np.mean(err**2)) < 2e-3
    assert np.mean(np.abs(err) <= 2 * out["toe_a_sd"][moving]) > 0.9


def test_weak_supply_is_flagged_soon_after_switch_on(small_monitor, model):
    rec, _ = _recording(model, voltage=90.0, t_end=0.6)
    out = small_monitor.replay(rec)
    assert out["alarm_fault"] == "supply"
    assert 0.1 < out["alarm_at_s"] < 0.1 + 0.1


@pytest.mark.parametrize("gap", [0.006, 0.009])
def test_obstruction_is_flagged_before_the_toe_would_reach_its_rail_and_its_gap_found(model, gap):
    stone = next(h for h in hypotheses(model) if h.label == "obstruction")    # one filter, the gap tracked
    assert stone.changes["obstruction_gap"] != gap
    monitor = Monitor(model, "normal", compiled=False, bank=[Hypothesis("healthy", "healthy"), stone])
    rec, res = _recording(model, model.params.replace(obstruction_gap=gap), t_end=4.5)
    out = monitor.replay(rec)
    assert out["alarm_fault"] == "obstruction"
    assert res.events.obstruction_contact_at < out["alarm_at_s"] < res.events.obstruction_contact_at + 0.6
    assert res.events.closed_at is None
    f, memory, at = monitor.bank.filters[1], monitor.memory, monitor.bank.layout.slices
    log_sd = np.sqrt(memory[at["P1"]][-1])                  # the gap is the last tracked entry: P's last element
    _, prior_sd = f.prior.log_moments()
    found = f.base[-1] * np.exp(memory[at["z1"]][-1])
    assert log_sd < prior_sd[-1] / 1.5                       # learnt from the stall: known to the toe's accuracy
    assert abs(np.log(found / gap)) < 2 * log_sd            # and the stone within its band


def _replaced(rec, **signals) -> Recording:
    return Recording(rec.t, {**rec.signals, **signals}, rec.units, "changed")


def test_a_sample_no_hypothesis_explains_is_set_aside_as_a_missing_one_would_be(small_monitor, model):
    """One 500 A current sample on a healthy throw raised a chair-friction alarm: it is now an outlier,
    and the monitor goes on exactly as if that sample had no current."""
    rec, _ = _recording(model)
    k = len(rec.t) // 2
    spiked, missing = rec["current"].copy(), rec["current"].copy()
    spiked[k], missing[k] = 500.0, math.nan
    a, b = small_monitor.replay(_replaced(rec, current=spiked)), small_monitor.replay(_replaced(rec, current=missing))
    assert np.flatnonzero(a["outlier"]).tolist() == [k] and not np.any(b["outlier"])
    for name in ("toe_a", "toe_a_sd", "load", "p_healthy", "p_obstruction", "mu", "alarm"):
        np.testing.assert_array_equal(a[name], b[name])
    assert a["alarm_at_s"] is None


def test_a_run_of_outliers_is_taken_in_once_it_has_lasted_the_hold(small_monitor, model):
    """A machine the bank does not explain (here +20 A from 0.6 s on) is not set aside for ever: after
    outlier_hold_s its samples reach the filters and the probabilities."""
    rec, _ = _recording(model)
    start = int(np.searchsorted(rec.t, 0.6))
    shifted = rec["current"].copy()
    shifted[start:] += 20.0
    out = small_monitor.replay(_replaced(rec, current=shifted))
    hold = small_monitor.bank.settings.outlier_hold_s
    held = int(np.ceil(hold * 250.0 - 1e-9))                    # samples 4 ms apart until the run has lasted it
    assert out["outlier"][start - 1] == 0 and np.all(out["outlier"][start:start + held] == 1)
    assert out["outlier"][start + held] == 0                    # taken in


def test_the_unexplained_class_weighs_the_best_filter_widened(small_monitor):
    """ln L_u = max_i (ln L_i + (1 - 1/w^2) nis_i / 2) - n ln w, by hand: w = 4, two filters, one signal."""
    assert small_monitor.bank.settings.unexplained_width == 4.0
    value = small_monitor.bank._unexplained([-3.0, -5.0], [10.0, 2.0], 1.0)
    assert float(value) == pytest.approx(-3.0 + 15 / 16 * 5.0 - math.log(4.0), rel=1e-12)


@pytest.mark.parametrize("changes", [{"R_m": 1.5}, {"J_m": 3.0}])     # a winding fault, a drag on the rotor
def test_a_fault_outside_the_library_is_reported_unexplained(small_monitor, model, changes):
    params = model.params.replace(**{k: getattr(model.params, k) * f for k, f in changes.items()})
    rec, _ = _recording(model, params)
    out = small_monitor.replay(rec)
    assert out["alarm_fault"] == "unexplained" and 0.1 < out["alarm_at_s"] < 0.1 + 0.1   # within the inrush
    healthy = small_monitor.replay(_recording(model)[0])
    assert np.max(healthy["p_unexplained"]) <= small_monitor.bank.prior[-1] * (1 + 1e-9)  # never above its prior


def test_a_winding_fault_is_held_unexplained_with_its_resistance_found(model):
    """The filter of the drive's constants off their file keeps the weight a winding fault earns at the
    inrush (the catch-all alone gives it back once the healthy filter has learnt R_m), and finds R_m."""
    drive = next(h for h in hypotheses(model) if h.label == "unexplained")
    assert dict(zip(drive.prior.names, drive.prior.sd, strict=True))["R_m"] == OFF_FILE["R_m"]
    monitor = Monitor(model, "normal", compiled=False, bank=[Hypothesis("healthy", "healthy"), drive])
    rec, _ = _recording(model, model.params.replace(R_m=1.5 * model.params.R_m))
    out = monitor.replay(rec)
    fed = rec["supply_voltage"] > 36.0
    assert out["alarm_fault"] == "unexplained" and out["p_unexplained"][fed][-1] > 0.9
    assert out["R_m"][fed][-1] == pytest.approx(1.5 * model.params.R_m, rel=0.03)
    healthy = monitor.replay(_recording(model)[0])
    assert healthy["alarm_at_s"] is None and healthy["p_unexplained"][fed][-1] < 0.01


def test_a_recording_that_starts_with_the_supply_on_is_refused(small_monitor, model):
    """A recording begun mid-throw (the motor fed, the toe on its way) raised a chair-friction alarm: the
    filters start at rest, so the first sample must come before the switch-on."""
    rec, _ = _recording(model)
    late = rec.t >= 0.5
    with pytest.raises(ParameterError, match="pre-trigger"):
        small_monitor.replay(Recording(rec.t[late], {k: v[late] for k, v in rec.signals.items()}, rec.units, "r"))


def test_update_refuses_bad_samples(small_monitor):
    small_monitor.reset()
    with pytest.raises(ParameterError, match="before its switch-on"):
        small_monitor.update(0.0, 120.0, 0.3)                  # a throw's first sample with the motor fed
    est = small_monitor.update(0.0, 0.0, 0.0)
    assert sum(est.probabilities.values()) == pytest.approx(1.0)
    assert est.alarm is False and est.alarm_class is None
    with pytest.raises(ParameterError, match="increasing"):
        small_monitor.update(0.0, 0.0, 0.0)
    with pytest.raises(ParameterError, match="voltage = nan"):
        small_monitor.update(0.01, math.nan, 0.0)
    with pytest.raises(ParameterError, match="infinite"):
        small_monitor.update(0.01, 0.0, math.inf)
    with pytest.raises(ParameterError, match="toe_a"):
        small_monitor.update(0.01, 0.0, 0.0, toe_a=0.0)       # built for the current alone
    est = small_monitor.update(0.01, 0.0, math.nan)           # a missing current: a pure prediction
    assert math.isfinite(est.toe_a)


def test_settings_refuse_bad_values(model):
    with pytest.raises(ParameterError, match="alarm_probability"):
        BankSettings(alarm_probability=1.0)
    with pytest.raises(ParameterError, match=r"unexplained_width = 1\.0"):
        BankSettings(unexplained_width=1.0)
    with pytest.raises(ParameterError, match=r"prior_healthy \+ prior_unexplained"):
        BankSettings(prior_healthy=0.9, prior_unexplained=0.1)
    with pytest.raises(ParameterError, match="signals"):
        Monitor(model, compiled=False, bank=[Hypothesis("healthy", "healthy")], signals=("toe_a",))
    with pytest.raises(ParameterError, match="unknown classes"):
        Monitor(model, compiled=False, bank=[Hypothesis("healthy", "healthy"), Hypothesis("ice", "ice")])
    with pytest.raises(ParameterError, match="needs supply_voltage and current"):
        Monitor(model, compiled=False, bank=[Hypothesis("healthy", "healthy")]).replay(
            Recording(np.arange(3.0), {"current": np.zeros(3)}, {"current": "A"}, "r"))


@pytest.mark.slow
def test_compiled_step_matches_the_virtual_machine(model):
    bank = [Hypothesis("healthy", "healthy")]
    fast, slow = Monitor(model, compiled=True, bank=bank), Monitor(model, compiled=False, bank=bank)
    rec, _ = _recording(model, t_end=0.5)
    a, b = fast.replay(rec), slow.replay(rec)
    for name in ("toe_a", "toe_a_sd", "load", "p_healthy", "mu"):
        np.testing.assert_allclose(a[name], b[name], rtol=1e-9, atol=1e-12)


@pytest.mark.slow
def test_cli_replays_a_recording_and_writes_the_timeline(tmp_path, capsys, model):
    import json

    from switch_casadi.cli import main
    res = simulate(model, voltage=120.0, t_step=0.1, t_end=0.4, dt=1 / 200)
    rec = tmp_path / "rec.csv"
    res.to_csv(rec, signals=["supply_voltage", "current", "toe_a"])
    out = tmp_path / "timeline.csv"
    code = main(["monitor", str(rec), "--out", str(out), "--json", "--no-compile", "--elements", "8",
                 "--plot", str(tmp_path / "t.png")])
    assert code == 0
    info = json.loads(capsys.readouterr().out)
    assert info["alarm_at_s"] is None and info["alarm_fault"] is None and info["samples"] == len(res.t)
    assert info["ambiguous_with_healthy"] == ["stretcher_bar", "lock"]
    assert 0 < info["per_sample_us_median"] <= info["per_sample_us_max"]
    header = out.read_text().splitlines()[0].split(",")
    assert header[:6] == ["t [s]", "toe_a_est [m]", "toe_a_sd [m]", "toe_b_est [m]", "toe_b_sd [m]", "load_est [N]"]
    assert header[6:10] == ["mu_est [-]", "mu_sd [-]", "E_est [Pa]", "E_sd [Pa]"]
    assert header[16:20] == ["J_m_est [kg*m^2]", "J_m_sd [kg*m^2]", "alarm", "outlier"]
    assert {"p_healthy", "p_obstruction", "p_supply", "p_chair_friction", "p_unexplained"} <= set(header[20:])
    rows = np.loadtxt(out, delimiter=",", skiprows=1)
    np.testing.assert_allclose(rows[:, 20:].sum(axis=1), 1.0, atol=1e-6)
    assert info["outliers"] == 0 and not np.any(rows[:, 19])
    r_m = info["constants"]["R_m"]          # the machine at its file: R_m learnt from the inrush, no constant off
    assert r_m["estimate"] == pytest.approx(model.params.R_m, rel=0.01) and r_m["sd"] < 0.01 * model.params.R_m
    assert r_m["ratio_to_file"] == pytest.approx(r_m["estimate"] / model.params.R_m) and info["off_file"] == {}
    assert rows[-1, header.index("R_m_est [ohm]")] == pytest.approx(r_m["estimate"], rel=1e-8)
    assert (tmp_path / "t.png").stat().st_size > 0


def test_cli_names_the_constant_an_unexplained_throw_moved(tmp_path, capsys, model):
    import json

    from switch_casadi.cli import main
    res = simulate(model, voltage=120.0, t_step=0.1, t_end=0.6, dt=1 / 500,
                   params=model.params.replace(R_m=1.5 * model.params.R_m))
    rec = tmp_path / "rec.csv"
    res.to_csv(rec, signals=["supply_voltage", "current"])
    args = ["monitor", str(rec), "--out", str(tmp_path / "timeline.csv"), "--no-compile", "--elements", "8"]
    assert main([*args, "--json"]) == 0
    info = json.loads(capsys.readouterr().out)
    assert info["alarm_fault"] == "unexplained" and list(info["off_file"]) == ["R_m"]
    assert info["off_file"]["R_m"] == pytest.approx(1.5, rel=0.02)
    assert main(args) == 0
    assert "unexplained" in (text := capsys.readouterr().out) and "off the machine's file: R_m x" in text


def test_cli_refuses_a_recording_without_current(tmp_path, capsys):
    from switch_casadi.cli import main
    rec = tmp_path / "rec.csv"
    rec.write_text("t [s],supply_voltage [V]\n0,0\n0.01,120\n")
    assert main(["monitor", str(rec), "--out", str(tmp_path / "x.csv"), "--no-compile"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "current" in err[0]
