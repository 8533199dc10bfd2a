"""Natural convection in the vibrated beds' cylinder (paper Table II, Fig. 15).

A Boussinesq fluid fills the closed cylinder (radius R, height H, axis along Y):
the bottom lid is heated (305.15 K), the top lid and the side wall are held at
303.15 K. At the Table II Prandtl numbers (~3.5e4 and ~1.4e5) the flow is Stokes
flow, so the run integrates the infinite-Prandtl equations of
:mod:`vigs_jax.fluid.boussinesq` in pseudo-time (gamma = kappa / nu) until the
steady-state residuals fall below ``steady.tolerance``:

* r_T = max|dT/dt| H^2 / (kappa dT)      (heat equation, dimensionless),
* r_u = max|du/dt| / (gamma g beta dT)   (momentum, relative to the buoyancy scale).

The cylinder is the immersed boundary of the immersed runs (static solid fraction
by the vertex rule) on a box grid with no-slip lids. The velocity field on the
Z = 0 plane is then analysed with the particles' functions
(:mod:`vigs_jax.analysis.convection`): convection centres and A (Eq. 20).

Config (YAML; every key optional, defaults are Table II, Ra = 2.9e4)::

    container: {radius, height}                    m
    fluid: {density, viscosity, expansion, diffusivity}   kg/m^3, Pa s, 1/K, m^2/s
    temperature: {bottom, top, side}               K
    gravity                                        m/s^2
    length_scale                                   m, L of Ra = g beta dT L^3 / (nu kappa)
    grid: {dx}                                     m
    solver: {ib_passes, cfl, safety}
    steady: {tolerance, max_time, check_steps}     -, s, steps
    analysis: {diameter}                           m, unit of the reported centre positions (d_p)
    precision: float32 | float64
"""
from __future__ import annotations

import datetime
import math
import time
from pathlib import Path
from typing import Any

import numpy as np
import yaml

from .config import CONFIG_DIR, ConfigError, _merge, _require

NC_DEFAULTS: dict[str, Any] = {
    "name": "natconv",
    "container": {"radius": 0.075, "height": 0.2},
    "fluid": {"density": 995.3, "viscosity": 5.0, "expansion": 3.1e-4, "diffusivity": 1.43e-7},
    "temperature": {"bottom": 305.15, "top": 303.15, "side": 303.15},
    "gravity": 9.81,
    "length_scale": 0.15,
    "grid": {"dx": 0.005},
    "solver": {"ib_passes": 2, "cfl": 0.4, "safety": 0.9},
    "steady": {"tolerance": 1.0e-4, "max_time": 5.0e6, "check_steps": 500},
    "analysis": {"diameter": 0.01},    # m: the beds' d_p, the unit of the reported centre positions
    "precision": "float64",
}
_INT = {"ib_passes", "check_steps"}
FORMAT = "vigs_jax-natconv"


def _check_leaf(key: str, leaf: str, v: Any, default: Any) -> Any:
    """One user value, typed (the ``check`` of :func:`config._merge`)."""
    if leaf in _INT:
        if isinstance(v, bool) or not isinstance(v, (int, float)) or int(v) != v:
            raise ConfigError(f"'{key}' must be an integer, got {v!r}")
        return int(v)
    if leaf in ("name", "precision"):
        if not isinstance(v, str):
            raise ConfigError(f"'{key}' must be a string, got {v!r}")
        return v
    if isinstance(v, str):      # PyYAML reads 5.0e6 (no exponent sign) as a string
        try:
            v = float(v)
        except ValueError:
            pass
    if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
        raise ConfigError(f"'{key}' must be a finite number, got {v!r}")
    return float(v)


