"""Scene configuration: YAML loading, validation, and the Scene / Params split.

A config file has these sections (all lengths in m, times in s, SI throughout)::

    scene:     particles {count, diameter}, container {radius, height},
               wall {enabled, height}, neighbor {skin, capacity_multiplier},
               rolling_model (none|cdt|epsd2), limit_force, tangential_damping,
               count_split_height, max_overlap
    material:  density, youngs_modulus, poisson_ratio, restitution, friction,
               rolling_friction
    vibration: amplitude, frequency, ramp_cycles
    gravity:   magnitude along -Y (float) or a 3-vector
    time:      dt, duration
    output:    snapshot_rate, series_interval, chunk_snapshots
    initial:   seed, fill_fraction, settle_ke, settle_max_time, packing
    fluid:     enabled, density, viscosity (kinematic), cells_per_diameter,
               coupling_interval, ddt_voidfraction, ib_iterations, max_cfl, field_rate
    precision: float32 | float64

A dry scene (``fluid.enabled: false``, the default) has ``Scene.fluid = None``
and traces no fluid code at all.

Everything that fixes array shapes or the code path goes into the hashable
:class:`Scene` (changing it recompiles); everything a user sweeps or
differentiates goes into :class:`Params`, a pytree of arrays (vmap/grad without
recompiling). Driver options (duration, output rates, packing) go into
:class:`RunOptions`. Validation happens here, on the host, before any compile.
"""
from __future__ import annotations

import copy
import dataclasses
import math
from pathlib import Path
from typing import Any, NamedTuple

import numpy as np
import yaml

CONFIG_DIR = Path(__file__).resolve().parent / "configs"


class ConfigError(ValueError):
    """A config value is missing, unknown, of the wrong type or non-physical."""


# Defaults: the paper's Table I, dry (VDGS). Every key a user may set is here;
# anything else is rejected as unknown.
DEFAULTS: dict[str, Any] = {
    "scene": {
        "particles": {"count": 800, "diameter": 0.01},
        "container": {"radius": 0.075, "height": 0.2},
        "wall": {"enabled": True, "height": 0.02},
        "neighbor": {"skin": 0.003, "capacity_multiplier": 1.3},
        "rolling_model": "cdt",
        "limit_force": False,
        "tangential_damping": True,
        "count_split_height": 0.05,
        "max_overlap": 0.3,
    },
    "material": {
        "density": 2500.0,
        "youngs_modulus": 5.0e7,
        "poisson_ratio": 0.45,
        "restitution": 0.95,
        "friction": 0.5,
        "rolling_friction": 0.03,
    },
    "vibration": {"amplitude": 0.01, "frequency": 50.0, "ramp_cycles": 0.0},
    "gravity": 9.81,
    "time": {"dt": 1.0e-5, "duration": 3.0},
    "output": {"snapshot_rate": 400.0, "series_interval": 1.0e-4, "chunk_snapshots": 20},
    "initial": {
        "seed": 0,
        "fill_fraction": 0.25,
        "settle_ke": 1.0e-8,
        "settle_max_time": 1.5,
        "packing": None,
    },
    "fluid": {
        "enabled": False,
        "density": 1000.0,           # rho_f [kg/m^3] (Table I: water)
        "viscosity": 1.0e-6,         # kinematic nu [m^2/s]
        "cells_per_diameter": 8,     # d / dx (Table I: d/8)
        "coupling_interval": 15,     # DEM steps per fluid step (Table I)
        "ddt_voidfraction": False,   # d(alpha)/dt in the second projection (CFDEM useDDTvoidfraction,
                                     # opt-in there too; off: see coupling.py)
        "ib_iterations": 1,          # correction + projection passes (1 = cfdemSolverIB; docs/vigs.md)
        "max_cfl": 1.0,              # guard: stop when max|u| dt_f / dx exceeds this
        "field_rate": 0.0,           # fluid-field snapshots per second (0 = none)
    },
    "precision": "float32",
}

