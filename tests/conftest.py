"""Precision is chosen once for the whole test session: float64 (x64 on).

float32 code paths are still exercised by scenes whose ``precision`` is
float32: their arrays are created as float32 explicitly.
"""
import os
import sys

sys.path.insert(0, os.path.dirname(__file__))

import vigs_jax  # noqa: E402,F401  (sets XLA flags before jax is imported)
from vigs_jax._platform import set_precision  # noqa: E402

set_precision("float64")
