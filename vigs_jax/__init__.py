"""vigs_jax: vibration-driven granular beds, dry and immersed, in JAX.

Reproduces and extends Wang, Wei & An, Phys. Fluids 35, 123343 (2023).

The public API, flat (every name has a docstring)::

    cfg = vigs_jax.load("demo")                 # typed, validated config (YAML or bundled name)
    vigs_jax.set_precision(cfg.scene.dtype)     # once, before any array is made
    model = vigs_jax.build(cfg.scene)           # DEM, or DEM + resolved fluid
    res = vigs_jax.simulate(cfg, "demo.h5")     # settle, vibrate, record
    res = vigs_jax.restart("demo.h5", duration=2.0)
    sw = vigs_jax.run_sweep(vigs_jax.load_sweep("sweep_demo"), "sweep.h5")
    s = vigs_jax.sensitivity(model, state, params, wrt=("vibration.amplitude",))
"""
from ._jaxmd import register as _register_jaxmd
from ._platform import configure_xla as _configure_xla

_configure_xla()
_register_jaxmd()  # jax-md's list modules without its 4-6 s package import (_jaxmd.py)

__version__ = "0.1.0"

from ._platform import set_precision  # noqa: E402
from .config import Config, ConfigError, Params, Scene, from_dict, load  # noqa: E402
from .api import (analyze_run, build, ensemble_sensitivity, load_sweep, restart, run_sweep,  # noqa: E402
                  sensitivity, simulate, summarize_run, time_average)
from .errors import Error, SimulationError  # noqa: E402

# jax-md (~3 s to import) only when a state type is asked for: `vigs validate` stays fast
_LAZY = {"open_run": ("vigs_jax.outputs", "open_run"), "State": ("vigs_jax.dem.state", "State"), "CoupledState": ("vigs_jax.models.coupled", "CoupledState"),
         "Model": ("vigs_jax.models.protocol", "Model"), "RunResult": ("vigs_jax.runner", "RunResult")}


def __getattr__(name):
    if name in _LAZY:
        import importlib

        mod, attr = _LAZY[name]
        return getattr(importlib.import_module(mod), attr)
    raise AttributeError(f"module 'vigs_jax' has no attribute {name!r}")

__all__ = ["Config", "ConfigError", "CoupledState", "Error", "Model", "Params", "RunResult", "State", "Scene", "SimulationError", "analyze_run", "build",
           "ensemble_sensitivity", "from_dict", "load", "load_sweep", "open_run", "restart", "run_sweep", "sensitivity",
           "set_precision", "simulate", "summarize_run", "time_average", "__version__"]
