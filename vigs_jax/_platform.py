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


def configure_xla() -> bool:
    """Add the YNNPACK flag to XLA_FLAGS if jax is not yet imported. Returns True if set."""
    if "jax" in sys.modules:
        return False
    flags = os.environ.get("XLA_FLAGS", "")
    if _YNN_FLAG in flags:
        return False
    os.environ["XLA_FLAGS"] = (flags + f" {_YNN_FLAG}={_YNN_VALUE}").strip()
    return True


def set_precision(dtype: str) -> None:
    """Enable x64 for 'float64' (call once, at the entry point, before any array work)."""
    import jax

    want = dtype == "float64"
    if bool(jax.config.jax_enable_x64) != want:
        jax.config.update("jax_enable_x64", want)
