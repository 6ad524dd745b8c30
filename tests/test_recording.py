"""Reading throw recordings: CSV and Parquet, units to SI, bad files refused with the file, column and row."""

import math

import numpy as np
import pytest

from switch_casadi import ParameterError
from switch_casadi.recording import metadata_line, parse_columns, read_recording


def write(tmp_path, text, name="rec.csv"):
    path = tmp_path / name
    path.write_text(text)
    return path


def test_units_converted_to_si(tmp_path):
    path = write(tmp_path, "t [ms],toe_a [mm],current [mA],actuator_force [kN],toe_a_velocity [mm/s],"
                           "motor_speed [rpm],supply_voltage [V]\n"
                           "0,0,0,0,0,0,0\n"
                           "2.5,1.5,500,1.2,35,1500,120\n")
    rec = read_recording(path)
    np.testing.assert_array_equal(rec.t, [0.0, 2.5e-3])
    assert rec["toe_a"][1] == pytest.approx(1.5e-3, rel=1e-15)
    assert rec["current"][1] == pytest.approx(0.5, rel=1e-15)
    assert rec["actuator_force"][1] == pytest.approx(1200.0, rel=1e-15)
    assert rec["toe_a_velocity"][1] == pytest.approx(0.035, rel=1e-15)
    assert rec["motor_speed"][1] == pytest.approx(1500 * 2 * math.pi / 60, rel=1e-15)   # 157.08 rad/s
    assert rec["supply_voltage"][1] == 120.0
    assert rec.units == {"toe_a": "m", "current": "A", "actuator_force": "N", "toe_a_velocity": "m/s",
                         "motor_speed": "rad/s", "supply_voltage": "V"}
    assert rec.metadata["converted"]["toe_a"] == "mm -> m" and "supply_voltage" not in rec.metadata["converted"]
    assert rec.source == str(path) and rec["t"] is rec.t


def test_round_trip_of_to_csv(tmp_path):
    from switch_casadi import SwitchModel, simulate
    res = simulate(SwitchModel(n_elements=4), t_end=1.3)
    res.to_csv(tmp_path / "run.csv")
    rec = read_recording(tmp_path / "run.csv", required=("current", "supply_voltage", "toe_a"))
    np.testing.assert_allclose(rec.t, res.t, rtol=1e-9, atol=0)
    for name in ("toe_a", "current", "supply_voltage", "act0.x_nut"):
        np.testing.assert_allclose(rec[name], res[name], rtol=1e-9, atol=1e-300)
        assert rec.units[name] == res.units[name]


def test_irregular_sampling_gaps_and_missing_samples(tmp_path):
    path = write(tmp_path, "t [s],current [A],toe_a [mm]\n0,0,0\n0.001,1,\n0.0015,2,nan\n0.5,3,4\n\n0.7,,5\n")
    rec = read_recording(path, required=("current",))
    np.testing.assert_array_equal(rec.t, [0, 0.001, 0.0015, 0.5, 0.7])
    assert np.isnan(rec["toe_a"][[1, 2]]).all() and rec["toe_a"][4] == pytest.approx(5e-3)
    assert np.isnan(rec["current"][4])
    assert rec.metadata["nan_counts"] == {"toe_a": 2, "current": 1}
    assert rec.metadata["dt_max_s"] == pytest.approx(0.4985) and rec.metadata["rows"] == 5
    np.testing.assert_array_equal(rec.valid("current"), [True, True, True, True, False])


def test_metadata_line_and_comments(tmp_path):
    meta = {"voltage_profile": "120 V step at 1 s", "n_elements": np.int64(20), "rtol": 1e-6}
    path = write(tmp_path, metadata_line(meta) + "\n# logged on machine 7\nt [s],current [A]\n0,1\n1,2\n")
    rec = read_recording(path)
    assert rec.metadata["voltage_profile"] == "120 V step at 1 s" and rec.metadata["n_elements"] == 20
    assert rec.metadata["comments"] == ["logged on machine 7"]
    plain = read_recording(write(tmp_path, "time [s];current [A]\n0;1\n1;2\n", "plain.csv"))
    np.testing.assert_array_equal(plain["current"], [1, 2])
    assert "comments" not in plain.metadata and "voltage_profile" not in plain.metadata


