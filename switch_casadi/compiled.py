"""CasADi functions as generated C, compiled once and kept in an on-disk cache.

A library is named by a digest of what it holds and is published by an atomic rename, with its
size and SHA-256 written beside it (``NAME.so.sha256``). It is loaded only once its bytes match
that record: mapping a truncated library kills the process (SIGBUS) and a garbage file makes the
loader fail, so a library that does not match is rebuilt instead (or, with no C compiler,
CasADi's virtual machine is used), with one warning saying why. A fresh library is loaded in a
child process first, so a library that cannot load never reaches the caller's process.

Builds of one library are serialised by a lock beside it (``NAME.lock``): processes that need
it while another compiles it wait and load the result instead of compiling it again. Each
build works in a folder of its own (``NAME.build-*``: the generated C and the library being
written); a build killed half-way leaves that folder, and the next build into the cache
removes every such folder whose build is no longer running. A cache folder that cannot be
created or written is replaced, for this process only, by a temporary folder that is removed
once the library is loaded: the code is compiled and used, but not kept.

Progress goes to the ``switch_casadi.compiled`` logger (INFO: generating, compiling, still
compiling, compiled; WARNING: a damaged library, an unusable cache folder); the command line
shows it on stderr.
"""

from __future__ import annotations

import hashlib
import json
import logging
import os
import platform
import shutil
import sys
import tempfile
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from datetime import datetime
from pathlib import Path

import casadi as ca

from .io import write_text_atomic
from .locks import LockHeldError, describe, held

log = logging.getLogger(__name__)

COMPILE_FLAGS = ("-O1", "-fPIC", "-shared")   # -O1: most of -O2's speed for a fraction of its compile time
STATUS_EVERY_S = 10.0   # between "still compiling" lines
_LAYOUT = "digest-beside-1"   # bump when the cache's layout changes
_PROBE = "import ctypes, sys; ctypes.CDLL(sys.argv[1])"   # resolves every symbol now (RTLD_NOW)


class _BuildError(Exception):
    """A build that did not produce a loadable library; the message says why."""


@dataclass(frozen=True)
class Native:
    """C of the project's own compiled with the generated functions into one library, and how it is
    loaded (e.g. ctypes.CDLL) instead of as CasADi externals: sources, and the compiler's extra flags
    (include folders, libraries to link)."""

    sources: tuple[Path, ...]
    flags: tuple[str, ...]
    load: Callable[[Path], object]

    def key(self) -> bytes:
        return b"\0".join([*(p.read_bytes() for p in self.sources), " ".join(self.flags).encode()])


def cache_dir() -> Path:
    """Where compiled libraries are kept: $SWITCH_CASADI_CACHE, else ~/.cache/switch_casadi."""
    return Path(os.environ.get("SWITCH_CASADI_CACHE") or Path.home() / ".cache" / "switch_casadi")


def library(stem: str, key: bytes, functions: Callable[[], Sequence[ca.Function]],
            names: Sequence[str], native: Native | None = None) -> tuple[dict | object | None, str]:
    """The functions ``names`` of a compiled library as {name: Function}, and a one-line status;
    or (None, why not), and CasADi's virtual machine is to be used.

    key identifies what the library holds (e.g. the serialised functions); the library is
    ``cache_dir()/<stem>_<digest>.so``, the digest covering key, compiler flags, CasADi version
    and platform. functions() gives what to generate C for; it is called only to compile.
    native: the project's own C compiled in, and the library then loaded by native.load (what it gives
    is returned instead of the dict).
    """
    if native is not None:
        key += native.key()
    path = library_path(stem, key)
    name, folder = path.stem, path.parent
    build = _Build(functions, names, native)
    if _problem(path) is None:
        loaded = build.load(path)
        if loaded is not None:
            return loaded, f"loaded {path}"
    why = _unusable(folder)
    if why is None:
        try:
            with held(folder / f"{name}.lock",
                      on_wait=lambda holder: log.info("waiting for %s, which is compiling %s", describe(holder), name)):
                return _load_or_build(folder, name, build)
        except OSError as exc:   # the folder exists but takes no files (read-only, full)
            why = f"cannot be written ({exc.strerror or exc})"
    return _build_privately(name, build, f"cache folder '{folder}' {why}")


def library_path(stem: str, key: bytes) -> Path:
    """Where ``library(stem, key, ...)`` keeps its library (which may not exist yet)."""
    return cache_dir() / f"{stem}_{_digest(key)}.so"