def from_dict(user: dict | None = None) -> dict:
    """The validated config (defaults filled in); ConfigError names key, value and limit."""
    raw = _merge(NC_DEFAULTS, user or {}, check=_check_leaf)
    c, f, t, g, s = raw["container"], raw["fluid"], raw["temperature"], raw["grid"], raw["steady"]
    for key, v in (("container.radius", c["radius"]), ("container.height", c["height"]),
                   ("fluid.density", f["density"]), ("fluid.viscosity", f["viscosity"]),
                   ("fluid.expansion", f["expansion"]), ("fluid.diffusivity", f["diffusivity"]),
                   ("gravity", raw["gravity"]), ("length_scale", raw["length_scale"]), ("grid.dx", g["dx"]),
                   ("analysis.diameter", raw["analysis"]["diameter"]), ("steady.tolerance", s["tolerance"]), ("steady.max_time", s["max_time"])):
        _require(v > 0, key, v, "> 0")
    for key in ("bottom", "top", "side"):
        _require(t[key] > 0, f"temperature.{key}", t[key], "> 0 K (absolute temperature)")
    _require(t["bottom"] != t["top"] or t["bottom"] != t["side"], "temperature.bottom", t["bottom"],
             "different from the top or side temperature (no driving otherwise)")
    _require(raw["precision"] in ("float32", "float64"), "precision", raw["precision"], "float32 or float64")
    cells_r = c["radius"] / g["dx"]
    _require(cells_r >= 4, "grid.dx", g["dx"], f"<= container.radius / 4 = {c['radius'] / 4:g} m")
    n_y = c["height"] / g["dx"]
    _require(abs(n_y - round(n_y)) < 1e-6 * n_y, "grid.dx", g["dx"],
             f"a whole fraction of container.height = {c['height']:g} m (height / dx = {n_y:g})")
    cells = (2 * math.ceil(c["radius"] / g["dx"]) + 1) ** 2 * round(n_y)
    _require(cells <= 2.0e7, "grid.dx", g["dx"], f"large enough for <= 2e7 cells (this dx gives {cells:.3g})")
    _require(1 <= raw["solver"]["ib_passes"] <= 10, "solver.ib_passes", raw["solver"]["ib_passes"], "in 1..10")
    _require(0 < raw["solver"]["cfl"] <= 0.5, "solver.cfl", raw["solver"]["cfl"], "in (0, 0.5] (TVD bound)")
    _require(0 < raw["solver"]["safety"] <= 1, "solver.safety", raw["solver"]["safety"], "in (0, 1]")
    _require(s["check_steps"] >= 1, "steady.check_steps", s["check_steps"], ">= 1")
    # r_T is measured from one step's change: its round-off floor is ~ eps |theta| / dt
    # in units dT kappa / H^2, i.e. (6 / safety) eps (H / dx)^2 (1.1e-3 in float32 at
    # dx = 5 mm, measured 7.4e-4; 2e-12 in float64)
    eps = float(np.finfo(raw["precision"]).eps)
    floor = 6.0 / raw["solver"]["safety"] * eps * n_y**2
    _require(s["tolerance"] >= 3 * floor, "steady.tolerance", s["tolerance"],
             f">= {3 * floor:.2g}, three times the {raw['precision']} round-off floor of the residual at "
             f"this grid (use precision float64 or a larger tolerance)")
    return raw


def load(path, overrides: dict | None = None) -> dict:
    """Read a natural-convection YAML (a path, or a bundled name such as 'natconv_ra2.9e4')."""
    from .config import deep_update

    p = Path(path)
    if not p.exists() and (CONFIG_DIR / f"{path}.yaml").exists():
        p = CONFIG_DIR / f"{path}.yaml"
    if not p.exists():
        raise ConfigError(f"config file '{path}' not found")
    try:
        user = yaml.safe_load(p.read_text()) or {}
    except yaml.YAMLError as e:
        raise ConfigError(f"{p}: invalid YAML: {e}") from None
    if not isinstance(user, dict):
        raise ConfigError(f"{p}: the top level must be a mapping")
    return from_dict(deep_update(user, overrides or {}))


def numbers(cfg: dict) -> dict:
    """Ra, Pr, dT, the thermal time H^2 / kappa and the Stokes velocity scale."""
    f, t = cfg["fluid"], cfg["temperature"]
    nu = f["viscosity"] / f["density"]
    dT = max(t.values()) - min(t.values())
    L = cfg["length_scale"]
    ra = cfg["gravity"] * f["expansion"] * dT * L**3 / (nu * f["diffusivity"])
    return {"Ra": ra, "Pr": nu / f["diffusivity"], "dT": dT, "nu": nu,
            "thermal_time_s": cfg["container"]["height"] ** 2 / f["diffusivity"],
            "u_scale": cfg["gravity"] * f["expansion"] * dT * L**2 / nu}