@pytest.mark.parametrize("text,match", [
    ("t [s],current [A]\n0,1\n0.1,2\n0.1,3\n", r"column 't \[s\]', row 3 \(line 4\): time 0.1 s does not increase"),
    ("t [s],current [A]\n0,1\n0.2,2\n0.1,3\n", r"row 3 \(line 4\): time 0.1 s does not increase"),
    ("t [s],current [A]\n0,1\n,2\n", r"column 't \[s\]', row 2 \(line 3\): value nan is missing or not finite"),
    ("t [s],current [A]\n0,1\ninf,2\n", r"row 2 \(line 3\): value inf is missing or not finite"),
    ("t [s],current [A]\n0,1\n1,inf\n", r"column 'current \[A\]', row 2 \(line 3\): value inf is infinite"),
    ("t [s],current [furlong]\n0,1\n", r"column 'current \[furlong\]': unknown unit 'furlong'"),
    ("t [s],current\n0,1\n", r"column 'current' has no unit"),
    ("t [m],current [A]\n0,1\n", r"time must be in a unit of time"),
    ("current [A],toe_a [m]\n0,1\n", r"no time column"),
    ("t [s],current [A],current [mA]\n0,1,2\n", r"column 'current' appears twice"),
    ("t [s],current [A]\n0,1\n1,abc\n", r"column 'current \[A\]', row 2 \(line 3\): 'abc' is not a number"),
    ("t [s],current [A]\n0,1\n1\n", r"row 2 \(line 3\): 1 values for 2 columns"),
    ("t [s],current [A]\n", r"no data rows"),
    ("# only a comment\n", r"is empty \(no header line\)"),
    ("t [s],toe_a [m]\n0,1\n", r"required column 'current' is missing"),
    ("# switch-casadi: {oops\nt [s],current [A]\n0,1\n", r"line 1: metadata line is not valid JSON"),
])
def test_bad_csv_refused_naming_file_column_row(tmp_path, text, match):
    path = write(tmp_path, text)
    with pytest.raises(ParameterError, match=match) as info:
        read_recording(path, required=("current",))
    assert str(path) in str(info.value) and "\n" not in str(info.value)


def test_bad_paths(tmp_path):
    with pytest.raises(ParameterError, match="does not exist"):
        read_recording(tmp_path / "missing.csv")
    with pytest.raises(ParameterError, match="is not a regular file"):
        read_recording(tmp_path)
    with pytest.raises(ParameterError, match=r"unknown file type '\.xlsx'"):
        read_recording(write(tmp_path, "x", "rec.xlsx"))
    (tmp_path / "bin.csv").write_bytes(b"t [s]\n\xff\xfe\x00")
    with pytest.raises(ParameterError, match="is not a text"):
        read_recording(tmp_path / "bin.csv")


