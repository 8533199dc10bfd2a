"""Process-wide XLA settings, applied once before jax is imported.

jaxlib 0.10.x on CPU hands small reductions and dots to YNNPACK by default,
which tripled the cost of a DEM step on the reference machine. We disable those
fusions unless the user already chose a value for that flag in XLA_FLAGS.
Precision (x64) is not touched here: it is chosen once at the entry point
(CLI or conftest) with :func:`set_precision`.
"""
from __future__ import annotations

import os
import sys

_YNN_FLAG = "--xla_cpu_experimental_ynn_fusion_type"
_YNN_VALUE = "-reduce,-dot,-individual_dot"


def _backends_started() -> bool:
    """Whether jax has already created its backends (XLA_FLAGS are read then, not at import)."""
    if "jax" not in sys.modules:
        return False
    try:
        from jax._src import xla_bridge

        return bool(getattr(xla_bridge, "_backends", {}))
    except Exception:  # a jax without that private name: assume started (warn rather than guess)
        return True


def configure_xla() -> bool:
    """Add the YNNPACK flag to XLA_FLAGS unless the user set it. Returns True if set.

    XLA reads the flags when jax first creates its backends, not at ``import jax``,
    so the flag is applied whenever no array has been made yet. If jax already
    started its CPU backend without it, a warning says what it costs and how to fix it.
    """
    flags = os.environ.get("XLA_FLAGS", "")
    if _YNN_FLAG in flags:
        return False
    if _backends_started():
        import warnings

        warnings.warn("vigs_jax was imported after jax created its backends, so the CPU flag "
                      f"{_YNN_FLAG}={_YNN_VALUE} is not applied (the DEM step costs up to 3x more on CPU); "
                      "import vigs_jax before making any jax array, or set it in XLA_FLAGS",
                      RuntimeWarning, stacklevel=3)
        return False
    os.environ["XLA_FLAGS"] = (flags + f" {_YNN_FLAG}={_YNN_VALUE}").strip()
    return True


def set_precision(dtype: str) -> None:
    """Enable x64 for 'float64', disable it for 'float32' (call once, at the entry point,
    before any array work: a scene's arrays are made in its precision, and
    ``vigs_jax.build`` refuses a float64 scene while x64 is off)."""
    if dtype not in ("float32", "float64"):
        raise ValueError(f"precision = {dtype!r} must be 'float32' or 'float64'")
    import jax

    want = dtype == "float64"
    if bool(jax.config.jax_enable_x64) != want:
        jax.config.update("jax_enable_x64", want)