@dataclass(frozen=True)
class _Build:
    """What a library holds and how it is loaded."""

    functions: Callable[[], Sequence[ca.Function]]
    names: Sequence[str]
    native: Native | None

    def load(self, path: Path):
        if self.native is None:
            return _load(path, self.names)
        try:
            return self.native.load(path)
        except OSError as exc:
            log.warning("compiled library %s does not load: %s", path, exc)
            return None


def _load_or_build(folder: Path, name: str, build: _Build) -> tuple[dict | None, str]:
    """Under the library's lock: load it if it is sound (another process may just have built
    it), else remove what killed builds left, compile it and load it."""
    path = folder / f"{name}.so"
    problem = _problem(path)
    if problem is None:
        loaded = build.load(path)
        if loaded is not None:
            return loaded, f"loaded {path}"
        problem = "does not load"
    damaged = problem != "is missing"
    if damaged:
        log.warning("cached library %s %s: rebuilding it", path, problem)
    before = f"cached library {path} {problem}, and " if damaged else ""
    compiler = _compiler()
    if compiler is None:
        return None, f"{before}no C compiler found (set CC): CasADi's virtual machine is used"
    _remove_debris(folder, name)
    try:
        _build(folder, name, build, compiler)
    except _BuildError as exc:
        return None, f"{before}{exc}: CasADi's virtual machine is used"
    loaded = build.load(path)
    if loaded is None:
        return None, f"the library built at {path} does not load: CasADi's virtual machine is used"
    return loaded, (f"rebuilt {path} (the cached copy {problem})" if damaged else f"compiled {path}")


def _build_privately(name: str, build: _Build, why: str) -> tuple[dict | None, str]:
    """Compile into a temporary folder, load, and remove the folder (the loaded code stays mapped)."""
    compiler = _compiler()
    if compiler is None:
        return None, f"{why}, and no C compiler found (set CC): CasADi's virtual machine is used"
    log.warning("%s: compiling into a temporary folder, not kept (set SWITCH_CASADI_CACHE)", why)
    try:
        folder = Path(tempfile.mkdtemp(prefix="switch_casadi-"))
    except OSError as exc:
        return None, f"{why}, and no temporary folder ({exc.strerror or exc}): CasADi's virtual machine is used"
    try:
        _build(folder, name, build, compiler)
        loaded = build.load(folder / f"{name}.so")
    except (_BuildError, OSError) as exc:
        return None, f"{exc} ({why}): CasADi's virtual machine is used"
    finally:
        shutil.rmtree(folder, ignore_errors=True)
    if loaded is None:
        return None, f"the library built does not load ({why}): CasADi's virtual machine is used"
    return loaded, f"compiled, not cached ({why})"


# ----------------------------------------------------------------------------- checks
def _problem(path: Path) -> str | None:
    """None if the library matches the record written beside it when it was built, else what is wrong."""
    if not path.exists():
        return "is missing"
    try:
        record = json.loads(_record_path(path).read_text(encoding="utf-8"))
        size, digest = int(record["size"]), str(record["sha256"])
    except (OSError, ValueError, KeyError, TypeError):
        return "has no valid digest beside it"
    actual = path.stat().st_size
    if actual != size:
        return f"is {actual} bytes where {size} were written (truncated or replaced)"
    if _sha256(path) != digest:
        return "does not match its digest (damaged or replaced)"
    return None


def _load(path: Path, names: Sequence[str]) -> dict | None:
    try:
        return {n: ca.external(n, str(path)) for n in names}
    except RuntimeError as exc:
        log.warning("compiled library %s does not load: %s", path, str(exc).strip().splitlines()[-1])
        return None


def _unusable(folder: Path) -> str | None:
    """None if the cache folder exists (created if needed) and can be written, else why not."""
    try:
        folder.mkdir(parents=True, exist_ok=True)
    except FileExistsError:
        return "is not a folder"
    except OSError as exc:
        return f"cannot be created ({exc.strerror or exc})"
    if not os.access(folder, os.W_OK | os.X_OK):
        return "is not writable"
    return None


