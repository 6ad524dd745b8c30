"""Output files: checked before the work that fills them, written atomically, errors in one line.

Every file the package writes goes through here. ``output_file`` and ``output_dir`` check a path
before a long run (so a typo costs nothing): a folder where a file is expected, a FIFO or device
node, a missing or unwritable folder, an unknown plot format are refused with an ``OutputError``
naming the path. Writes go to a temporary file in the target's folder, then are renamed over it,
so a reader never sees half a file and a full disk leaves the old file as it was. A symbolic link
is written through to its target (the link stays a link).

Folders are created only where the caller says so: output folders (``--out-dir``, ``--plot DIR``)
are created with their parents; a file's folder must already exist.
"""

from __future__ import annotations

import os
import stat
import tempfile
from pathlib import Path

from .errors import OutputError


def output_file(path, *, what: str = "output file", formats: tuple[str, ...] | None = None,
                make_parents: bool = False) -> Path:
    """The path to write for ``path`` (symlinks resolved), after checking a file can be written there.

    formats: allowed extensions without the dot (e.g. the plot formats); None allows any.
    make_parents: create a missing folder (with its parents) instead of refusing.
    """
    shown = _shown(path, what)
    target = Path(os.path.realpath(Path(path).expanduser()))
    if target.exists() or target.is_symlink():
        mode = target.stat().st_mode if target.exists() else 0
        if stat.S_ISDIR(mode):
            raise OutputError(f"{shown} is a folder; give a file name")
        if not stat.S_ISREG(mode):
            raise OutputError(f"{shown} is not a regular file (a FIFO, device or socket); refusing to replace it")
    if formats is not None:
        suffix = target.suffix.lower().lstrip(".")
        if suffix not in formats:
            given = f"extension {target.suffix!r}" if suffix else "no extension"
            raise OutputError(f"{shown} has {given}; use one of: {', '.join('.' + f for f in formats)}")
    _check_folder(target.parent, shown, "create" if make_parents else "exists")
    return target


class OutputPath(str):
    """A path a command will write, as its option gave it (a str), with the option's name: what
    ``check_distinct`` tells apart from the command's inputs."""

    def __new__(cls, text: str, option: str):
        self = super().__new__(cls, text)
        self.option = option
        return self

    def __reduce__(self):   # pickled with its option (a command may hand its arguments to another process)
        return OutputPath, (str(self), self.option)


def check_distinct(outputs: list[OutputPath], inputs: dict[str, str]) -> None:
    """Refuse a command whose output would replace one of its inputs or another of its outputs.

    outputs: the command's output files; inputs: {option: path} of every other path it was
    given. Paths are compared where they lead (symbolic links followed, hard links by inode).
    """
    seen: list[tuple[str, str]] = []
    for out in outputs:
        for option, other in [*seen, *inputs.items()]:
            if _same_file(out, other):
                kind = "output" if (option, other) in seen else "input"
                raise OutputError(f"{out.option} {str(out)!r} would overwrite the {kind} {option} {str(other)!r}; "
                                  "give it another name")
        seen.append((out.option, str(out)))


def _same_file(a: str, b: str) -> bool:
    first, second = Path(a).expanduser(), Path(b).expanduser()
    if os.path.realpath(first) == os.path.realpath(second):
        return True
    try:
        return first.samefile(second)
    except OSError:   # one of them does not exist (yet): only the same path is the same file
        return False


def output_dir(path, *, what: str = "output folder", create: bool = True) -> Path:
    """An output folder: created with its parents if missing; with create=False only checked to be
    creatable (its nearest existing ancestor is a folder a file can be written in)."""
    shown = _shown(path, what)
    folder = Path(os.path.realpath(Path(path).expanduser()))
    _check_folder(folder, shown, "create" if create else "creatable")
    return folder


def plot_formats() -> tuple[str, ...]:
    """File extensions matplotlib can write (png, pdf, svg, ...), without choosing a backend."""
    from matplotlib.backend_bases import FigureCanvasBase
    return tuple(sorted(FigureCanvasBase.get_supported_filetypes()))


def write_text_atomic(path, text: str, *, make_parents: bool = True) -> None:
    write_bytes_atomic(path, text.encode("utf-8"), make_parents=make_parents)


def write_bytes_atomic(path, data: bytes, *, make_parents: bool = True) -> None:
    """Write to a temporary file in the target's folder, then rename it over the target.

    make_parents: create the folder if missing (folders the program owns); user-facing writers pass
    False so that a mistyped folder is an error, not a new folder. The file keeps an existing
    target's permission bits (else the usual 0666 less the umask).
    """
    target = output_file(path, make_parents=make_parents)
    mode = stat.S_IMODE(target.stat().st_mode) if target.exists() else 0o666 & ~_umask()
    tmp = None
    try:
        fd, tmp = tempfile.mkstemp(dir=target.parent, prefix=f".{target.name}.", suffix=".tmp")
        os.chmod(tmp, mode)   # mkstemp makes 0600
        with os.fdopen(fd, "wb") as fh:
            fh.write(data)
            fh.flush()
            os.fsync(fh.fileno())
        os.replace(tmp, target)
    except OSError as exc:
        _discard(tmp)
        raise OutputError(f"cannot write {str(path)!r}: {exc.strerror or exc}") from None
    except BaseException:
        _discard(tmp)
        raise


def _check_folder(folder: Path, shown: str, mode: str) -> None:
    """A file can be made in ``folder``. mode "exists": the folder must exist; "creatable": it exists
    or could be made; "create": it is made (with its parents) if missing."""
    if folder.exists():
        if not folder.is_dir():
            raise OutputError(f"{shown}: {str(folder)!r} is not a folder")
        _probe(folder, shown)
        return
    if mode == "exists":
        raise OutputError(f"{shown}: folder {str(folder)!r} does not exist")
    ancestor = folder
    while not ancestor.exists():
        ancestor = ancestor.parent
    if not ancestor.is_dir():
        raise OutputError(f"{shown}: {str(ancestor)!r} is not a folder")
    _probe(ancestor, shown)
    if mode == "creatable":
        return
    try:
        folder.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise OutputError(f"{shown}: cannot create folder {str(folder)!r}: {exc.strerror or exc}") from None


def _probe(folder: Path, shown: str) -> None:
    """Make and remove a file in ``folder``: the one test of writability that holds for every user
    and file system (permission bits say nothing to root or of a read-only mount)."""
    try:
        fd, tmp = tempfile.mkstemp(dir=folder, prefix=".switch-casadi-probe.", suffix=".tmp")
    except OSError as exc:
        raise OutputError(f"{shown}: cannot write in {str(folder)!r}: {exc.strerror or exc}") from None
    os.close(fd)
    os.unlink(tmp)


def _shown(path, what: str) -> str:
    if path is None or str(path).strip() == "":
        raise OutputError(f"{what}: empty path")
    return f"{what} {str(path)!r}"


def _discard(tmp) -> None:
    if tmp is not None:
        Path(tmp).unlink(missing_ok=True)


def _umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask
