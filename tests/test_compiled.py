"""The compiled-code cache under attack: damaged libraries, unusable folders, killed and concurrent builds.

Everything that could crash the process that loads a library (a truncated one maps past its
end: SIGBUS) runs in a child process here, so the test reports it instead of dying with it.
"""

import json
import os
import shutil
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
import pytest

from switch_casadi import Integrator, SwitchModel, simulate
from switch_casadi import compiled as compiled_code
from switch_casadi.cli import main

ELEMENTS = 4
SIMULATE = ["simulate", "--compiled", "--driver", "casadi", "--elements", str(ELEMENTS), "--t-end", "1.5",
            "--rtol", "1e-4", "--atol", "1e-4"]


@pytest.fixture(scope="module")
def small():
    return SwitchModel(n_elements=ELEMENTS)


@pytest.fixture(scope="module")
def built(small, tmp_path_factory):
    """A cache holding the small model's library, compiled by this process (never damaged: copies are)."""
    cache = tmp_path_factory.mktemp("cache")
    with pytest.MonkeyPatch.context() as mp:
        mp.setenv("SWITCH_CASADI_CACHE", str(cache))
        integ = Integrator(small, rtol=1e-4, atol=1e-4, compiled=True, driver="casadi")
    assert integ.compile_status.startswith("compiled")
    return cache


def _library(cache: Path) -> Path:
    (lib,) = cache.glob("switch_dae_*.so")
    return lib


def _cli(cache: Path, *args, **env) -> subprocess.CompletedProcess:
    """switch-casadi in a new process with this cache (a crash shows as a negative return code)."""
    return subprocess.run([sys.executable, "-m", "switch_casadi.cli", *args], capture_output=True, text=True,
                          env={**os.environ, "SWITCH_CASADI_CACHE": str(cache), **env}, timeout=600)


def _compiled_row(stdout: str) -> str:
    return next(line for line in stdout.splitlines() if "compiled code" in line)


def test_a_library_is_checked_against_the_record_written_beside_it(built, tmp_path):
    cache = tmp_path / "cache"
    shutil.copytree(built, cache)
    lib = _library(cache)
    assert compiled_code._problem(lib) is None
    good = lib.read_bytes()
    lib.write_bytes(good[:-1] + bytes([good[-1] ^ 1]))             # one bit, same size
    assert "does not match its digest" in compiled_code._problem(lib)
    lib.write_bytes(good[:100000])
    assert f"is 100000 bytes where {len(good)} were written" in compiled_code._problem(lib)
    lib.with_name(lib.name + ".sha256").write_text("{")
    assert compiled_code._problem(lib) == "has no valid digest beside it"
    lib.unlink()
    assert compiled_code._problem(lib) == "is missing"