def build(cfg: dict):
    """(grid, Thermal, solid fraction (grid.shape), initial Flow, Coefficients) of a config.

    The Flow's temperature is theta = T - temperature.top [K] (files store T).
    """
    import jax.numpy as jnp

    from .fluid import boussinesq as bq
    from .fluid.grid import Grid
    from .fluid.ib import cylinder_wall_fraction

    dtype = np.dtype(cfg["precision"])
    R, H, dx = cfg["container"]["radius"], cfg["container"]["height"], cfg["grid"]["dx"]
    nr = math.ceil(R / dx)
    n = 2 * nr + 1                           # odd: a column of cell centres on the axis (the Z = 0 plane)
    ny = round(H / dx)
    grid = Grid((n, ny, n), dx, origin=(-n * dx / 2, 0.0, -n * dx / 2))
    t = cfg["temperature"]
    # the solver carries theta = T - T_top: at ~303 K float32 would resolve only ~2e-5 K,
    # a residual floor r_T ~ 0.1 (the steady tolerance is 1e-4); theta keeps ~1e-7 K
    t0 = t["top"]
    th = bq.Thermal(walls=((t["side"] - t0, t["side"] - t0), (t["bottom"] - t0, 0.0), (t["side"] - t0, t["side"] - t0)),
                    solid_temperature=t["side"] - t0, inertia=False, passes=cfg["solver"]["ib_passes"])
    solid = cylinder_wall_fraction(grid, R, axis=1).astype(dtype)
    nums = numbers(cfg)
    f = cfg["fluid"]
    co = bq.Coefficients(nu=jnp.asarray(nums["nu"], dtype), kappa=jnp.asarray(f["diffusivity"], dtype),
                         beta=jnp.asarray(f["expansion"], dtype),
                         g=jnp.asarray([0.0, -cfg["gravity"], 0.0], dtype), t_ref=jnp.asarray(0.0, dtype),
                         gamma=jnp.asarray(f["diffusivity"] / nums["nu"], dtype))
    # start from rest at the side/top temperature, with the bottom lid switched on
    T0 = np.full(grid.shape, t["side"] - t0, dtype)
    z = jnp.zeros(grid.shape, dtype)
    flow = bq.Flow(u=(z, z, z), p=z, T=jnp.asarray(T0))
    return grid, th, solid, flow, co


def wall_heat_flux(T, grid, th, solid, kappa_rho_cp: float = 1.0) -> dict:
    """Heat into the fluid through the bottom lid and out through the top lid, per unit
    rho c_p kappa [K m] (multiply by the conductivity for W), over the fluid part of
    each lid. The rest leaves through the cold side wall."""
    import jax.numpy as jnp

    from .fluid import boussinesq as bq

    (tb, tt) = th.walls[1]
    fluid = (1.0 - np.asarray(solid)[:, 0, :])
    a = grid.dx**2
    q_bot = -float(jnp.sum(bq.wall_gradient(T, grid, 1, 0, tb) * fluid)) * a * kappa_rho_cp
    q_top = float(jnp.sum(bq.wall_gradient(T, grid, 1, 1, tt) * fluid)) * a * kappa_rho_cp
    return {"bottom": q_bot, "top": q_top}