_TYPES = {  # expected python types of leaves (None = optional path/string)
    "count": int, "seed": int, "chunk_snapshots": int,
    "cells_per_diameter": int, "coupling_interval": int, "ddt_voidfraction": bool,
    "ib_iterations": int,
    "enabled": bool, "limit_force": bool, "tangential_damping": bool,
    "rolling_model": str, "precision": str, "packing": (str, type(None)),
    "gravity": (float, list),
}
_CHOICES = {"rolling_model": ("none", "cdt", "epsd2"), "precision": ("float32", "float64")}


@dataclasses.dataclass(frozen=True)
class Scene:
    """Static structure of a scene (hashable; a change may recompile).

    Attributes:
      n_particles: number of free spheres N.
      radius: sphere radius [m] (monodisperse, d/2).
      cyl_radius, cyl_height: container radius R and height H [m]; axis along Y,
        bottom lid at y = 0, top lid at y = H, side wall at sqrt(x^2+z^2) = R.
      wall_layer: whether the vibrating layer of spheres exists.
      wall_height: mean centre height of the vibrating layer [m].
      skin: neighbour-list skin [m]; the list is rebuilt when any sphere moved
        more than skin/2 since the last build.
      capacity_multiplier: neighbour-list slack over the occupancy at allocation.
      rolling_model: 'none', 'cdt' or 'epsd2'.
      limit_force: clip attractive normal force to zero (LIGGGHTS limitForce).
      tangential_damping: apply gamma_t in the sticking regime (LIGGGHTS default on).
      count_split_height: height [m] that splits particle-particle collision
        counts into "low" and "high" (paper Fig. 8: 5 d).
      max_overlap: overlap guard as a fraction of d; a run stops above it.
      dtype: 'float32' or 'float64'.
      fluid: :class:`FluidScene` of an immersed scene, None when dry.
    """

    n_particles: int
    radius: float
    cyl_radius: float
    cyl_height: float
    wall_layer: bool
    wall_height: float
    skin: float
    capacity_multiplier: float
    rolling_model: str
    limit_force: bool
    tangential_damping: bool
    count_split_height: float
    max_overlap: float
    dtype: str
    fluid: "FluidScene | None" = None

    @property
    def diameter(self) -> float:
        return 2.0 * self.radius


@dataclasses.dataclass(frozen=True)
class FluidScene:
    """Static structure of the resolved fluid (hashable).

    Attributes:
      shape: cells (nx, ny, nz) of the box bounding the cylinder.
      dx: cell size [m]; origin: lower corner (-nx dx/2, 0, -nz dx/2) [m].
      coupling_interval: DEM steps per fluid step.
      ddt_voidfraction: include d(alpha)/dt in the second projection (CFDEM).
      ib_iterations: velocity-correction + projection passes per fluid step.
      max_cfl: CFL guard.
    """

    shape: tuple
    dx: float
    origin: tuple
    coupling_interval: int
    ddt_voidfraction: bool
    ib_iterations: int
    max_cfl: float


class Params(NamedTuple):
    """Traced parameters (a pytree of scalar arrays; batch them for vmap).

    Attributes (SI units):
      amplitude [m], frequency [Hz]: wall motion y = y0 + a sin(2 pi f t).
      ramp_time [s]: the amplitude rises smoothly from 0 over this time (0 = start
        at full amplitude, the paper's protocol).
      youngs_modulus [Pa], poisson_ratio [-]: one material for spheres and walls.
      restitution [-], friction [-], rolling_friction [-].
      density [kg/m^3] of the spheres.
      dt [s]: DEM time step.
      gravity [m/s^2]: 3-vector, shape (3,).
      fluid_density [kg/m^3], viscosity [m^2/s] (kinematic): the liquid of an
        immersed scene (unused when dry).
    """

    amplitude: Any
    frequency: Any
    youngs_modulus: Any
    poisson_ratio: Any
    restitution: Any
    friction: Any
    rolling_friction: Any
    density: Any
    dt: Any
    gravity: Any
    fluid_density: Any = 0.0
    viscosity: Any = 0.0
    ramp_time: Any = 0.0

    def replace(self, **kw) -> "Params":
        return self._replace(**kw)


