"""The notebooks run end to end on tiny configurations (as in Colab, minus the size).

Each test executes a copy of the notebook in a temporary folder with ``VIGS_NOTEBOOK_TINY=1``
and checks what it computed, not only that no cell failed. The kernel inherits this
process's environment (PYTHONPATH included), and each notebook's install cell does nothing
when vigs_jax is already importable.
"""
import shutil
from pathlib import Path

import pytest

NB = Path(__file__).resolve().parent.parent / "notebooks" / "paper_figures.ipynb"


def _execute(name: str, tmp_path, monkeypatch, **env):
    """Run a copy of notebooks/NAME in tmp_path/notebooks, tiny; returns (executed nb, folder),
    having checked that no cell raised."""
    nbformat = pytest.importorskip("nbformat")
    nbclient = pytest.importorskip("nbclient")
    work = tmp_path / "notebooks"
    work.mkdir()
    shutil.copy(NB.parent / name, work / name)
    monkeypatch.setenv("VIGS_NOTEBOOK_TINY", "1")
    for k, v in env.items():
        monkeypatch.setenv(k, v)
    nb = nbformat.read(work / name, as_version=4)
    nbclient.NotebookClient(nb, timeout=900, kernel_name="python3",
                            resources={"metadata": {"path": str(work)}}).execute()
    outputs = [o for c in nb.cells if c.cell_type == "code" for o in c.get("outputs", [])]
    assert not [o for o in outputs if o.get("output_type") == "error"]
    return nb, work


@pytest.mark.slow  # 115 s; the quickstart notebook runs in CI
def test_paper_figures_notebook_executes(tmp_path, monkeypatch):
    nb, work = _execute(NB.name, tmp_path, monkeypatch, JAX_ENABLE_X64="0")
    figs = sorted(p.name for p in (work / "nb_figures").glob("*.png"))
    assert "fig17_fields.png" in figs and "fig05_etk.png" in figs and len(figs) == 15


@pytest.mark.slow  # 80 s; sweeps and gradients are tested in test_sweep / test_sensitivity
def test_sweeps_and_gradients_notebook_executes(tmp_path, monkeypatch):
    """A 2 x 2 amplitude x frequency sweep and one gradient checked against finite differences."""
    import json

    nb, work = _execute("sweeps_and_gradients.ipynb", tmp_path, monkeypatch)
    assert (work / "nb_sweep_etk.png").stat().st_size > 1000
    rows = (work / "nb_sweep.csv").read_text().strip().splitlines()
    assert len(rows) == 5 and all(r.endswith('"done"') for r in rows[1:])
    check = json.loads((work / "nb_gradient.json").read_text())
    for k in ("vibration.amplitude", "material.restitution"):
        assert check[k]["rel_diff"] < 0.01 and abs(check[k]["reverse"]) > 0


def test_quickstart_notebook_executes(tmp_path, monkeypatch):
    """The demo bed, tiny: a positive E_TK series, a figure and a summary with its keys."""
    import json
    import math

    nb, work = _execute("quickstart.ipynb", tmp_path, monkeypatch)
    assert (work / "quickstart_etk.png").stat().st_size > 1000
    out = json.loads((work / "quickstart_summary.json").read_text())
    # 0.06 s of series at 1e-4 s, all positive: the bed moves from the first interval on
    assert out["n_samples"] >= 500 and out["etk_min_J"] > 0 and out["etk_max_J"] > out["etk_min_J"]
    s = out["summary"]
    for k in ("window_s", "n_cycles", "etk_norm_cycle_mean", "etk_norm_cycle_std", "dominant_frequency_hz",
              "height_above_layer_d"):
        assert k in s, k
    assert s["n_cycles"] >= 1 and math.isfinite(s["etk_norm_cycle_mean"]) and s["etk_norm_cycle_mean"] > 0
    assert s["height_above_layer_d"]["max"] > s["height_above_layer_d"]["mean"] > 0
