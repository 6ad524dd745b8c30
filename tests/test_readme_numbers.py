"""benchmarks/readme_numbers.py: every numbers block of the README and docs/ is what the stored results say."""

import importlib.util
import math
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT / "benchmarks"))


def _load(path: Path):
    spec = importlib.util.spec_from_file_location(f"_test_{path.stem}", path)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


numbers = _load(ROOT / "benchmarks" / "readme_numbers.py")


def test_the_documents_match_the_stored_results():
    pytest.importorskip("fmpy", reason="benchmarks/bench_fmu.py, a source of the tables, imports FMPy")
    assert numbers.main(["--check"]) == 0


def test_a_stale_block_is_found_then_rewritten(tmp_path, capsys):
    doc = tmp_path / "page.md"
    doc.write_text("intro\n<!-- numbers: model_tables/presets -->\n| typed | by hand |\n<!-- /numbers -->\nend\n")
    assert numbers.main(["--check", str(doc)]) == 1
    assert "typed" in doc.read_text()               # --check writes nothing
    assert numbers.main([str(doc)]) == 0
    text = doc.read_text()
    assert "typed" not in text and "`power_consistent` | `K_t` = 0.2865" in text
    assert text.startswith("intro\n") and text.endswith("<!-- /numbers -->\nend\n")
    assert numbers.main(["--check", str(doc)]) == 0


def test_a_block_naming_a_missing_source_or_table_exits_2(tmp_path, capsys):
    for block, said in (("no_such_bench/x", "no module no_such_bench.py"), ("model_tables/nope", "no table 'nope'")):
        doc = tmp_path / "page.md"
        doc.write_text(f"<!-- numbers: {block} -->\n<!-- /numbers -->\n")
        assert numbers.main(["--check", str(doc)]) == 2
        assert said in capsys.readouterr().err


def test_render_uses_each_sources_markdown_tables(tmp_path):
    (tmp_path / "bench_fake.py").write_text("def markdown_tables():\n    return {'t': '| a |\\n|---|\\n| 1 |'}\n")
    tables = numbers.Tables(dirs=[tmp_path])
    block, table = "<!-- numbers: bench_fake/t -->\n", "| a |\n|---|\n| 1 |\n<!-- /numbers -->"
    text = f"x\n{block}old\n<!-- /numbers -->\ny {block}<!-- /numbers -->"
    assert numbers.render(text, tables) == f"x\n{block}{table}\ny {block}{table}"


def test_the_throw_benchmark_tables_skip_what_a_run_did_not_store():
    bench = _load(ROOT / "benchmarks" / "bench_throw.py")
    assert bench.headline_table({}).splitlines() == ["| figure | measured |", "|---|---|"]
    rows = bench.headline_table({"throw_wall_s": 0.0115, "speedup_vs_scipy": "n/a"}).splitlines()
    assert rows[2:] == ["| default throw, fastest configuration | 11.5 ms |"]
    assert bench.accuracy_table({"accuracy": [{"rtol": 1e-3, "wall_s": 0.01}]}).count("\n") == 1
    assert "Measured at commit" in bench.markdown_tables()["headline"]   # the stored run (--store) has its provenance


def test_the_validation_tables_read_lengths_in_mm():
    bench = _load(ROOT / "benchmarks" / "bench_validation.py")
    check = {"name": "table2_57.5mm", "value": 493.3, "reference": 460.0, "error": 7.2, "limit": "< 10 %",
             "passed": True, "unit": "N"}
    drift = {"name": "fig7_hold", "value": 4e-4, "reference": 0.0, "error": 4e-4, "limit": "< 1 mm", "passed": False,
             "unit": "m"}
    lines = bench.checks_table({"checks": [check, drift]}).splitlines()
    assert lines[2] == "| `table2_57.5mm` | 493.3 N | 460 N | 7.2 % | < 10 % | yes |"
    assert lines[3] == "| `fig7_hold` | 0.4 mm | 0 mm | 0.4 mm | < 1 mm | **no** |"
    assert bench._si({"final_toe_a_mm": 100.5}, "final_toe_a") == pytest.approx(0.1005)
    assert bench._si({"final_toe_a_m": 0.1}, "final_toe_a") == 0.1


def test_the_reference_figures_are_the_papers_closed_forms():
    docs = _load(ROOT / "docs" / "model_tables.py")
    figures = {q: v for q, _, v in docs.reference_figures()}
    # physics notes: 3EI/L^3 = 4.30 N/mm per blade, 8.60 for the pair; 1.27, 7.98, 22.4 Hz; 46 A; 35.6 mm/s
    assert figures["tip stiffness of one uniform blade"] == "4.301 N/mm"
    assert figures["the pair (both toes held together)"] == "8.602 N/mm"
    assert figures["first cantilever modes, uniform blade"] == "1.27, 7.98, 22.4 Hz"
    assert figures["stall current at 120 V"] == "46.2 A"
    assert figures["no-load toe speed at 120 V"] == "35.6 mm/s"
    assert figures["electrical time constant"] == "4.15 ms"
    assert math.isclose(float(figures["stretcher-bar relaxation time"].split()[0]), 1000)


def test_the_parameter_table_has_every_parameter_once():
    docs = _load(ROOT / "docs" / "model_tables.py")
    from switch_casadi.parameters import names
    rows = docs.parameter_table().splitlines()[2:]
    assert [row.split("`")[1] for row in rows] == names()
    mu = next(row for row in rows if row.startswith("| `mu`"))
    assert mu == ("| `mu` | friction | - | 0.2 | [0, 0.6] | assumed: greased/coated slide chairs 0.1-0.3 "
                  "(the paper gives none) |")
    smoothing = next(row for row in rows if row.startswith("| `friction_smoothing`"))
    assert "f = mu\\*m_e\\*g\\*v" in smoothing                   # escaped: no emphasis in the rendered table
    assert "| N·m/A |" in next(row for row in rows if row.startswith("| `K_t`"))


def test_repeated_poles_are_counted_once_and_solver_noise_is_real():
    bench = _load(ROOT / "benchmarks" / "bench_linear.py")
    poles = [{"re": -1.6667, "im": 3e-9}, {"re": -1.6668, "im": 0.0}, {"re": -1.6667, "im": -3e-9},
             {"re": -0.001, "im": 0.0}, {"re": -29.0, "im": 86.0}, {"re": -29.0, "im": -86.0}]
    groups = bench.pole_groups(poles)
    assert [(g["re"], n) for g, n in groups] == [(-0.001, 1), (-1.6667, 2), (-29.0, 1)]
    rows = bench.pole_table({"pole_table": [{**p, "hz": 0.1, "meaning": "m"} for p in poles]}).splitlines()
    assert rows[3] == "| -1.667 | 0.1 | 2 | m |" and rows[4] == "| -29 ± 86j | 0.1 | 1 | m |"