def run(cfg: dict, out=None, progress: bool = True) -> dict:
    """Integrate to the steady state; returns the summary (and writes ``out`` if given).

    The HDF5 file holds /history (time, residuals, heat flux, max speed) appended per
    check and flushed, and /fields (temperature, velocity at cell centres, pressure)
    rewritten at every check, so an interrupted run leaves a valid file of its last
    check. Returns {"steady", "time_s", "steps", "residual_T", "residual_u", ...}.
    """
    import jax

    from .fluid import boussinesq as bq
    from .fluid.grid import max_abs, to_centers
    from .fluid.pressure import poisson_solver

    grid, th, solid, flow, co = build(cfg)
    nums = numbers(cfg)
    dtype = str(np.dtype(cfg["precision"]))
    solve = poisson_solver(grid, dtype)
    sf = bq.face_fractions(grid, solid)
    step = bq.make_step(grid, th, solve, solid=jax.numpy.asarray(solid), solid_faces=sf)
    s = cfg["steady"]
    kappa = cfg["fluid"]["diffusivity"]
    dt0 = float(bq.stable_dt(grid, kappa, kappa, 0.0, safety=cfg["solver"]["safety"]))
    k = s["check_steps"]
    r_t_scale = cfg["container"]["height"] ** 2 / (kappa * nums["dT"])
    r_u_scale = 1.0 / (float(co.gamma) * cfg["gravity"] * cfg["fluid"]["expansion"] * nums["dT"])

    jnp = jax.numpy
    cfl = cfg["solver"]["cfl"]

    def speed(f):
        return max_abs(*f.u)

    def dt_of(f):
        # advection + diffusion bound from the current speed, every step
        return bq.stable_dt(grid, kappa, kappa, speed(f), cfl=cfl, safety=cfg["solver"]["safety"])

    @jax.jit
    def advance(f):
        def body(i, c):
            f, t = c
            dt = dt_of(f)
            return step(f, co, dt), t + dt
        f, tk = jax.lax.fori_loop(0, k - 1, body, (f, jnp.zeros((), f.T.dtype)))
        dt = dt_of(f)
        g = step(f, co, dt)
        r_t = max_abs(g.T - f.T) / dt
        r_u = max_abs(*(g.u[c] - f.u[c] for c in range(3))) / dt
        return g, tk + dt, dt, r_t, r_u, speed(g), jnp.all(jnp.isfinite(g.T))

    writer = _Writer(out, cfg, grid, nums) if out is not None else None
    t, steps, t0 = 0.0, 0, time.time()
    hist = []
    status = "max_time reached"
    umax = 0.0
    try:
        while t < s["max_time"]:
            flow, tk, dt, r_t, r_u, um, ok = advance(flow)
            if not bool(ok):
                status = f"diverged at t = {t:.4g} s (non-finite temperature)"
                break
            t += float(tk)
            steps += k
            umax = float(um)
            q = wall_heat_flux(flow.T, grid, th, solid)
            row = (t, float(r_t) * r_t_scale, float(r_u) * r_u_scale, q["bottom"], q["top"], umax, float(dt))
            hist.append(row)
            if writer is not None:
                writer.check(row, flow, grid)
            if progress:
                print(f"natconv: t = {t:9.4g} s ({t / nums['thermal_time_s']:.3f} H^2/kappa), r_T = {row[1]:.2e}, "
                      f"r_u = {row[2]:.2e}, |u|max = {umax:.3e} m/s, Q_bottom = {q['bottom']:.4g} K m, "
                      f"Q_top = {q['top']:.4g} K m",
                      flush=True)
            if row[1] < s["tolerance"] and row[2] < s["tolerance"]:
                status = "steady"
                break
    except KeyboardInterrupt:
        status = "interrupted"
        raise
    finally:
        summary = {"status": status, "steady": status == "steady", "time_s": t, "steps": steps,
                   "wall_s": time.time() - t0, "dt_s": dt0, **nums,
                   "residual_T": hist[-1][1] if hist else float("nan"),
                   "residual_u": hist[-1][2] if hist else float("nan"),
                   "heat_bottom": hist[-1][3] if hist else float("nan"),
                   "heat_top": hist[-1][4] if hist else float("nan"),
                   "u_max": umax, "grid_shape": list(grid.shape), "dx": grid.dx}
        if writer is not None:
            writer.close(summary)
    summary["flow"] = flow
    summary["grid"] = grid
    summary["solid"] = solid
    summary["velocity_centres"] = np.asarray(to_centers(flow.u, grid))
    return summary


def plane_fields(res: dict):
    """Velocity on the Z = 0 plane: (xs (nx,), ys (ny,), ux, uy (nx, ny)) [m, m/s], NaN in the
    solid (cell solid fraction >= 0.5)."""
    grid, uc, solid = res["grid"], res["velocity_centres"], np.asarray(res["solid"])
    k = grid.shape[2] // 2
    fluid = solid[:, :, k] < 0.5
    ux = np.where(fluid, uc[:, :, k, 0], np.nan)
    uy = np.where(fluid, uc[:, :, k, 1], np.nan)
    return grid.centers(0), grid.centers(1), ux, uy


def convection(res: dict, y_min: float = 0.0) -> dict:
    """Convection centres and A (Eq. 20) of the rolls on the Z = 0 plane, with the
    particles' analysis functions; heights relative to the heated lid (y = 0)."""
    from .analysis.convection import angular_velocity, convection_centres

    xs, ys, ux, uy = plane_fields(res)
    cen = convection_centres(xs, ys, ux, uy, y_min)
    out = {}
    for name, half in (("left", xs < 0), ("right", xs > 0)):
        c = cen[name]
        if c is None:
            out[name] = None
            continue
        mask = half[:, None] & np.isfinite(ux)
        out[name] = {"X": c[0], "Y": c[1], "H_y": c[1], "R_xz": abs(c[0]),
                     "A": angular_velocity(xs, ys, ux, uy, c, mask)}
    return out


# The file's writer and reader live in the output package (one schema for all files).
from .outputs.natconv_file import NatconvWriter as _Writer  # noqa: E402
from .outputs.natconv_file import read_natconv as read  # noqa: E402


__all__ = ["convection", "from_dict", "load", "numbers", "plane_fields", "read", "run"]
