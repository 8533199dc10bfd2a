"""notebooks/paper_figures.ipynb runs end to end on a tiny configuration (as in Colab, minus the size)."""
import shutil
from pathlib import Path

import pytest

NB = Path(__file__).resolve().parent.parent / "notebooks" / "paper_figures.ipynb"


def test_paper_figures_notebook_executes(tmp_path, monkeypatch):
    nbformat = pytest.importorskip("nbformat")
    nbclient = pytest.importorskip("nbclient")
    work = tmp_path / "notebooks"
    work.mkdir()
    shutil.copy(NB, work / NB.name)
    monkeypatch.setenv("VIGS_NOTEBOOK_TINY", "1")
    monkeypatch.setenv("JAX_ENABLE_X64", "0")
    nb = nbformat.read(work / NB.name, as_version=4)
    nbclient.NotebookClient(nb, timeout=900, kernel_name="python3",
                            resources={"metadata": {"path": str(work)}}).execute()
    figs = sorted(p.name for p in (work / "nb_figures").glob("*.png"))
    assert "fig17_fields.png" in figs and "fig05_etk.png" in figs and len(figs) == 15
    outputs = [o for c in nb.cells if c.cell_type == "code" for o in c.get("outputs", [])]
    assert not [o for o in outputs if o.get("output_type") == "error"]


def test_sweeps_and_gradients_notebook_executes(tmp_path, monkeypatch):
    """A 2 x 2 amplitude x frequency sweep and one gradient checked against finite differences."""
    import json

    nbformat = pytest.importorskip("nbformat")
    nbclient = pytest.importorskip("nbclient")
    src = NB.parent / "sweeps_and_gradients.ipynb"
    work = tmp_path / "notebooks"
    work.mkdir()
    shutil.copy(src, work / src.name)
    monkeypatch.setenv("VIGS_NOTEBOOK_TINY", "1")
    nb = nbformat.read(work / src.name, as_version=4)
    nbclient.NotebookClient(nb, timeout=900, kernel_name="python3",
                            resources={"metadata": {"path": str(work)}}).execute()
    outputs = [o for c in nb.cells if c.cell_type == "code" for o in c.get("outputs", [])]
    assert not [o for o in outputs if o.get("output_type") == "error"]
    assert (work / "nb_sweep_etk.png").stat().st_size > 1000
    rows = (work / "nb_sweep.csv").read_text().strip().splitlines()
    assert len(rows) == 5 and all(r.endswith('"done"') for r in rows[1:])
    check = json.loads((work / "nb_gradient.json").read_text())
    for k in ("amplitude", "restitution"):
        assert check[k]["rel_diff"] < 0.01 and abs(check[k]["reverse"]) > 0