# ----------------------------------------------------------------------------- building
def _build(folder: Path, name: str, build: _Build, compiler: str) -> None:
    """Generate C, compile it and check that it loads, in a folder of its own; then publish
    ``folder/name.so`` with its record beside it. Raises _BuildError."""
    work = Path(tempfile.mkdtemp(prefix=f"{name}.build-", dir=folder))
    try:
        log.info("generating C for %s (once per model structure)", name)
        gen = ca.CodeGenerator(f"{name}.c")
        for f in build.functions():
            gen.add(f)
        try:
            gen.generate(str(work) + os.sep)
        except RuntimeError as exc:   # e.g. a full disk
            raise _BuildError(f"generating C failed ({str(exc).strip().splitlines()[-1][:200]})") from None
        partial = work / f"{name}.so"
        native = build.native or Native((), (), ctypes_load)
        _compile(compiler, [work / f"{name}.c", *native.sources], partial, native.flags)
        _probe(partial)
        record = {"sha256": _sha256(partial), "size": partial.stat().st_size, "compiler": compiler,
                  "flags": list(COMPILE_FLAGS), "casadi": ca.__version__,
                  "built": datetime.now().astimezone().isoformat(timespec="seconds")}
        library = folder / f"{name}.so"
        write_text_atomic(_record_path(library), json.dumps(record, indent=2))   # first: see _problem
        os.replace(partial, library)
    finally:
        shutil.rmtree(work, ignore_errors=True)


def _compile(compiler: str, sources: Sequence[Path], target: Path, flags: Sequence[str] = ()) -> None:
    """Run the C compiler, with a status line every STATUS_EVERY_S; the compiler is stopped if
    this process is interrupted."""
    # imported here: only compiling needs it, not every process that loads a library
    import subprocess
    source = sources[0]
    log.info("compiling %s with %s %s", source.name, compiler, " ".join(COMPILE_FLAGS))
    start = time.monotonic()
    try:
        proc = subprocess.Popen([compiler, *COMPILE_FLAGS, *map(str, sources), "-o", str(target), *flags],
                                stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    except OSError as exc:
        raise _BuildError(f"compiler {compiler!r} could not run ({exc})") from None
    try:
        while True:
            try:
                _, err = proc.communicate(timeout=STATUS_EVERY_S)
                break
            except subprocess.TimeoutExpired:
                log.info("still compiling %s (%.0f s)", source.name, time.monotonic() - start)
    except BaseException:
        proc.kill()
        proc.wait()
        raise
    if proc.returncode != 0:
        raise _BuildError(f"compilation failed ({compiler}: {err.strip()[:200]})")
    log.info("compiled %s in %.1f s", source.name, time.monotonic() - start)


def _probe(library: Path) -> None:
    """Load the library in a child process: a library that crashes its loader crashes only the child."""
    import subprocess
    if not sys.executable:   # an embedded interpreter: no Python to start
        return
    done = subprocess.run([sys.executable, "-I", "-S", "-c", _PROBE, str(library)], capture_output=True,
                          text=True)
    if done.returncode != 0:
        why = (done.stderr.strip().splitlines() or [f"exit status {done.returncode}"])[-1]
        raise _BuildError(f"the compiled library does not load ({why[:200]})")


def _remove_debris(folder: Path, name: str) -> None:
    """Remove the work folders and temporary files of builds that are no longer running: this
    library's (its lock is held by the caller) and those of others whose lock is free."""
    for entry in folder.iterdir():
        if ".build-" not in entry.name and not entry.name.endswith(".tmp"):
            continue
        owner = entry.name.lstrip(".").split(".")[0]
        lock = folder / f"{owner}.lock"
        if owner == name or not lock.exists():
            _remove(entry)
            continue
        try:
            with held(lock, wait=False):
                _remove(entry)
        except LockHeldError:
            pass   # being built right now


def _remove(entry: Path) -> None:
    if entry.is_dir() and not entry.is_symlink():
        shutil.rmtree(entry, ignore_errors=True)
    else:
        entry.unlink(missing_ok=True)


def ctypes_load(path: Path):
    """The library as ctypes loads it (every symbol resolved now)."""
    import ctypes
    return ctypes.CDLL(str(path), mode=os.RTLD_NOW)


def _compiler() -> str | None:
    return os.environ.get("CC") or shutil.which("cc") or shutil.which("gcc")


def _digest(key: bytes) -> str:
    context = f"{ca.__version__} {COMPILE_FLAGS} {platform.machine()} {sys.platform} {_LAYOUT} ".encode()
    return hashlib.sha256(context + key).hexdigest()[:20]


def _record_path(library: Path) -> Path:
    return library.with_name(library.name + ".sha256")


def _sha256(path: Path) -> str:
    with open(path, "rb") as fh:
        return hashlib.file_digest(fh, "sha256").hexdigest()
