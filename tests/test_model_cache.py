"""The model cache: a model loaded from it computes what the model's own derivation gives."""

import logging

import casadi as ca
import numpy as np
import pytest

from switch_casadi import Integrator, SwitchModel, simulate
from switch_casadi.model import EXPRESSIONS

POINTS = 3


@pytest.fixture
def cache(tmp_path, monkeypatch):
    """The cache on, in a folder of this test's own (also under mutation testing: module doc)."""
    monkeypatch.setenv("SWITCH_CASADI_CACHE", str(tmp_path))
    monkeypatch.setenv("SWITCH_CASADI_MODEL_CACHE", "on")
    return tmp_path


def _raw_function(model):
    """The expressions as _derive gives them, never serialised: the reference for the cached ones."""
    derived, _ = model._derive()
    return ca.Function("raw", [model.t, model.x, model.z, model.u, model.p], [derived[n] for n in EXPRESSIONS])


def _values(f, model, seed=0):
    rng = np.random.default_rng(seed)
    p = model.parameter_vector()
    out = []
    for _ in range(POINTS):
        args = (rng.uniform(0, 2), rng.normal(0, 0.01, len(model.states)), rng.normal(0, 1, len(model.algebraics)),
                model.input_vector(rng.uniform(0, 120)), p)
        out.append([np.array(v).ravel() for v in f(*args)])
    return out


def _cached_function(model):
    return ca.Function("cached", [model.t, model.x, model.z, model.u, model.p],
                       [model._ode, model._alg, model._M, model._rhs, model._K, model._powers, model._stored,
                        model._y, model._events, model._deflection["A"], model._deflection["B"]])


def test_a_model_from_the_cache_computes_what_its_derivation_gives(cache):
    first = SwitchModel(n_elements=4)               # derives and stores
    entries = sorted(p.name for p in cache.glob("expressions_switch_model_*.json"))
    assert len(entries) == 1
    second = SwitchModel(n_elements=4)              # loads
    reference = _values(_raw_function(SwitchModel(n_elements=4)), first)
    for m in (first, second):
        for got, want in zip(_values(_cached_function(m), m), reference, strict=True):
            for g, w in zip(got, want, strict=True):
                np.testing.assert_allclose(g, w, rtol=1e-12, atol=1e-12)
    assert second.outputs.names == first.outputs.names and second.output_states == first.output_states
    assert second.output_states["toe_a"] == second.states.index("A.w4")


def test_the_cache_keeps_one_entry_per_structure(cache):
    SwitchModel(n_elements=4)
    SwitchModel(n_elements=5)
    SwitchModel(n_elements=4, tapered=False)
    assert len(list(cache.glob("expressions_switch_model_*.json"))) == 3


def test_a_damaged_entry_is_derived_again(cache, caplog):
    model = SwitchModel(n_elements=4)
    reference = _values(_cached_function(model), model)
    (entry,) = cache.glob("expressions_switch_model_*.json")
    entry.write_text(entry.read_text()[:1000])   # a truncated write
    with caplog.at_level(logging.WARNING, logger="switch_casadi.model_cache"):
        again = SwitchModel(n_elements=4)
    assert "does not load" in caplog.text
    for got, want in zip(_values(_cached_function(again), again), reference, strict=True):
        for g, w in zip(got, want, strict=True):
            np.testing.assert_array_equal(g, w)
    assert len(entry.read_text()) > 1000   # replaced by a sound entry


def test_a_throw_on_a_cached_model_is_the_derived_models_throw(cache):
    derived = simulate(SwitchModel(n_elements=4), t_end=2.0, rtol=1e-5, atol=1e-5)
    loaded_model = SwitchModel(n_elements=4)
    integ = Integrator(loaded_model, rtol=1e-5, atol=1e-5)
    # the second integrator's DAE came from the cache
    assert len(list(cache.glob("expressions_switch_dae_*.json"))) == 1
    loaded = simulate(loaded_model, t_end=2.0, integrator=integ)
    np.testing.assert_array_equal(loaded.X, derived.X)


def test_expressions_derived_again_find_the_compiled_library(cache):
    """The compiled library is named by what the expressions are, not by the code's text: entries
    derived again (deleted here, as a change to a docstring would re-key them) load it, no compiling."""
    first = Integrator(SwitchModel(n_elements=2), rtol=1e-4, atol=1e-4, compiled=True, driver="casadi")
    assert first.compile_status.startswith("compiled")
    for entry in cache.glob("expressions_*.json"):
        entry.unlink()
    again = Integrator(SwitchModel(n_elements=2), rtol=1e-4, atol=1e-4, compiled=True, driver="casadi")
    assert again.compile_status.startswith("loaded") and len(list(cache.glob("*.so"))) == 1
    other = Integrator(SwitchModel(n_elements=3), rtol=1e-4, atol=1e-4, compiled=True, driver="casadi")
    assert other.compile_status.startswith("compiled") and len(list(cache.glob("*.so"))) == 2


