"""Output paths: refused in one line before any work, written atomically, symlinks written through."""

import errno
import os
import pickle
import stat
from pathlib import Path

import pytest

from switch_casadi.errors import OutputError, SwitchCasadiError
from switch_casadi.io import output_dir, output_file, plot_formats, write_bytes_atomic, write_text_atomic


def one_line(exc_info) -> str:
    text = str(exc_info.value)
    assert "\n" not in text and isinstance(exc_info.value, SwitchCasadiError)
    return text


def test_refuses_what_is_not_a_writable_file(tmp_path):
    with pytest.raises(OutputError, match="is a folder") as info:
        output_file(tmp_path)
    assert str(tmp_path) in one_line(info)
    fifo = tmp_path / "pipe.csv"
    os.mkfifo(fifo)
    with pytest.raises(OutputError, match="not a regular file"):
        output_file(fifo)
    with pytest.raises(OutputError, match="not a regular file"):
        write_text_atomic("/dev/null", "x")
    assert stat.S_ISFIFO(fifo.stat().st_mode) and stat.S_ISCHR(os.stat("/dev/null").st_mode)   # left alone
    with pytest.raises(OutputError, match=r"folder .* does not exist"):
        output_file(tmp_path / "no" / "such" / "x.csv")
    (tmp_path / "plain").write_text("")
    with pytest.raises(OutputError, match="is not a folder"):
        output_file(tmp_path / "plain" / "x.csv")
    with pytest.raises(OutputError, match="empty path"):
        output_file("")


def test_unwritable_folder(tmp_path):
    if Path("/sys").is_dir():   # no file can be made there, whoever runs the test
        with pytest.raises(OutputError, match="cannot write in '/sys'"):
            output_file("/sys/switch_casadi_test.csv")
    if os.geteuid() != 0:
        locked = tmp_path / "locked"
        locked.mkdir(mode=0o500)
        with pytest.raises(OutputError, match="cannot write in"):
            output_file(locked / "x.csv")


def test_plot_formats():
    assert {"png", "pdf", "svg"} <= set(plot_formats())
    with pytest.raises(OutputError, match=r"extension '\.xyz'; use one of: .*\.png"):
        output_file("fig.xyz", formats=plot_formats())
    with pytest.raises(OutputError, match="has no extension"):
        output_file("fig", formats=plot_formats())
    assert output_file("fig.PDF", formats=plot_formats()).name == "fig.PDF"


def test_missing_folders_created_only_when_asked(tmp_path):
    with pytest.raises(OutputError, match="does not exist"):
        write_text_atomic(tmp_path / "new" / "x.txt", "a", make_parents=False)
    assert not (tmp_path / "new").exists()
    assert output_dir(tmp_path / "a" / "b", create=False) == tmp_path / "a" / "b"
    assert not (tmp_path / "a").exists()     # only checked
    output_dir(tmp_path / "a" / "b")
    assert (tmp_path / "a" / "b").is_dir()
    (tmp_path / "file").write_text("")
    with pytest.raises(OutputError, match="is not a folder"):
        output_dir(tmp_path / "file" / "sub", create=False)
    with pytest.raises(OutputError, match="is not a folder"):
        output_dir(tmp_path / "file")


def test_symlink_written_through(tmp_path):
    target = tmp_path / "target.toml"
    target.write_text("old")
    target.chmod(0o640)
    link = tmp_path / "link.toml"
    link.symlink_to(target)
    write_text_atomic(link, "new", make_parents=False)
    assert link.is_symlink() and target.read_text() == "new" and link.read_text() == "new"
    assert stat.S_IMODE(target.stat().st_mode) == 0o640    # the file keeps its permissions
    dangling = tmp_path / "dangling.csv"
    dangling.symlink_to(tmp_path / "made.csv")
    write_text_atomic(dangling, "x", make_parents=False)
    assert dangling.is_symlink() and (tmp_path / "made.csv").read_text() == "x"


def test_full_disk_keeps_the_old_file_and_leaves_no_debris(tmp_path, monkeypatch):
    path = tmp_path / "out.csv"
    path.write_text("previous result")

    def full(fd):
        raise OSError(errno.ENOSPC, "No space left on device")
    monkeypatch.setattr(os, "fsync", full)
    with pytest.raises(OutputError, match=r"cannot write .*out\.csv.*: No space left on device") as info:
        write_bytes_atomic(path, b"new result" * 1000)
    one_line(info)
    assert path.read_text() == "previous result"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["out.csv"]


def test_an_output_may_not_be_an_input_or_another_output(tmp_path):
    """`simulate --params mine.toml --out mine.toml` replaced the parameter file with CSV."""
    from switch_casadi.io import OutputPath, check_distinct
    mine = tmp_path / "mine.toml"
    mine.write_text("[motor]\n")
    (tmp_path / "link.toml").symlink_to(mine)
    os.link(mine, tmp_path / "hard.toml")
    out = OutputPath(str(mine), "--out")
    with pytest.raises(OutputError, match=r"--out '.*mine.toml' would overwrite the input --params '.*mine.toml'"):
        check_distinct([out], {"--params": str(mine)})
    for other in ("link.toml", "hard.toml"):                     # where the paths lead, not how they are spelled
        with pytest.raises(OutputError, match="would overwrite the input"):
            check_distinct([OutputPath(str(tmp_path / other), "--out")], {"--params": str(mine)})
    plot = OutputPath(str(tmp_path / "x" / ".." / "same.png"), "--plot")
    (tmp_path / "x").mkdir()
    with pytest.raises(OutputError, match=r"--plot .* would overwrite the output --out '.*same.png'"):
        check_distinct([OutputPath(str(tmp_path / "same.png"), "--out"), plot], {})
    check_distinct([OutputPath(str(tmp_path / "a.csv"), "--out"), OutputPath(str(tmp_path / "a.png"), "--plot")],
                   {"--params": str(mine)})                      # distinct paths: nothing to refuse
    assert mine.read_text() == "[motor]\n"
    again = pickle.loads(pickle.dumps(out))                      # a command's arguments may go to another process
    assert (again, again.option) == (str(mine), "--out")
