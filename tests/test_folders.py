"""Export folders: staged, then swapped in whole; foreign files refused unless forced."""

import json
from pathlib import Path

import pytest

from switch_casadi import folders
from switch_casadi.errors import OutputError
from switch_casadi.folders import MANIFEST, foreign_files, staged_folder

OWNED = {"a.c", "a.h"}


def export(target, text, **options):
    with staged_folder(target, OWNED, **options) as stage:
        for name in OWNED:
            (stage / name).write_text(f"{name} {text}")


def content(folder):
    return {p.name: p.read_text() for p in folder.iterdir() if p.name != MANIFEST}


@pytest.mark.parametrize("exchange", [True, False], ids=["renameat2", "two renames"])
def test_an_export_replaces_the_last_one_whole(tmp_path, monkeypatch, exchange):
    if not exchange:   # systems without an atomic exchange of two folders
        monkeypatch.setattr(folders, "_exchange", lambda a, b: False)
    target = tmp_path / "out" / "deep"
    export(target, "old")
    export(target, "new")
    assert content(target) == {"a.c": "a.c new", "a.h": "a.h new"}
    assert json.loads((target / MANIFEST).read_text()) == {"files": ["a.c", "a.h"]}
    assert [p.name for p in target.parent.iterdir()] == ["deep"]


def test_an_error_inside_leaves_the_folder_as_it_was(tmp_path):
    target = tmp_path / "out"
    export(target, "old")
    with pytest.raises(RuntimeError, match="compiler died"), staged_folder(target, OWNED) as stage:
        (stage / "a.c").write_text("half")
        raise RuntimeError("compiler died")
    assert content(target) == {"a.c": "a.c old", "a.h": "a.h old"} and [p.name for p in tmp_path.iterdir()] == ["out"]


def test_foreign_files(tmp_path):
    target = tmp_path / "out"
    target.mkdir()
    (target / "a.c").write_text("the user's")          # a name the export uses, but no manifest: not ours
    assert foreign_files(target) == ["a.c"]
    with pytest.raises(OutputError, match=r"holds files switch-casadi did not write \(a.c\)"):
        export(target, "new")
    (target / MANIFEST).write_text("{not json")       # a damaged manifest proves nothing either
    assert foreign_files(target) == ["a.c"]
    export(target, "new", force=True)
    (target / "mine.txt").write_text("kept")
    assert foreign_files(target) == ["mine.txt"]
    export(target, "newer", force=True)
    assert content(target) == {"a.c": "a.c newer", "a.h": "a.h newer", "mine.txt": "kept"}
    assert foreign_files(tmp_path / "missing") == []


def test_a_file_in_the_way_is_refused(tmp_path):
    (tmp_path / "file").write_text("x")
    with pytest.raises(OutputError, match="is not a folder"):
        export(tmp_path / "file", "new")


def test_the_folder_one_is_in_is_updated_in_place(tmp_path, monkeypatch):
    target = tmp_path / "out"
    export(target, "old")
    monkeypatch.chdir(target)
    export(target, "new")
    assert content(target) == {"a.c": "a.c new", "a.h": "a.h new"}
    assert Path.cwd().exists() and (Path.cwd() / "a.c").read_text() == "a.c new"