@dataclasses.dataclass(frozen=True)
class RunOptions:
    """Driver options: how long to run and what to record.

    Attributes:
      duration: simulated vibration time [s].
      snapshot_rate: particle snapshots per second [Hz].
      series_interval: interval of the E_TK / collision-count series [s].
      chunk_snapshots: snapshots per compiled chunk (host I/O granularity).
      seed, fill_fraction: random insertion (seeded) and its packing fraction.
      settle_ke: settling stops when E_TK / N falls below this [J].
      settle_max_time: settling gives up (with a warning) after this time [s].
      packing: optional path of a saved settled packing to reuse.
    """

    duration: float
    snapshot_rate: float
    series_interval: float
    chunk_snapshots: int
    seed: int
    fill_fraction: float
    settle_ke: float
    settle_max_time: float
    packing: str | None


@dataclasses.dataclass(frozen=True)
class Config:
    """A validated configuration: the raw dict (for embedding) and its three views."""

    raw: dict
    scene: Scene
    params: Params
    run: RunOptions

    def to_yaml(self) -> str:
        return yaml.safe_dump(self.raw, sort_keys=False)

    def steps_per_series(self) -> int:
        return _ratio("output.series_interval", self.run.series_interval, "time.dt", float(self.params.dt))

    def snapshots_per_field(self) -> int:
        """Particle snapshots per fluid-field snapshot (0 = no fields)."""
        rate = self.raw["fluid"]["field_rate"]
        if self.scene.fluid is None or rate == 0:
            return 0
        return _ratio("1/fluid.field_rate", 1.0 / rate, "1/output.snapshot_rate", 1.0 / self.run.snapshot_rate)

    def series_per_snapshot(self) -> int:
        return _ratio("1/output.snapshot_rate", 1.0 / self.run.snapshot_rate,
                      "output.series_interval", self.run.series_interval)


def _ratio(key_a: str, a: float, key_b: str, b: float) -> int:
    n = a / b
    k = int(round(n))
    if k < 1 or abs(n - k) > 1e-6 * max(1.0, n):
        raise ConfigError(f"{key_a} = {a:g} must be a whole multiple of {key_b} = {b:g} (ratio {n:g})")
    return k


def _merge(defaults: dict, user: dict, prefix: str = "", check=None) -> dict:
    """``defaults`` updated by ``user``: unknown keys and non-mappings refused, each user
    leaf passed through ``check(key, leaf, value, default)`` (default :func:`_check_type`)."""
    check = _check_type if check is None else check
    out = copy.deepcopy(defaults)
    for k, v in user.items():
        key = f"{prefix}{k}"
        if k not in defaults:
            raise ConfigError(f"unknown key '{key}' (allowed here: {', '.join(defaults)})")
        if isinstance(defaults[k], dict):
            if not isinstance(v, dict):
                raise ConfigError(f"'{key}' must be a mapping, got {v!r}")
            out[k] = _merge(defaults[k], v, key + ".", check)
        else:
            out[k] = check(key, k, v, defaults[k])
    return out


def _check_type(key: str, leaf: str, v: Any, default: Any) -> Any:
    want = _TYPES.get(leaf, float)
    if want is float:
        if isinstance(v, bool) or not isinstance(v, (int, float)):
            raise ConfigError(f"'{key}' must be a number, got {v!r}")
        v = float(v)
        if not math.isfinite(v):
            raise ConfigError(f"'{key}' must be finite, got {v!r}")
        return v
    if want is int and (isinstance(v, bool) or not isinstance(v, int)):
        raise ConfigError(f"'{key}' must be an integer, got {v!r}")
    if want is bool and not isinstance(v, bool):
        raise ConfigError(f"'{key}' must be true or false, got {v!r}")
    if want is str and not isinstance(v, str):
        raise ConfigError(f"'{key}' must be a string, got {v!r}")
    if leaf == "gravity":
        if isinstance(v, bool) or not isinstance(v, (int, float, list)):
            raise ConfigError(f"'gravity' must be a number or a 3-vector, got {v!r}")
        if isinstance(v, list) and (len(v) != 3 or not all(isinstance(x, (int, float)) for x in v)):
            raise ConfigError(f"'gravity' as a vector must have 3 numbers, got {v!r}")
        return [float(x) for x in v] if isinstance(v, list) else float(v)
    if isinstance(want, tuple) and not isinstance(v, want):
        raise ConfigError(f"'{key}' has the wrong type: {v!r}")
    if leaf in _CHOICES and v not in _CHOICES[leaf]:
        raise ConfigError(f"'{key}' = {v!r} is not one of {_CHOICES[leaf]}")
    return v


def _require(cond: bool, key: str, value: Any, limit: str) -> None:
    if not cond:
        raise ConfigError(f"'{key}' = {value!r} is out of range: must be {limit}")


def hertz_collision_time(m_eff: float, r_eff: float, y_eff: float, v: float) -> float:
    """Exact Hertz collision time t_c = 2.868 (m*^2 / (R* Y*^2 v))^(1/5) [s]."""
    return 2.868 * (m_eff**2 / (r_eff * y_eff**2 * v)) ** 0.2


def collision_time_limit(raw: dict) -> tuple[float, float]:
    """(t_c, v) for the paper's dt rule: the shorter of the particle-particle and
    particle-wall Hertz collision times at the wall's velocity amplitude 2 pi f a."""
    s, m = raw["scene"], raw["material"]
    d = s["particles"]["diameter"]
    mass = m["density"] * math.pi * d**3 / 6.0
    y_eff = m["youngs_modulus"] / (2.0 * (1.0 - m["poisson_ratio"] ** 2))
    v = 2.0 * math.pi * raw["vibration"]["frequency"] * raw["vibration"]["amplitude"]
    v = max(v, math.sqrt(2.0 * 9.81 * d))  # a resting bed still sees drop impacts
    t_pp = hertz_collision_time(mass / 2, d / 4, y_eff, v)
    t_pw = hertz_collision_time(mass, d / 2, y_eff, v)
    return min(t_pp, t_pw), v


def validate(raw: dict) -> None:
    """Reject non-physical values with the key, the value and the limit."""
    s, m, vib, t, o, ini = (raw[k] for k in ("scene", "material", "vibration", "time", "output", "initial"))
    p, c, w, nb = s["particles"], s["container"], s["wall"], s["neighbor"]
    d = p["diameter"]
    _require(p["count"] >= 1, "scene.particles.count", p["count"], ">= 1")
    _require(d > 0, "scene.particles.diameter", d, "> 0")
    _require(c["radius"] > d, "scene.container.radius", c["radius"], f"> diameter ({d})")
    _require(c["height"] > 2 * d, "scene.container.height", c["height"], f"> 2 diameters ({2 * d})")
    _require(nb["skin"] > 0, "scene.neighbor.skin", nb["skin"], "> 0")
    _require(nb["skin"] <= d, "scene.neighbor.skin", nb["skin"], f"<= diameter ({d})")
    _require(nb["capacity_multiplier"] >= 1.0, "scene.neighbor.capacity_multiplier", nb["capacity_multiplier"], ">= 1")
    _require(0 < s["max_overlap"] <= 0.5, "scene.max_overlap", s["max_overlap"], "in (0, 0.5] (fraction of d)")
    _require(m["density"] > 0, "material.density", m["density"], "> 0")
    _require(m["youngs_modulus"] > 0, "material.youngs_modulus", m["youngs_modulus"], "> 0")
    _require(0 <= m["poisson_ratio"] < 0.5, "material.poisson_ratio", m["poisson_ratio"], "in [0, 0.5)")
    _require(0 < m["restitution"] <= 1, "material.restitution", m["restitution"], "in (0, 1]")
    _require(m["friction"] >= 0, "material.friction", m["friction"], ">= 0")
    _require(m["rolling_friction"] >= 0, "material.rolling_friction", m["rolling_friction"], ">= 0")
    _require(vib["amplitude"] >= 0, "vibration.amplitude", vib["amplitude"], ">= 0")
    _require(vib["frequency"] >= 0, "vibration.frequency", vib["frequency"], ">= 0")
    _require(vib["ramp_cycles"] >= 0, "vibration.ramp_cycles", vib["ramp_cycles"], ">= 0")
    if w["enabled"]:
        lo = vib["amplitude"] + d / 2
        _require(w["height"] >= lo, "scene.wall.height", w["height"],
                 f">= amplitude + d/2 = {lo:g} (the layer must not pass through the bottom lid)")
        hi = c["height"] - vib["amplitude"] - 1.5 * d
        _require(w["height"] <= hi, "scene.wall.height", w["height"], f"<= {hi:g} (room for the bed above it)")
    _require(t["dt"] > 0, "time.dt", t["dt"], "> 0")
    _require(t["duration"] >= 0, "time.duration", t["duration"], ">= 0")
    tc, v = collision_time_limit(raw)
    _require(t["dt"] <= tc / 10, "time.dt", t["dt"],
             f"<= t_c/10 = {tc / 10:.4g} s (Hertz collision time t_c = {tc:.4g} s at impact speed {v:.3g} m/s)")
    _require(o["snapshot_rate"] > 0, "output.snapshot_rate", o["snapshot_rate"], "> 0")
    _require(o["series_interval"] > 0, "output.series_interval", o["series_interval"], "> 0")
    _require(o["chunk_snapshots"] >= 1, "output.chunk_snapshots", o["chunk_snapshots"], ">= 1")
    _require(0 < ini["fill_fraction"] <= 0.35, "initial.fill_fraction", ini["fill_fraction"],
             "in (0, 0.35] (random sequential insertion jams near 0.38)")
    _require(ini["settle_ke"] > 0, "initial.settle_ke", ini["settle_ke"], "> 0")
    _require(ini["settle_max_time"] >= 0, "initial.settle_max_time", ini["settle_max_time"], ">= 0")
    g = raw["gravity"]
    gv = [0.0, -g, 0.0] if isinstance(g, float) else g
    _require(all(math.isfinite(x) for x in gv), "gravity", g, "finite")
    if raw["fluid"]["enabled"]:
        validate_fluid(raw)


def fluid_cell_size(raw: dict) -> float:
    return raw["scene"]["particles"]["diameter"] / raw["fluid"]["cells_per_diameter"]


def validate_fluid(raw: dict) -> None:
    """Fluid limits: grid fits the container, explicit viscous and advective stability."""
    fl, c = raw["fluid"], raw["scene"]["container"]
    _require(fl["density"] > 0, "fluid.density", fl["density"], "> 0")
    _require(fl["viscosity"] > 0, "fluid.viscosity", fl["viscosity"], "> 0 (kinematic, m^2/s)")
    _require(fl["cells_per_diameter"] >= 2, "fluid.cells_per_diameter", fl["cells_per_diameter"], ">= 2")
    _require(fl["coupling_interval"] >= 1, "fluid.coupling_interval", fl["coupling_interval"], ">= 1")
    _require(1 <= fl["ib_iterations"] <= 8, "fluid.ib_iterations", fl["ib_iterations"], "in [1, 8]")
    _require(0 < fl["max_cfl"] <= 5.0, "fluid.max_cfl", fl["max_cfl"],
             "in (0, 5] (the advecting velocity is capped at CFL 0.5, fluid/navier_stokes.py)")
    _require(fl["field_rate"] >= 0, "fluid.field_rate", fl["field_rate"], ">= 0")
    dx = fluid_cell_size(raw)
    ny = c["height"] / dx
    _require(abs(ny - round(ny)) < 1e-6 * ny, "scene.container.height", c["height"],
             f"a multiple of the fluid cell d/cells_per_diameter = {dx:g} m (the lids are cell faces)")
    dt_f = raw["time"]["dt"] * fl["coupling_interval"]
    visc = fl["viscosity"] * dt_f / dx**2
    _require(visc <= 1.0 / 6.0, "fluid.coupling_interval", fl["coupling_interval"],
             f"such that nu dt_f / dx^2 <= 1/6 (explicit viscous limit; now {visc:.3g} at dt_f = {dt_f:g} s, "
             f"dx = {dx:g} m)")
    v = 2.0 * math.pi * raw["vibration"]["frequency"] * raw["vibration"]["amplitude"]
    cfl = v * dt_f / dx
    _require(cfl <= 0.5, "fluid.coupling_interval", fl["coupling_interval"],
             f"such that the layer's CFL 2 pi f a dt_f / dx <= 0.5 (the explicit TVD bound; now {cfl:.3g}: "
             f"lower it or time.dt, or coarsen the grid)")


