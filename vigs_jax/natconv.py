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

Config: :mod:`vigs_jax.config.natconv` (typed sections, defaults Table II, Ra = 2.9e4).
"""
from __future__ import annotations

import math
import time

import numpy as np

from .config.natconv import FORMAT, NatConvConfig, from_dict, load, numbers

__all__ = ["FORMAT", "NatConvConfig", "build", "convection", "from_dict", "load", "numbers", "plane_fields",
           "read", "run"]


def _typed(cfg) -> NatConvConfig:
    # a plain mapping (an old caller's dict) is validated into the typed config
    return cfg if isinstance(cfg, NatConvConfig) else from_dict(cfg)


def build(cfg: NatConvConfig):
    """(grid, Thermal, solid fraction (grid.shape), initial Flow, Coefficients) of a config.

    The Flow's temperature is theta = T - temperature.top [K] (files store T).
    """
    import jax.numpy as jnp

    from .fluid import boussinesq as bq
    from .fluid.grid import Grid
    from .fluid.ib import cylinder_wall_fraction

    cfg = _typed(cfg)
    dtype = np.dtype(cfg.precision)
    R, H, dx = cfg.container.radius, cfg.container.height, cfg.grid.dx
    nr = math.ceil(R / dx)
    n = 2 * nr + 1                           # odd: a column of cell centres on the axis (the Z = 0 plane)
    ny = round(H / dx)
    grid = Grid((n, ny, n), dx, origin=(-n * dx / 2, 0.0, -n * dx / 2))
    t = cfg.temperature
    # the solver carries theta = T - T_top: at ~303 K float32 would resolve only ~2e-5 K,
    # a residual floor r_T ~ 0.1 (the steady tolerance is 1e-4); theta keeps ~1e-7 K
    t0 = t.top
    th = bq.Thermal(walls=((t.side - t0, t.side - t0), (t.bottom - t0, 0.0), (t.side - t0, t.side - t0)),
                    solid_temperature=t.side - t0, inertia=False, passes=cfg.solver.ib_passes)
    solid = cylinder_wall_fraction(grid, R, axis=1).astype(dtype)
    nums = numbers(cfg)
    f = cfg.fluid
    co = bq.Coefficients(nu=jnp.asarray(nums["nu"], dtype), kappa=jnp.asarray(f.diffusivity, dtype),
                         beta=jnp.asarray(f.expansion, dtype),
                         g=jnp.asarray([0.0, -cfg.gravity, 0.0], dtype), t_ref=jnp.asarray(0.0, dtype),
                         gamma=jnp.asarray(f.diffusivity / nums["nu"], dtype))
    # start from rest at the side/top temperature, with the bottom lid switched on
    T0 = np.full(grid.shape, t.side - t0, dtype)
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


def run(cfg: NatConvConfig, out=None, progress: bool = True) -> dict:
    """Integrate to the steady state; returns the summary (and writes ``out`` if given).

    The HDF5 file holds /observables (time, residuals, heat flux, max speed) appended
    per check and /fields (temperature, velocity at cell centres, pressure) replaced at
    every check, each check one unit (outputs/natconv_file.py), so an interrupted run,
    a full disk or a write error leaves a valid file of its last complete check. Returns {"steady", "time_s", "steps", "residual_T", "residual_u", ...}.
    """
    import jax

    from .fluid import boussinesq as bq
    from .fluid.grid import max_abs, to_centers
    from .fluid.pressure import poisson_solver

    cfg = _typed(cfg)
    grid, th, solid, flow, co = build(cfg)
    nums = numbers(cfg)
    dtype = str(np.dtype(cfg.precision))
    solve = poisson_solver(grid, dtype)
    sf = bq.face_fractions(grid, solid)
    step = bq.make_step(grid, th, solve, solid=jax.numpy.asarray(solid), solid_faces=sf)
    s = cfg.steady
    kappa = cfg.fluid.diffusivity
    dt0 = float(bq.stable_dt(grid, kappa, kappa, 0.0, safety=cfg.solver.safety))
    k = s.check_steps
    r_t_scale = cfg.container.height ** 2 / (kappa * nums["dT"])
    r_u_scale = 1.0 / (float(co.gamma) * cfg.gravity * cfg.fluid.expansion * nums["dT"])

    jnp = jax.numpy
    cfl = cfg.solver.cfl

    def speed(f):
        return max_abs(*f.u)

    def dt_of(f):
        # advection + diffusion bound from the current speed, every step
        return bq.stable_dt(grid, kappa, kappa, speed(f), cfl=cfl, safety=cfg.solver.safety)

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

    from . import runner

    writer = _Writer(out, cfg, grid, nums) if out is not None else None
    t0 = time.time()
    hist = []
    info = {"status": "max_time reached", "umax": 0.0, "steps": 0}

    def chunk(f, t):
        # one check interval of k steps on the runner; a non-finite temperature keeps
        # the last finite flow and ends the loop (reported in the summary, not raised)
        g, tk, dt, r_t, r_u, um, ok = advance(f)
        if not bool(ok):
            return runner.Chunk(f, t, None, np.zeros(1, np.int64), 0)
        t_new = t + float(tk)
        q = wall_heat_flux(g.T, grid, th, solid)
        row = (t_new, float(r_t) * r_t_scale, float(r_u) * r_u_scale, q["bottom"], q["top"], float(um), float(dt))
        return runner.Chunk(g, t_new, row, np.zeros(1, np.int64), 0)

    from .progress import progress_bar

    bar = progress_bar(s.max_time, label="natconv t", enabled=progress)
    bar.update(0.0)

    class _Record(runner.Observer):
        def on_chunk(self, ch, t_prev):
            if ch.record is None:
                return
            row = ch.record
            hist.append(row)
            info["steps"] += k
            info["umax"] = row[5]
            if writer is not None:  # one unit: space first, signals held, rollback (outputs/live.py)
                writer.check(row, ch.state, grid)
            bar.update(row[0], note=f"{row[0] / nums['thermal_time_s']:.3f} H^2/kappa, r_T {row[1]:.2e}, "
                                    f"r_u {row[2]:.2e}, |u|max {row[5]:.3e} m/s, Q_bottom {row[3]:.4g} K m")

        def close(self, status):
            bar.close()

    def finished(ch):
        if ch.record is None:
            info["status"] = f"diverged at t = {ch.t:.4g} s (non-finite temperature)"
            return True
        if ch.record[1] < s.tolerance and ch.record[2] < s.tolerance:
            info["status"] = "steady"
            return True
        return False

    failed = True
    try:
        flow, _, _ = runner.drive(chunk, flow, 0.0, lambda t: t >= s.max_time, [_Record()], stop_when=finished)
        failed = False
    except KeyboardInterrupt:
        info["status"] = "interrupted"
        raise
    except BaseException as e:
        info["status"] = f"stopped ({type(e).__name__})"
        raise
    finally:
        status, t, umax = info["status"], (hist[-1][0] if hist else 0.0), info["umax"]
        summary = {"status": status, "steady": status == "steady", "time_s": t, "steps": info["steps"],
                   "wall_s": time.time() - t0, "dt_s": dt0, **nums,
                   "residual_T": hist[-1][1] if hist else float("nan"),
                   "residual_u": hist[-1][2] if hist else float("nan"),
                   "heat_bottom": hist[-1][3] if hist else float("nan"),
                   "heat_top": hist[-1][4] if hist else float("nan"),
                   "u_max": umax, "grid_shape": list(grid.shape), "dx": grid.dx}
        if writer is not None:
            writer.finish(summary, failed)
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

