"""One dotted naming for parameters: a sweep axis, a preset entry and a sensitivity
``wrt`` all say ``vibration.amplitude``; :data:`PARAM_KEYS` maps each such config key
to the :class:`~vigs_jax.config.Params` field it feeds."""
from __future__ import annotations

from .typed import ConfigError
from .views import Params

PARAM_KEYS: dict[str, str] = {
    "vibration.amplitude": "amplitude",           # a [m]
    "vibration.frequency": "frequency",           # f [Hz]
    "material.youngs_modulus": "youngs_modulus",  # Y [Pa]
    "material.poisson_ratio": "poisson_ratio",    # [-]
    "material.restitution": "restitution",        # [-]
    "material.friction": "friction",              # [-]
    "material.rolling_friction": "rolling_friction",  # [-]
    "material.density": "density",                # sphere density [kg/m^3]
    "time.dt": "dt",                              # DEM step [s]
    "gravity": "gravity",                         # [m/s^2] (a 3-vector in Params)
    "fluid.density": "fluid_density",             # rho_f [kg/m^3]
    "fluid.viscosity": "viscosity",               # kinematic nu [m^2/s]
}
# Params.ramp_time has no config key of its own (it is vibration.ramp_cycles / frequency):
# it is reachable only by its bare field name


def param_field(key: str) -> str:
    """The Params field of a dotted config key ('vibration.amplitude' -> 'amplitude');
    a bare Params field name ('amplitude') is accepted as itself for old callers."""
    if key in PARAM_KEYS:
        return PARAM_KEYS[key]
    if key in Params._fields:
        return key
    raise ConfigError(f"'{key}' is not a parameter key (allowed: {', '.join(PARAM_KEYS)}; "
                      f"or a Params field: {', '.join(Params._fields)})")
