"""Export folders: written whole in a staging folder, then swapped in by one rename.

An export of several files (a controller's C sources, header and library) must never be seen
half old, half new: a header promising |V| <= 120 V beside a library built for 100 V. So the
files are written into a fresh folder next to the target and only a complete one replaces it:
by one atomic exchange of the two folders (Linux renameat2 RENAME_EXCHANGE), else by two renames
(a kill between them leaves the old export in the hidden staging name, never a mix). A kill while
writing leaves the target as it was.

A folder is replaced only if switch-casadi wrote everything in it: each export leaves a manifest
(MANIFEST) naming the files an export of its kind may hold; a folder with any other file is refused
(``force``: the export's files are then put among the others, one by one, and the others kept; so
is the folder the process runs in, which a swap would leave it inside of, deleted).
"""

from __future__ import annotations

import ctypes
import json
import os
import shutil
import tempfile
from collections.abc import Iterator
from contextlib import contextmanager, suppress
from pathlib import Path

from .errors import OutputError
from .io import output_dir

MANIFEST = ".switch-casadi-export"
_RENAME_EXCHANGE = 2
_AT_FDCWD = -100


def foreign_files(folder: Path) -> list[str]:
    """The entries of ``folder`` that no switch-casadi export wrote: all of them without a manifest (a
    user's own Makefile is not ours by its name), else those the manifest does not list."""
    if not folder.is_dir():
        return []
    listed: set[str] = set()
    with suppress(OSError, ValueError, KeyError, TypeError):
        listed = set(json.loads((folder / MANIFEST).read_text())["files"])
    return sorted(name for name in os.listdir(folder) if name != MANIFEST and name not in listed)


@contextmanager
def staged_folder(folder, owned: set[str], *, what: str = "export folder", force: bool = False) -> Iterator[Path]:
    """A fresh folder to write an export into; when the block ends without error its files replace
    ``folder`` (created with its parents) at once. ``owned``: the names an export of this kind writes.

    Refused with an OutputError naming ``what``: a folder holding files no export wrote (unless
    ``force``), a place that cannot be written.
    """
    target = output_dir(folder, what=what, create=False)
    foreign = foreign_files(target)
    if foreign and not force:
        shown = ", ".join(foreign[:3]) + (f" and {len(foreign) - 3} more" if len(foreign) > 3 else "")
        raise OutputError(f"{what} {str(folder)!r} holds files switch-casadi did not write ({shown}); give a new or "
                          "empty folder, or --force to write the export among them")
    try:
        target.parent.mkdir(parents=True, exist_ok=True)
        stage = Path(tempfile.mkdtemp(dir=target.parent, prefix=f".{target.name}.", suffix=".tmp"))
    except OSError as exc:
        raise OutputError(f"{what} {str(folder)!r}: cannot write in {str(target.parent)!r}: "
                          f"{exc.strerror or exc}") from None
    try:
        yield stage
        (stage / MANIFEST).write_text(json.dumps({"files": sorted(owned)}, indent=1) + "\n")
        os.chmod(stage, 0o777 & ~_umask())   # mkdtemp makes 0700
        if foreign or _holds_cwd(target):   # swapping the folder a shell is in would leave it in the old one
            _write_among(stage, target)
        else:
            _swap_in(stage, target)
    except OSError as exc:
        raise OutputError(f"{what} {str(folder)!r}: cannot write: {exc.strerror or exc}") from None
    finally:
        shutil.rmtree(stage, ignore_errors=True)


def _swap_in(stage: Path, target: Path) -> None:
    """``stage`` becomes ``target``; the old content (if any) ends in ``stage``, removed by the caller."""
    if not target.exists() or not any(target.iterdir()):
        os.replace(stage, target)          # onto nothing or an empty folder: one rename
        return
    if _exchange(stage, target):
        return
    old = Path(tempfile.mkdtemp(dir=target.parent, prefix=f".{target.name}.", suffix=".old"))
    os.replace(target, old)
    os.replace(stage, target)
    os.replace(old, stage)


def _exchange(a: Path, b: Path) -> bool:
    """Swap two folders atomically (Linux renameat2); False where the system cannot."""
    renameat2 = getattr(ctypes.CDLL(None, use_errno=True), "renameat2", None)
    if renameat2 is None:
        return False
    return renameat2(_AT_FDCWD, os.fsencode(a), _AT_FDCWD, os.fsencode(b), _RENAME_EXCHANGE) == 0


def _write_among(stage: Path, target: Path) -> None:
    """--force into a folder with other files: each of the export's files renamed over its own name."""
    for path in sorted(stage.iterdir()):
        os.replace(path, target / path.name)


def _holds_cwd(folder: Path) -> bool:
    cwd = Path(os.path.realpath(os.getcwd()))
    return cwd == folder or folder in cwd.parents


def _umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask
