"""The natural-convection config (paper Table II): typed sections, the same validator.

YAML (every key optional, defaults are Table II, Ra = 2.9e4)::

    name                                           a label
    container: {radius, height}                    m
    fluid: {density, viscosity, expansion, diffusivity}   kg/m^3, Pa s (dynamic), 1/K, m^2/s
    temperature: {bottom, top, side}               K
    gravity                                        m/s^2
    length_scale                                   m, L of Ra = g beta dT L^3 / (nu kappa)
    grid: {dx}                                     m
    solver: {ib_passes, cfl, safety}
    steady: {tolerance, max_time, check_steps}     -, s, steps
    analysis: {diameter}                           m, unit of the reported centre positions (d_p)
    precision: float32 | float64

The sections also answer ``cfg["fluid"]["viscosity"]`` (:class:`~.typed.ItemAccess`)
for scripts written against the former dict configs.
"""
from __future__ import annotations

import dataclasses
import math

import numpy as np

from .loader import read_yaml
from .typed import ConfigError, ItemAccess, deep_update, parse
from .typed import require as _require

FORMAT = "vigs_jax-natconv"
#: the largest Ra / Pr (Grashof number) the Stokes solver accepts (see validate)
GRASHOF_MAX = 20.0
_section = dataclasses.dataclass(frozen=True)


def _sub(cls):
    return dataclasses.field(default_factory=cls)


@_section
class NCContainer(ItemAccess):
    """``container``: cylinder radius R and height H [m] (axis along Y, heated lid at y = 0)."""

    radius: float = 0.075
    height: float = 0.2


@_section
class NCFluid(ItemAccess):
    """``fluid``: density [kg/m^3], dynamic viscosity [Pa s], thermal expansion beta [1/K],
    thermal diffusivity kappa [m^2/s] (Table II: glycerol-like, Pr ~ 3.5e4)."""

    density: float = 995.3
    viscosity: float = 5.0
    expansion: float = 3.1e-4
    diffusivity: float = 1.43e-7


@_section
class Temperature(ItemAccess):
    """``temperature``: lid and side-wall temperatures [K] (absolute)."""

    bottom: float = 305.15
    top: float = 303.15
    side: float = 303.15


@_section
class NCGrid(ItemAccess):
    """``grid``: cubic cell size dx [m]."""

    dx: float = 0.005


@_section
class Solver(ItemAccess):
    """``solver``: immersed-boundary passes per step, advective CFL (TVD: <= 0.5), and the
    safety factor on the explicit diffusion step."""

    ib_passes: int = 2
    cfl: float = 0.4
    safety: float = 0.9


@_section
class Steady(ItemAccess):
    """``steady``: residual tolerance [-], pseudo-time limit [s], steps between checks."""

    tolerance: float = 1.0e-4
    max_time: float = 5.0e6
    check_steps: int = 500


@_section
class Analysis(ItemAccess):
    """``analysis``: the beds' d_p [m], the unit of the reported centre positions."""

    diameter: float = 0.01


@_section
class NatConvConfig(ItemAccess):
    """A validated natural-convection config (all sections, defaults filled in)."""

    name: str = "natconv"
    container: NCContainer = _sub(NCContainer)
    fluid: NCFluid = _sub(NCFluid)
    temperature: Temperature = _sub(Temperature)
    gravity: float = 9.81
    length_scale: float = 0.15
    grid: NCGrid = _sub(NCGrid)
    solver: Solver = _sub(Solver)
    steady: Steady = _sub(Steady)
    analysis: Analysis = _sub(Analysis)
    precision: str = "float64"     # checked below (message names the two choices)


def validate(cfg: NatConvConfig) -> None:
    """Limits of a natural-convection config; ConfigError names key, value and limit."""
    c, f, t, g, s, so = cfg.container, cfg.fluid, cfg.temperature, cfg.grid, cfg.steady, cfg.solver
    for key, v in (("container.radius", c.radius), ("container.height", c.height),
                   ("fluid.density", f.density), ("fluid.viscosity", f.viscosity),
                   ("fluid.expansion", f.expansion), ("fluid.diffusivity", f.diffusivity),
                   ("gravity", cfg.gravity), ("length_scale", cfg.length_scale), ("grid.dx", g.dx),
                   ("analysis.diameter", cfg.analysis.diameter), ("steady.tolerance", s.tolerance),
                   ("steady.max_time", s.max_time)):
        _require(v > 0, key, v, "> 0")
    for key in ("bottom", "top", "side"):
        _require(getattr(t, key) > 0, f"temperature.{key}", getattr(t, key), "> 0 K (absolute temperature)")
    _require(t.bottom != t.top or t.bottom != t.side, "temperature.bottom", t.bottom,
             "different from the top or side temperature (no driving otherwise)")
    _require(t.bottom > t.top, "temperature.top", t.top,
             f"< temperature.bottom = {t.bottom:g} K: the solver's model is a bed heated from below "
             "(the bottom lid is the heated one; the rolls and their centres are measured above it)")
    _require(t.bottom >= t.side, "temperature.side", t.side,
             f"<= temperature.bottom = {t.bottom:g} K (the bottom lid is the heated one)")
    # Stokes flow: the solver drops inertia (a pseudo-time march of the infinite-Prandtl
    # equations). The Stokes velocity g beta dT L^2 / nu gives Re = Ra / Pr (the Grashof
    # number); the measured u_max of the Table II runs is ~5e-3 of it (Re ~ 4e-3 at
    # Ra / Pr = 0.83), so Re stays <= 0.1 for Ra / Pr <= 20.
    nu = f.viscosity / f.density
    gr = cfg.gravity * f.expansion * (max(t.bottom, t.top, t.side) - min(t.bottom, t.top, t.side)) \
        * cfg.length_scale**3 / nu**2
    _require(gr <= GRASHOF_MAX, "fluid.viscosity", f.viscosity,
             f"large enough for Stokes flow: Ra/Pr = g beta dT L^3 / nu^2 = {gr:.3g} must be <= {GRASHOF_MAX:g} "
             f"(Re ~ 5e-3 Ra/Pr <= 0.1; Pr = {nu / f.diffusivity:.3g} here); the solver drops inertia "
             "(Stokes pseudo-time march), which is wrong for a fluid like water (Pr ~ 7)")
    _require(cfg.precision in ("float32", "float64"), "precision", cfg.precision, "float32 or float64")
    cells_r = c.radius / g.dx
    _require(cells_r >= 4, "grid.dx", g.dx, f"<= container.radius / 4 = {c.radius / 4:g} m")
    n_y = c.height / g.dx
    _require(abs(n_y - round(n_y)) < 1e-6 * n_y, "grid.dx", g.dx,
             f"a whole fraction of container.height = {c.height:g} m (height / dx = {n_y:g})")
    cells = (2 * math.ceil(c.radius / g.dx) + 1) ** 2 * round(n_y)
    _require(cells <= 2.0e7, "grid.dx", g.dx, f"large enough for <= 2e7 cells (this dx gives {cells:.3g})")
    _require(1 <= so.ib_passes <= 10, "solver.ib_passes", so.ib_passes, "in 1..10")
    _require(0 < so.cfl <= 0.5, "solver.cfl", so.cfl, "in (0, 0.5] (TVD bound)")
    _require(0 < so.safety <= 1, "solver.safety", so.safety, "in (0, 1]")
    _require(s.check_steps >= 1, "steady.check_steps", s.check_steps, ">= 1")
    # r_T is measured from one step's change: its round-off floor is ~ eps |theta| / dt
    # in units dT kappa / H^2, i.e. (6 / safety) eps (H / dx)^2 (1.1e-3 in float32 at
    # dx = 5 mm, measured 7.4e-4; 2e-12 in float64)
    eps = float(np.finfo(cfg.precision).eps)
    floor = 6.0 / so.safety * eps * n_y**2
    _require(s.tolerance >= 3 * floor, "steady.tolerance", s.tolerance,
             f">= {3 * floor:.2g}, three times the {cfg.precision} round-off floor of the residual at "
             f"this grid (use precision float64 or a larger tolerance)")


def from_dict(user: dict | None = None) -> NatConvConfig:
    """The validated config (defaults filled in) of a partial mapping."""
    if user is not None and not isinstance(user, dict):
        raise ConfigError(f"a config must be a mapping at the top level, got {type(user).__name__}")
    cfg = parse(NatConvConfig, deep_update({}, user or {}))   # deep_update: dotted keys too
    validate(cfg)
    return cfg


def load(path, overrides: dict | None = None) -> NatConvConfig:
    """Read a natural-convection YAML (a path, or a bundled name such as 'natconv_ra2.9e4')."""
    return from_dict(deep_update(read_yaml(path), overrides or {}))


def numbers(cfg: NatConvConfig) -> dict:
    """Ra, Pr, dT [K], kinematic nu [m^2/s], the thermal time H^2 / kappa [s] and the
    Stokes velocity scale g beta dT L^2 / nu [m/s]."""
    f, t = cfg.fluid, cfg.temperature
    nu = f.viscosity / f.density
    temps = (t.bottom, t.top, t.side)
    dT = max(temps) - min(temps)
    L = cfg.length_scale
    ra = cfg.gravity * f.expansion * dT * L**3 / (nu * f.diffusivity)
    return {"Ra": ra, "Pr": nu / f.diffusivity, "dT": dT, "nu": nu,
            "thermal_time_s": cfg.container.height ** 2 / f.diffusivity,
            "u_scale": cfg.gravity * f.expansion * dT * L**2 / nu}
