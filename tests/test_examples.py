"""The shipped examples: the demo sweep file and the notebooks' imports (no jax backend needed)."""
import re
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent


def test_sweep_demo_loads_as_four_demo_cases():
    import vigs_jax

    sw = vigs_jax.load_sweep(ROOT / "configs" / "sweep_demo.yaml")
    assert len(sw.configs) == 4
    cases = [(c.raw["vibration"]["amplitude"], c.raw["vibration"]["frequency"]) for c in sw.configs]
    assert cases == [(0.006, 40.0), (0.006, 50.0), (0.01, 40.0), (0.01, 50.0)]   # the first key varies slowest
    assert all(c.scene.n_particles == 300 and c.run.duration == pytest.approx(0.3) for c in sw.configs)
    # the package's bundled configs are the same files (vigs_jax/configs -> ../configs)
    assert (ROOT / "vigs_jax" / "configs" / "sweep_demo.yaml").read_text() == \
        (ROOT / "configs" / "sweep_demo.yaml").read_text()


@pytest.mark.parametrize("name", ["quickstart", "sweeps_and_gradients", "paper_figures"])
def test_notebooks_use_only_the_public_api(name):
    nbformat = pytest.importorskip("nbformat")
    import vigs_jax

    nb = nbformat.read(ROOT / "notebooks" / f"{name}.ipynb", as_version=4)
    src = "\n".join(c.source for c in nb.cells if c.cell_type == "code")
    # no private names, no submodule imports except the `vigs` command's entry point
    assert not re.search(r"\b_\w+\b", " ".join(re.findall(r"vigs_jax[\w.]*(?:\s+import\s+[\w, ]+)?", src)))
    assert set(re.findall(r"from vigs_jax\.(\w+)", src)) <= {"cli"}
    used = set(re.findall(r"vigs_jax\.(\w+)\(", src))
    assert used and used <= set(vigs_jax.__all__), used - set(vigs_jax.__all__)
    assert "VIGS_NOTEBOOK_TINY" in src and "pyproject.toml" in src    # CI size; the install cell's guard
