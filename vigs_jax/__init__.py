"""vigs_jax: vibration-driven granular beds, dry and immersed, in JAX.

Reproduces and extends Wang, Wei & An, Phys. Fluids 35, 123343 (2023).
"""
from ._platform import configure_xla as _configure_xla

_configure_xla()

__version__ = "0.1.0"

from .config import Config, ConfigError, Params, Scene, load, from_dict  # noqa: E402

__all__ = ["Config", "ConfigError", "Params", "Scene", "load", "from_dict", "__version__"]