@pytest.mark.parametrize("damage", ["truncated", "garbage, no digest"])
def test_a_damaged_library_is_rebuilt_not_loaded(built, tmp_path, damage):
    """`head -c 100000 good.so > cached.so` killed the next --compiled run with SIGBUS."""
    cache = tmp_path / "cache"
    shutil.copytree(built, cache)
    lib = _library(cache)
    good = lib.read_bytes()
    if damage == "truncated":
        lib.write_bytes(good[:len(good) // 2])
    else:
        lib.write_bytes(np.random.default_rng(0).bytes(len(good)))
        if damage == "garbage, no digest":
            lib.with_name(lib.name + ".sha256").unlink(missing_ok=True)
    done = _cli(cache, *SIMULATE)
    assert done.returncode == 0, done.stderr
    assert "rebuilt" in _compiled_row(done.stdout) and "Traceback" not in done.stderr
    warnings = [ln for ln in done.stderr.splitlines() if "rebuilding" in ln]
    assert len(warnings) == 1 and lib.name in warnings[0]
    assert compiled_code._problem(lib) is None and lib.stat().st_size == len(good)


def test_a_damaged_library_without_a_compiler_falls_back_to_the_virtual_machine(built, tmp_path):
    cache = tmp_path / "cache"
    shutil.copytree(built, cache)
    lib = _library(cache)
    lib.write_bytes(lib.read_bytes()[:100000])
    done = _cli(cache, *SIMULATE, CC="/nonexistent/cc")
    assert done.returncode == 0, done.stderr
    row = _compiled_row(done.stdout)
    assert "truncated" in row and "could not run" in row and "virtual machine" in row
    assert lib.stat().st_size == 100000   # nothing was replaced: no library was built


@pytest.mark.parametrize("kind", ["through a file", "a file", "read-only parent"])
def test_an_unusable_cache_folder_compiles_into_a_temporary_one(small, tmp_path, monkeypatch, kind):
    """A cache folder that cannot be created gave a traceback; the code is now compiled and used, not kept."""
    blocker = tmp_path / "file"
    blocker.write_text("not a folder")
    scratch = tmp_path / "tmp"
    scratch.mkdir()
    monkeypatch.setattr(tempfile, "tempdir", str(scratch))
    cache = {"through a file": blocker / "cache", "a file": blocker,
             "read-only parent": tmp_path / "ro" / "cache"}[kind]
    if kind == "read-only parent":   # root may write anywhere: the refusal is what the OS would say
        real_mkdir = Path.mkdir

        def refuse(self, *args, **kwargs):
            if self == cache:
                raise PermissionError(13, "Permission denied", str(self))
            return real_mkdir(self, *args, **kwargs)
        monkeypatch.setattr(Path, "mkdir", refuse)
    monkeypatch.setenv("SWITCH_CASADI_CACHE", str(cache))
    if kind != "through a file":     # one real compilation is enough; the others stop at the compiler
        monkeypatch.setenv("CC", "false")
    integ = Integrator(small, rtol=1e-4, atol=1e-4, compiled=True, driver="casadi")
    why = {"through a file": "cannot be created (Not a directory)", "a file": "is not a folder",
           "read-only parent": "cannot be created (Permission denied)"}[kind]
    assert f"cache folder '{cache}' {why}" in integ.compile_status
    if kind == "through a file":
        assert integ.compiled and integ.compile_status.startswith("compiled, not cached")
        vm = simulate(small, integrator=Integrator(small, rtol=1e-4, atol=1e-4), t_end=1.5)
        assert np.max(np.abs(simulate(small, integrator=integ, t_end=1.5)["toe_a"] - vm["toe_a"])) < 1e-9
    else:
        assert not integ.compiled and "virtual machine" in integ.compile_status
    assert list(scratch.iterdir()) == []          # the temporary folder is gone


@pytest.mark.skipif(os.geteuid() == 0, reason="root writes into read-only folders")
def test_a_real_read_only_parent_falls_back(small, tmp_path, monkeypatch):
    parent = tmp_path / "ro"
    parent.mkdir()
    parent.chmod(0o500)
    monkeypatch.setenv("SWITCH_CASADI_CACHE", str(parent / "cache"))
    monkeypatch.setenv("CC", "false")
    try:
        integ = Integrator(small, compiled=True, driver="casadi")
    finally:
        parent.chmod(0o700)
    assert "cannot be created (Permission denied)" in integ.compile_status


FAKE_CC = """#!/bin/sh
for a; do out=$a; done
head -c 1000 /dev/zero > "$out"
touch "{marker}"
exec sleep 60
"""


def test_a_killed_build_leaves_nothing_behind_after_the_next_build(small, tmp_path, monkeypatch):
    """A build killed mid-compile left its generated C and a *.tmp library behind for ever."""
    cache, scratch, marker = tmp_path / "cache", tmp_path / "tmp", tmp_path / "compiling"
    scratch.mkdir()
    fake = tmp_path / "fake-cc"
    fake.write_text(FAKE_CC.format(marker=marker))
    fake.chmod(0o755)
    code = (f"from switch_casadi import *; "
            f"Integrator(SwitchModel(n_elements={ELEMENTS}), compiled=True, driver='casadi')")
    proc = subprocess.Popen([sys.executable, "-c", code], start_new_session=True, stderr=subprocess.DEVNULL,
                            env={**os.environ, "SWITCH_CASADI_CACHE": str(cache), "CC": str(fake),
                                 "TMPDIR": str(scratch)})
    try:
        deadline = time.monotonic() + 120
        while not marker.exists() and time.monotonic() < deadline and proc.poll() is None:
            time.sleep(0.05)
    finally:
        os.killpg(proc.pid, signal.SIGKILL)   # the build and its compiler
        proc.wait()
    assert marker.exists(), "the build should be killed while compiling"

    def debris():
        return sorted(str(p.relative_to(tmp_path)) for folder in (cache, scratch) for p in folder.rglob("*")
                      if p.suffix in (".c", ".tmp") or ".build-" in p.name)
    assert debris(), "a killed build leaves its work behind until the next build"
    monkeypatch.setenv("SWITCH_CASADI_CACHE", str(cache))
    monkeypatch.setenv("CC", "false")
    monkeypatch.setattr(tempfile, "tempdir", str(scratch))
    integ = Integrator(small, compiled=True, driver="casadi")
    assert "compilation failed" in integ.compile_status
    assert debris() == []


CONCURRENT = """
import json, sys
from switch_casadi import Integrator, SwitchModel, simulate
model = SwitchModel(n_elements={n})
integ = Integrator(model, rtol=1e-4, atol=1e-4, compiled=True, driver="casadi")
res = simulate(model, integrator=integ, t_end=1.5)
print(json.dumps({{"status": integ.compile_status, "compiled": integ.compiled, "toe": res["toe_a"].tolist()}}))
"""


@pytest.mark.slow
def test_processes_building_into_one_empty_cache_agree_and_compile_once(tmp_path):
    cache = tmp_path / "cache"
    procs = [subprocess.Popen([sys.executable, "-c", CONCURRENT.format(n=ELEMENTS)], stdout=subprocess.PIPE,
                              stderr=subprocess.PIPE, text=True, env={**os.environ, "SWITCH_CASADI_CACHE": str(cache)})
             for _ in range(3)]
    results = []
    for proc in procs:
        out, err = proc.communicate(timeout=600)
        assert proc.returncode == 0, err
        results.append(json.loads(out.strip().splitlines()[-1]))
    statuses = sorted(r["status"].split()[0] for r in results)
    assert statuses == ["compiled", "loaded", "loaded"]           # the others waited for the first build
    assert len({r["status"].split()[-1] for r in results}) == 1    # one library
    assert all(r["compiled"] for r in results) and results[0]["toe"] == results[1]["toe"] == results[2]["toe"]
    lib = _library(cache)
    assert compiled_code._problem(lib) is None
    kept = sorted(p.name for p in cache.iterdir() if not p.name.startswith("expressions_"))
    assert kept == sorted([lib.name, lib.name + ".sha256", lib.name[:-3] + ".lock"])
    # and the model's and the DAE's expressions (model_cache), once each
    assert sorted(p.name.rsplit("_", 1)[0] for p in cache.glob("expressions_*.json")) == [
        "expressions_switch_dae", "expressions_switch_model"]


def test_a_first_build_reports_its_progress_on_stderr(tmp_path, monkeypatch, capsys):
    """The first --compiled build took seconds in silence; the CLI now shows the library's status lines."""
    monkeypatch.setenv("SWITCH_CASADI_CACHE", str(tmp_path / "cache"))
    monkeypatch.setattr(compiled_code, "STATUS_EVERY_S", 0.2)
    assert main([*SIMULATE, "--json"]) == 0
    out, err = capsys.readouterr()
    json.loads(out)                                                # stdout stays machine-readable
    lines = err.splitlines()
    assert all(ln.startswith("switch-casadi: ") for ln in lines)
    steps = ["generating C", "compiling", "still compiling", "compiled switch_dae_"]
    found = [next(i for i, ln in enumerate(lines) if step in ln) for step in steps]
    assert found == sorted(found)
    assert main(SIMULATE) == 0                                     # warm: nothing to report
    assert capsys.readouterr().err == ""
