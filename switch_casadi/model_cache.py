"""The model's expressions kept on disk beside the compiled code, so that a new process loads them
instead of deriving them again (most of a warm build's time: the element matrices, the contact and
drive equations).

An entry is one serialised CasADi Function whose outputs are the expressions, with values derived
beside them (the outputs' names and units of a model; the row scales of an integrator's DAE), in
``cache_dir()/expressions_<kind>_<digest>.json``: kind "switch_model" for a model's expressions in (t, x, z, u,
p), "switch_dae" for the scaled DAE an Integrator hands IDAS. A model's
digest covers its structure (mesh, drives, load points, the parameters' names: their values are
symbolic inputs, not part of the expressions), the source of the modules that derive the
expressions, this file's format and the CasADi version. A freshly derived model goes through the
same serialised form as a loaded one, so both hold the same expressions, and the DAE the
compiled-code cache is keyed by is the same in either. An entry that does not load (truncated,
another format) is derived again and replaced; a cache folder that takes no files only costs the
next process the derivation.

SWITCH_CASADI_MODEL_CACHE=off derives every time and keeps nothing; so does a mutation-testing run
(mutmut's MUTANT_UNDER_TEST set), whose mutants share one source text and would otherwise share
the first one's entry, unless SWITCH_CASADI_MODEL_CACHE=on (the cache's own tests, each in a folder
of its own, so that the cache's keys are tested under mutants too).
"""

from __future__ import annotations

import hashlib
import json
import logging
import os
from collections.abc import Callable
from pathlib import Path

import casadi as ca

from .compiled import cache_dir
from .io import write_text_atomic

log = logging.getLogger(__name__)

_FORMAT = "model-functions-2"   # bump when an entry's layout changes
# the modules whose code decides the expressions
_SOURCES = ("model.py", "variants.py", "blade.py", "contact.py", "drivetrain.py", "parameters.py", "model_cache.py")


def structure_key(structure: str, sources=_SOURCES) -> str:
    """The digest an entry is kept under: the structure, the deriving code (``sources``, files of this
    package), the format, CasADi."""
    h = hashlib.sha256(f"{_FORMAT}\0{ca.__version__}\0{structure}\0".encode())
    here = Path(__file__).parent
    for name in sources:
        h.update((here / name).read_bytes())
    return h.hexdigest()[:24]


def source_digest(cls: type) -> str:
    """The digest of the text of the module defining ``cls`` (a model class outside this package),
    or of its name where the text cannot be read (then every process derives it again)."""
    import inspect
    try:
        text = inspect.getsource(inspect.getmodule(cls))
    except (OSError, TypeError):
        return f"unreadable {os.getpid()} {id(cls)}"
    return hashlib.sha256(text.encode()).hexdigest()[:24]


def entry_path(kind: str, key: str) -> Path:
    return cache_dir() / f"expressions_{kind}_{key}.json"


def expressions(kind: str, key: str, symbols, derive: Callable[[], tuple[dict, dict]]) -> tuple[dict, dict, str]:
    """({name: expression in symbols}, extra, content digest) of the entry ``kind`` under key, derived
    (derive() gives both; extra: JSON values) and stored first if there is no entry that loads. Derived
    or loaded, the expressions come out of the same serialised Function; the content digest is that
    Function's (unlike key it stays when only the code's text changes, so what is compiled from the
    expressions is named by it)."""
    path = entry_path(kind, key)
    if enabled():
        try:
            entry = json.loads(path.read_text(encoding="utf-8"))
            if entry.get("format") != _FORMAT:
                raise ValueError(f"format {entry.get('format')!r}")
            f = ca.Function.deserialize(entry["function"])
            return _evaluate(f, entry["expressions"], symbols), entry["extra"], entry["digest"]
        except (FileNotFoundError, NotADirectoryError):   # none yet, or a cache "folder" that is a file
            pass
        except (OSError, ValueError, KeyError, TypeError, RuntimeError) as exc:
            log.warning("cache entry %s does not load (%s): deriving it again", path, exc)
    derived, extra = derive()
    names = list(derived)
    text = ca.Function(kind, list(symbols), [derived[n] for n in names]).serialize()
    digest = hashlib.sha256(text.encode()).hexdigest()[:24]
    if enabled():
        entry = {"format": _FORMAT, "expressions": names, "extra": extra, "digest": digest, "function": text}
        try:
            write_text_atomic(path, json.dumps(entry))
        except OSError as exc:
            log.info("cache entry %s not written (%s): the next process derives it again", path, exc)
    return _evaluate(ca.Function.deserialize(text), names, symbols), extra, digest


def enabled() -> bool:
    """False where entries are neither loaded nor kept (module doc)."""
    setting = os.environ.get("SWITCH_CASADI_MODEL_CACHE", "").lower()
    return setting == "on" or (setting != "off" and "MUTANT_UNDER_TEST" not in os.environ)


def _evaluate(f: ca.Function, names, symbols) -> dict:
    if f.n_in() != len(symbols) or f.n_out() != len(names):
        raise ValueError(f"{f.n_in()} inputs and {f.n_out()} outputs, expected {len(symbols)} and {len(names)}")
    return dict(zip(names, f.call(list(symbols)), strict=True))