def from_dict(user: dict | None = None) -> Config:
    """Build a validated :class:`Config` from a (partial) dict over the defaults."""
    user = {} if user is None else user
    if not isinstance(user, dict):
        raise ConfigError(f"a config must be a mapping at the top level, got {type(user).__name__}")
    raw = _merge(DEFAULTS, user)
    validate(raw)
    s, m = raw["scene"], raw["material"]
    scene = Scene(
        n_particles=s["particles"]["count"],
        radius=s["particles"]["diameter"] / 2,
        cyl_radius=s["container"]["radius"],
        cyl_height=s["container"]["height"],
        wall_layer=s["wall"]["enabled"],
        wall_height=s["wall"]["height"],
        skin=s["neighbor"]["skin"],
        capacity_multiplier=s["neighbor"]["capacity_multiplier"],
        rolling_model="none" if m["rolling_friction"] == 0 else s["rolling_model"],
        limit_force=s["limit_force"],
        tangential_damping=s["tangential_damping"],
        count_split_height=s["count_split_height"],
        max_overlap=s["max_overlap"],
        dtype=raw["precision"],
        fluid=_fluid_scene(raw),
    )
    g = raw["gravity"]
    dtype = np.dtype(raw["precision"])
    params = make_params(
        dtype,
        amplitude=raw["vibration"]["amplitude"], frequency=raw["vibration"]["frequency"],
        youngs_modulus=m["youngs_modulus"], poisson_ratio=m["poisson_ratio"],
        restitution=m["restitution"], friction=m["friction"], rolling_friction=m["rolling_friction"],
        density=m["density"], dt=raw["time"]["dt"],
        gravity=[0.0, -g, 0.0] if isinstance(g, float) else g,
        fluid_density=raw["fluid"]["density"] if raw["fluid"]["enabled"] else 0.0,
        viscosity=raw["fluid"]["viscosity"],
        ramp_time=raw["vibration"]["ramp_cycles"] / raw["vibration"]["frequency"]
        if raw["vibration"]["frequency"] > 0 else 0.0,
    )
    o, ini = raw["output"], raw["initial"]
    run = RunOptions(
        duration=raw["time"]["duration"], snapshot_rate=o["snapshot_rate"],
        series_interval=o["series_interval"], chunk_snapshots=o["chunk_snapshots"],
        seed=ini["seed"], fill_fraction=ini["fill_fraction"], settle_ke=ini["settle_ke"],
        settle_max_time=ini["settle_max_time"], packing=ini["packing"],
    )
    cfg = Config(raw=raw, scene=scene, params=params, run=run)
    cfg.steps_per_series()
    cfg.series_per_snapshot()
    return cfg


def _fluid_scene(raw: dict) -> FluidScene | None:
    fl = raw["fluid"]
    if not fl["enabled"]:
        return None
    dx = fluid_cell_size(raw)
    c = raw["scene"]["container"]
    nxz = int(math.ceil(2.0 * c["radius"] / dx - 1e-6))
    ny = int(round(c["height"] / dx))
    return FluidScene(shape=(nxz, ny, nxz), dx=dx, origin=(-0.5 * nxz * dx, 0.0, -0.5 * nxz * dx),
                      coupling_interval=fl["coupling_interval"], ddt_voidfraction=fl["ddt_voidfraction"],
                      ib_iterations=fl["ib_iterations"],
                      max_cfl=fl["max_cfl"])


