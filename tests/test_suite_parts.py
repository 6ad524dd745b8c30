"""The suite's parts (tests/conftest.py): every test module in one part, no stale names in INTEGRATION."""

from pathlib import Path

from conftest import INTEGRATION, PARTS, suite_part

TESTS = Path(__file__).parent


def test_every_integration_module_exists_and_each_module_has_one_part():
    modules = {p.name for p in TESTS.glob("test_*.py")}
    assert modules >= INTEGRATION, sorted(INTEGRATION - modules)
    parts = {name: suite_part(TESTS / name) for name in modules}
    assert set(parts.values()) == set(PARTS)
    assert parts["test_notebooks.py"] == "notebooks" and parts["test_fmu.py"] == "integration"
    assert parts["test_blade.py"] == "unit"
    assert suite_part("tests/test_cli.py::test_x") == "integration"   # a node id's path part
