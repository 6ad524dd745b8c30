"""Every notebook in notebooks/ executes top to bottom, and every cell that plots shows its figure.

A cell plots when it calls a figure function of the package (``*_figure(``, ``.plot(`` of a result) or
matplotlib (``plt.``, ``ax.plot``, ...); it must then produce an image output, which fails when a
module picks a non-interactive backend at import. The notebooks are committed with their outputs so
they read on a repository page; the test executes a fresh copy, with SWITCH_CASADI_NOTEBOOK_QUICK=1 in
the kernel's environment: a notebook with a long sweep then runs fewer of its points (notebook 03: three
throw times instead of five; notebook 05: one profile likelihood instead of two), every check on each
point unchanged.
"""

import re
from pathlib import Path

import pytest

NOTEBOOKS = sorted((Path(__file__).parent.parent / "notebooks").glob("*.ipynb"))
PLOTS = re.compile(r"\w_figure\(|\bplt\.|\.plot\(|\.semilogx\(|\.semilogy\(|\.loglog\(|\.bar\(|\.hist\(|"
                   r"\.scatter\(|\.step\(|subplots\(|bode_plot\(|nyquist_plot\(")


def plotting_cells(nb):
    return [c for c in nb.cells if c.cell_type == "code" and PLOTS.search(c.source)]


def images(cell) -> int:
    return sum("image/png" in out.get("data", {}) or "image/svg+xml" in out.get("data", {})
               for out in cell.get("outputs", []))


def test_the_plotting_cell_pattern():
    nbformat = pytest.importorskip("nbformat")
    cells = [nbformat.v4.new_code_cell(s) for s in ('bode_figure(sys, red);', 'fig, ax = plt.subplots()',
                                                     'res.plot("x.png")', 'print(sys.nstates)', 'x = np.ones(3)')]
    assert [bool(PLOTS.search(c.source)) for c in cells] == [True, True, True, False, False]


@pytest.mark.slow
@pytest.mark.parametrize("path", NOTEBOOKS, ids=[p.name for p in NOTEBOOKS])
def test_notebook_executes_and_shows_its_figures(path, tmp_path, monkeypatch):
    nbformat = pytest.importorskip("nbformat")
    nbclient = pytest.importorskip("nbclient")
    monkeypatch.setenv("SWITCH_CASADI_NOTEBOOK_QUICK", "1")   # the kernel inherits it
    nb = nbformat.read(path, as_version=4)
    client = nbclient.NotebookClient(nb, timeout=600, kernel_name="python3",
                                     resources={"metadata": {"path": str(tmp_path)}})
    client.execute()
    assert any(cell.get("outputs") for cell in nb.cells if cell.cell_type == "code")
    blank = [c.source.splitlines()[0] for c in plotting_cells(nb) if images(c) == 0]
    assert not blank, f"{path.name}: plotting cells without a figure: {blank}"