def make_params(dtype, **values) -> Params:
    """Params with every leaf a numpy array of ``dtype`` (gravity shape (3,))."""
    return Params(**{k: np.asarray(v, dtype=dtype) for k, v in values.items()})


def load(path: str | Path, overrides: dict | None = None, preset: str | None = None) -> Config:
    """Load a YAML scene; a bare name (e.g. 'demo') is looked up in the bundled configs.

    ``preset`` (a name in configs/presets/) applies an accuracy preset on top of the
    file; ``overrides`` apply last.
    """
    p = Path(path)
    if not p.exists() and not p.suffix:
        p = CONFIG_DIR / f"{path}.yaml"
    if not p.exists():
        raise ConfigError(f"config file not found: {path}")
    with open(p) as fh:
        user = yaml.safe_load(fh) or {}
    if preset:
        user = apply_preset(user, preset)
    if overrides:
        user = deep_update(user, overrides)
    return from_dict(user)


PRESET_DIR = CONFIG_DIR / "presets"
_PRESET_KEYS = ("dt_per_collision", "config")


def presets() -> list[str]:
    """Names of the bundled accuracy presets."""
    return sorted(q.stem for q in PRESET_DIR.glob("*.yaml"))


def apply_preset(user: dict, name: str) -> dict:
    """``user`` (a partial config dict) with the accuracy preset ``name`` applied.

    A preset sets the time step as a fraction of the Hertz collision time of the
    scene it is applied to (``dt_per_collision``: dt = t_c / n, rounded down so that
    the series interval is a whole number of steps), and any config keys under
    ``config`` (fluid grid, coupling interval, precision). The measured cost and
    error of each preset are in docs/speed_accuracy.md.
    """
    q = PRESET_DIR / f"{name}.yaml"
    if not q.exists():
        raise ConfigError(f"preset {name!r} not found (bundled: {', '.join(presets())})")
    with open(q) as fh:
        pre = yaml.safe_load(fh) or {}
    for k in pre:
        if k not in _PRESET_KEYS:
            raise ConfigError(f"preset {name!r}: unknown key '{k}' (allowed: {', '.join(_PRESET_KEYS)})")
    out = deep_update(user, pre.get("config") or {})
    n = pre.get("dt_per_collision")
    if n is not None:
        raw = _merge(DEFAULTS, out)
        tc, _ = collision_time_limit(raw)
        series = raw["output"]["series_interval"]
        k = math.ceil(series / (tc / n) - 1e-9)
        out = deep_update(out, {"time": {"dt": series / k}})
    return out


def deep_update(base: dict, upd: dict) -> dict:
    out = copy.deepcopy(base)
    for k, v in upd.items():
        if isinstance(v, dict) and isinstance(out.get(k), dict):
            out[k] = deep_update(out[k], v)
        else:
            out[k] = v
    return out


# dotted config key -> Params field (placeholder until the typed config lands)
PARAM_KEYS = {"vibration.amplitude": "amplitude", "vibration.frequency": "frequency",
              "material.youngs_modulus": "youngs_modulus", "material.poisson_ratio": "poisson_ratio",
              "material.restitution": "restitution", "material.friction": "friction",
              "material.rolling_friction": "rolling_friction", "material.density": "density", "time.dt": "dt",
              "gravity": "gravity", "fluid.density": "fluid_density", "fluid.viscosity": "viscosity"}


def param_field(key: str) -> str:
    if key in PARAM_KEYS:
        return PARAM_KEYS[key]
    if key in PARAM_KEYS.values():
        return key
    raise ConfigError(f"'{key}' is not a traced parameter (allowed: {', '.join(PARAM_KEYS)})")