def test_a_model_built_with_other_event_signals_keeps_its_own_entry(cache, monkeypatch):
    """The module's signal names are part of the entry's key: a model refused under other names (the
    test in test_model.py) leaves nothing that a later model of the same mesh would load."""
    import switch_casadi.model as model_module
    original = model_module.EVENT_SIGNALS
    monkeypatch.setattr(model_module, "EVENT_SIGNALS", ("gap_a", "toe_a_velocity"))
    with pytest.raises(ValueError, match="rate depends on the accelerations"):
        SwitchModel(n_elements=2)
    monkeypatch.setattr(model_module, "EVENT_SIGNALS", original)
    model = SwitchModel(n_elements=2)
    assert model.event_signals.names == list(original)
    assert len(list(cache.glob("expressions_switch_model_*.json"))) == 2


@pytest.mark.parametrize("env", [{"SWITCH_CASADI_MODEL_CACHE": "off"}, {"MUTANT_UNDER_TEST": "switch_casadi.x"}])
def test_switched_off_the_cache_neither_loads_nor_keeps(cache, monkeypatch, env):
    """Off (or under mutation testing, where every mutant has the same source text) each model is derived."""
    model = SwitchModel(n_elements=3)
    (entry,) = cache.glob("expressions_switch_model_*.json")
    entry.write_text("not an entry")   # would be reported (and replaced) if it were read
    monkeypatch.delenv("SWITCH_CASADI_MODEL_CACHE")
    for name, value in env.items():
        monkeypatch.setenv(name, value)
    again = SwitchModel(n_elements=3)
    assert entry.read_text() == "not an entry" and again.functions_digest == model.functions_digest


@pytest.mark.parametrize("cache_on", [True, False], ids=["cache", "no-cache"])
def test_the_compiled_library_is_named_by_its_functions_where_no_entry_names_them(monkeypatch, cache_on):
    """Without entries (a mutation run: every mutant has the same source text) two different point
    functions under one key must not share a library; with entries the key alone names it."""
    from switch_casadi import integrate
    monkeypatch.setenv("SWITCH_CASADI_MODEL_CACHE", "on" if cache_on else "off")
    names = []
    monkeypatch.setattr(integrate.compiled_code, "library", lambda kind, key, *rest: (names.append(key), "")[::-1])
    t, x, z, u, p = (ca.SX.sym(name) for name in "txzup")
    dae = {"t": t, "x": x, "z": z, "u": u, "p": p, "ode": -x, "alg": z - x}
    for scale in (1.0, 2.0):
        integrate.compiled_dae(dae, "same key", (ca.Function("point_residual", [x], [scale * x]),))
    assert (names[0] == names[1]) is cache_on


def test_models_differing_only_in_which_drive_failed_do_not_share_an_entry(cache):
    """The recorded supply of a machine with a failed drive is a supplied drive's: a model loaded from
    the entry of the other failed drive would record the dead drive's 0 V."""
    from switch_casadi.studies.faults import Structure
    for failed in ((1,), (0,), (1,)):
        model = Structure(None, (("A", 3), ("B", 3)), failed, 3).build(SwitchModel(n_elements=3).params)
        u = model.input_vector(120.0)
        x, p = model.rest_state(), model.parameter_vector()
        y = np.asarray(model.output_function(0.0, x, model.consistent_algebraics(x, u, p), u, p)).ravel()
        assert y[model.outputs.index("supply_voltage")] == pytest.approx(120.0), failed


def test_the_keys_tell_structures_apart_and_name_a_model_class_outside_the_package_by_its_source(
        tmp_path, monkeypatch):
    """Equal structures share their keys, other structures do not; a subclass defined outside the package
    is keyed by its module's text, so editing it derives its expressions again."""
    import importlib
    a, b, c = SwitchModel(n_elements=4), SwitchModel(n_elements=4), SwitchModel(n_elements=5)
    assert a.cache_key == b.cache_key != c.cache_key and len(a.cache_key) == 24
    assert a.functions_digest == b.functions_digest != c.functions_digest
    source = tmp_path / "custom_switch_model.py"
    header = "from switch_casadi import SwitchModel\n\n\nclass Custom(SwitchModel):\n"
    source.write_text(header + "    pass\n")
    monkeypatch.syspath_prepend(str(tmp_path))
    module = importlib.import_module("custom_switch_model")
    first = module.Custom(n_elements=4).cache_key
    source.write_text(header + "    \"\"\"Edited.\"\"\"\n")
    edited = importlib.reload(module).Custom(n_elements=4).cache_key
    assert len({first, edited, a.cache_key}) == 3