def test_parquet(tmp_path):
    pa = pytest.importorskip("pyarrow")
    pq = pytest.importorskip("pyarrow.parquet")
    table = pa.table({"t [ms]": [0.0, 1.0, 3.0], "current [A]": [0.5, None, 1.5], "toe_a [mm]": [0, 10, 20]})
    table = table.replace_schema_metadata({b"switch_casadi": b'{"machine": "HW2000"}'})
    pq.write_table(table, tmp_path / "rec.parquet")
    rec = read_recording(tmp_path / "rec.parquet", required=("current",))
    np.testing.assert_array_equal(rec.t, [0, 1e-3, 3e-3])
    np.testing.assert_allclose(rec["toe_a"], [0, 0.01, 0.02], rtol=1e-15)
    assert np.isnan(rec["current"][1]) and rec.metadata["nan_counts"] == {"current": 1}
    assert rec.metadata["machine"] == "HW2000"
    bad = pa.table({"t [s]": [0.0, 2.0, 1.0], "current [A]": [1.0, 2.0, 3.0]})
    pq.write_table(bad, tmp_path / "bad.parquet")
    with pytest.raises(ParameterError, match=r"bad.parquet: column 't \[s\]', row 3: time 1 s does not increase"):
        read_recording(tmp_path / "bad.parquet")
    pq.write_table(pa.table({"t [s]": [0.0], "current [A]": ["a"]}), tmp_path / "text.parquet")
    with pytest.raises(ParameterError, match="column 'current \\[A\\]' has type string"):
        read_recording(tmp_path / "text.parquet")
    data = (tmp_path / "rec.parquet").read_bytes()
    (tmp_path / "cut.parquet").write_bytes(data[: len(data) // 2])
    with pytest.raises(ParameterError, match=r"cut\.parquet is not a readable Parquet file"):
        read_recording(tmp_path / "cut.parquet")


def test_simulation_result_from_csv(tmp_path):
    from switch_casadi import SwitchModel, simulate
    from switch_casadi.result import SimulationResult
    res = simulate(SwitchModel(n_elements=4))
    res.to_csv(tmp_path / "plain.csv")
    res.to_csv(tmp_path / "meta.csv", metadata=True)
    assert (tmp_path / "plain.csv").read_text().startswith("t [s],toe_a [m]")    # any CSV reader takes it
    exact, plain = SimulationResult.from_csv(tmp_path / "meta.csv"), SimulationResult.from_csv(tmp_path / "plain.csv")
    assert exact.events == res.events and exact.metadata["rtol"] == res.metadata["rtol"]
    # found again from the signals by linear interpolation between the samples, where the simulation located them
    # on the integrator's solution: the switch-on and cut-off are samples; detection and closure lie between
    # samples, closure where the rail starts braking the toe within the next 1 ms sample (6 us off, measured)
    for name, within in (("switched_on_at", 1e-9), ("motor_off_at", 1e-9), ("detected_at", 1e-6), ("closed_at", 2e-5)):
        assert getattr(plain.events, name) == pytest.approx(getattr(res.events, name), abs=within), name
    assert plain.events.off_reason is None and plain.X is None
    expected = res.summary()
    got = exact.summary()
    for key in ("closed_at_s", "throw_time_s", "peak_current_A", "landing_speed_m_s", "final_toe_a_m"):
        assert got[key] == pytest.approx(expected[key], rel=1e-8), key
    got = plain.summary()
    for key in ("peak_current_A", "final_toe_a_m"):
        assert got[key] == pytest.approx(expected[key], rel=1e-8), key
    assert got["throw_time_s"] == pytest.approx(expected["throw_time_s"], abs=2e-5)
    assert got["landing_speed_m_s"] is None          # a plain CSV has no toe velocity at the closure
    for back in (exact, plain):
        # a CSV holds no quadratures: the energy is the trapezoid of the power on the 1 ms samples, which cuts the
        # corner of the inrush (1e-4 low against the integrator's quadrature, measured)
        assert back.quadratures is None
        assert back.summary()["energy_J"] == pytest.approx(np.trapezoid(res["power"], res.t), rel=1e-8)
        assert back.summary()["energy_J"] == pytest.approx(expected["energy_J"], rel=2e-4)
    with pytest.raises(ParameterError, match="holds no node deflections"):
        plain.deflection   # noqa: B018
    measured = write(tmp_path, "t [ms],current [mA],gap_a [mm]\n0,0,100\n1000,500,5\n2000,400,-1\n", "m.csv")
    back = SimulationResult.from_csv(measured)
    assert back.events.closed_at == pytest.approx(2.0 - 1 / 6) and back["current"][1] == 0.5


LOGGER = ("Time [ms],I_motor [A],Toe position [mm],U_supply (V),time_of_day\n"
          "0,0.0,0.0,0,12\n"
          "0.5,2.5,0.0,120,12\n"
          "1.0,5.0,0.25,119,12\n")


def test_a_loggers_columns_are_mapped_with_their_units(tmp_path):
    path = write(tmp_path, LOGGER)
    rec = read_recording(path, columns=parse_columns("t=Time [ms],current=I_motor [A],toe_a=Toe position [mm],"
                                                     "supply_voltage=U_supply"))
    np.testing.assert_array_equal(rec.t, [0.0, 5e-4, 1e-3])
    assert rec["toe_a"][2] == pytest.approx(2.5e-4, rel=1e-15)
    assert rec["supply_voltage"][1] == 120.0 and rec["current"][2] == 5.0
    assert rec.metadata["unused_columns"] == ["time_of_day"]                  # present, unused, named


def test_a_unit_given_by_the_mapping_or_a_suffix(tmp_path):
    path = write(tmp_path, "time_s,I_motor_mA,toe\n0,0,0\n0.001,500,2\n")
    rec = read_recording(path, columns={"t": "time_s", "current": "I_motor_mA", "toe_a": "toe [mm]"})
    assert rec.t[1] == 1e-3 and rec["current"][1] == pytest.approx(0.5) and rec["toe_a"][1] == pytest.approx(2e-3)


@pytest.mark.parametrize("mapping,match", [
    ({"t": "Time [ms]", "current": "I_mot [A]"}, "no column 'I_mot \\[A\\]' to map"),
    ({"t": "Time [ms]", "current": "I_motor [furlong]"}, "gives the unit 'furlong'"),
    ({"t": "Time [ms]", "current": "time_of_day"}, "has no unit"),
    ({"t": "Time [ms]", "current": "time_of_day [parsec]"}, "unknown unit 'parsec'"),
    ({"t": "Time [ms]", "current": "I_motor [A]", "toe_a": "I_motor [A]"}, "mapped twice"),
])
def test_a_bad_mapping_is_refused_naming_it(tmp_path, mapping, match):
    with pytest.raises(ParameterError, match=match):
        read_recording(write(tmp_path, LOGGER), columns=mapping)


def test_parse_columns_refuses_what_is_not_a_pair():
    assert parse_columns(" t=Time [ms], current=I [A] ") == {"t": "Time [ms]", "current": "I [A]"}
    with pytest.raises(ParameterError, match="not signal=column header"):
        parse_columns("t=Time [ms],current")
    with pytest.raises(ParameterError, match="'t' is mapped twice"):
        parse_columns("t=a [s],t=b [s]")


def test_a_parquet_loggers_columns_are_mapped_too(tmp_path):
    pa = pytest.importorskip("pyarrow")
    pq = pytest.importorskip("pyarrow.parquet")
    pq.write_table(pa.table({"Time (ms)": [0.0, 2.0], "I_motor_mA": [0.0, 1500.0], "Status": [1, 1]}),
                   tmp_path / "logger.parquet")
    rec = read_recording(tmp_path / "logger.parquet", columns={"t": "Time", "current": "I_motor_mA"})
    np.testing.assert_array_equal(rec.t, [0.0, 2e-3])
    assert rec["current"][1] == pytest.approx(1.5) and rec.metadata["unused_columns"] == ["Status"]
