"""One fluid step with immersed spheres (CFDEMcoupling cfdemSolverIB), and its state.

In cfdemSolverIB's order (physics.md section 3), at the spheres' positions of
the DEM step that completes a coupling interval:

  1. solid fractions of the cells each sphere (free and layer) covers (ib.py);
  2. hydrodynamic force and torque on each free sphere from the current fluid
     fields, integral of rho_f (nu lap U - grad p) over its cells (the coupled
     model holds it, with buoyancy, over the next DEM sub-cycle);
  3. the whole-domain Navier-Stokes step, ignoring the particles (projection);
  4. velocity correction to v_p + omega_p x r inside the spheres, and to zero
     outside the cylinder (the side wall is a static immersed boundary);
  5. a second projection (steps 4-5 repeated ``iterations`` times, multi-direct
     forcing), lap(phi) = div U / dt_f, U -= dt_f grad phi, p += phi, so the
     corrected field is divergence-free. CFDEM can add d(alpha)/dt to the
     source (``fluid.ddt_voidfraction``, opt-in as in CFDEM): measured on a sphere
     moving at 0.5 m/s at d/4 it makes the force oscillate at +-0.33 N, 50x the
     drag (7e-3 N without it), as the discrete alpha jumps cell by cell; so off.

Pressure is kinematic (p/rho_f) and excludes the hydrostatic part: gravity acts
on the liquid through buoyancy only. This module knows nothing of the DEM: it
takes sphere centres, velocities and angular velocities.
"""
from __future__ import annotations

import math
from typing import Any, NamedTuple

import jax
import jax.numpy as jnp
from jax_md import dataclasses

from . import ib, ib_implicit, navier_stokes, porous
from .grid import Grid, max_abs, padded_velocity
from .pressure import poisson_solver, project


@dataclasses.dataclass
class Hydro:
    """Fluid and coupling state of an immersed scene (a pytree: CoupledState.fluid, models/coupled.py).

    u: 3 face arrays of the grid shape, fluid velocity [m/s] (MAC, fluid/grid.py).
    p: (nx, ny, nz) kinematic pressure without the hydrostatic part [m^2/s^2].
    alpha: (nx, ny, nz) fluid fraction at the last correction.
    s_wall: (nx, ny, nz) static solid fraction of the cylinder wall.
    force, torque: (N, 3) stress force [N] and torque [N m] on the free spheres,
      held until the next fluid step (buoyancy is added by the coupled model).
    impulse: (3,) momentum the last velocity correction put into the fluid [kg m/s].
    cfl: () max |u_c| dt_f / dx of the last fluid step.
    phi_ib: None, or (nx, ny, nz) the last implicit correction's pressure beyond the plain
      projection's [m^2/s^2] (the warm start of ``ib_solver_warm_start``).
    """

    u: Any
    p: jnp.ndarray
    alpha: jnp.ndarray
    s_wall: jnp.ndarray
    force: jnp.ndarray
    torque: jnp.ndarray
    impulse: jnp.ndarray
    cfl: jnp.ndarray
    phi_ib: Any = None



def fluid_fraction(grid: Grid, cov, s_wall, s_p=None):
    """alpha = 1 - min(sum_p s_p + s_wall, 1) per cell; ``s_p``: the summed sphere
    fractions if already scattered (else from ``cov``)."""
    s_p = ib.scatter(grid, cov, cov.s) if s_p is None else s_p
    return 1.0 - jnp.minimum(s_p + s_wall, 1.0)


class Geometry(NamedTuple):
    """What a fluid step needs of the spheres' positions and motion: the covered
    cells (ib.Cover), the correction coefficients and the fluid fraction. Fluid
    sub-steps with the spheres held share one (:func:`geometry`). ``split``: with
    ``n_free`` given, the coefficients of the free spheres alone and of the rest (the
    prescribed spheres and the wall), for forcing "implicit", which uses only these
    (``coeffs`` is then None); else None."""

    cov: Any
    coeffs: Any
    alpha: jnp.ndarray
    split: Any = None


def geometry(grid: Grid, x, v, w, radius: float, s_wall, n_free: int | None = None) -> Geometry:
    """:class:`Geometry` of spheres at ``x`` (P, 3) [m] moving with ``v`` [m/s], ``w`` [rad/s];
    ``n_free``: the leading spheres that move freely (the split of forcing "implicit")."""
    cov = ib.cover(grid, x, radius)
    s_p, a, b = ib.rigid_moments(grid, cov, x, v, w)
    alpha = fluid_fraction(grid, cov, s_wall, s_p)
    if n_free is None:
        return Geometry(cov=cov, coeffs=ib.correction_coefficients(grid, s_p, a, b, s_wall), alpha=alpha)
    # the free spheres' moments by one more scatter; the prescribed ones' by difference (the
    # moments are sums over spheres)
    cov_f = jax.tree_util.tree_map(lambda q: q[:n_free], cov)
    s_f, a_f, b_f = ib.rigid_moments(grid, cov_f, x[:n_free], v[:n_free], w[:n_free])
    sub = lambda p, q: tuple(pi - qi for pi, qi in zip(p, q))  # noqa: E731
    split = (ib.correction_coefficients(grid, s_f, a_f, b_f, None),
             ib.correction_coefficients(grid, s_p - s_f, sub(a, a_f), sub(b, b_f), s_wall))
    return Geometry(cov=cov, coeffs=None, alpha=alpha, split=split)


def implicit_penalty(grid: Grid, u, geom: Geometry, nu, dt, sigma_ref: float, slab=None, u_ref=None):
    """(U_pen, beta) of forcing "implicit" on the projected field ``u`` (3 face arrays) [m/s]: the free
    spheres' consistent blend, then the penalty of the prescribed solids and the wall (``geom.split``)
    and, with a :class:`~vigs_jax.fluid.porous.Slab` ``slab``, its Darcy-Forchheimer rate (its speed
    from ``u_ref``, the step's start field). nu [m^2/s]; dt: fluid step [s]."""
    c_free, c_fixed = geom.split
    visc = nu * dt / grid.dx**2
    u_b = ib.correct_velocity_consistent(u, grid, c_free, visc, dt, sigma_ref)
    u_c, beta = ib_implicit.penalised_velocity(u_b, grid, c_fixed, visc, dt, sigma_ref)
    if slab is not None:
        # the free spheres' face fractions on every face (a wall axis' face 0 holds none)
        occ = tuple(ib.with_wall_face(t, grid, c) for c, (t, _) in enumerate(c_free))
        u_c, beta = porous.penalise(u_c, beta, grid, slab, u_ref, nu, dt, occ)
    return u_c, beta


def ib_fluid_step(grid: Grid, h: Hydro, x, v, w, radius: float, rho, nu, dt, n_force=None, body=None,
                  ddt_voidfraction: bool = False, iterations: int = 1, forcing: str = "cfdem",
                  sigma_ref: float = ib.SIGMA_REF, advection_substeps: int = 1, geom: Geometry | None = None,
                  force_timing: str = "start", solver_iterations: int = 10, n_free: int | None = None,
                  advection_cfl: float = 0.0, slab=None, warm_start: bool = False) -> Hydro:
    """One fluid step with immersed spheres (steps 1-5 of the module docstring).

    Args:
      grid: the fluid grid; h: the current :class:`Hydro`.
      x, v, w: (P, 3) centres [m], velocities [m/s], angular velocities [rad/s]
        of every immersed sphere (free ones first).
      radius [m]; rho [kg/m^3]; nu [m^2/s]; dt: fluid step [s].
      n_force: forces are returned for the first ``n_force`` spheres (default all).
      body: optional (3,) body acceleration of the liquid [m/s^2] (validation cases).
      forcing: "cfdem" (cfdemSolverIB's blend, once per pass) or "consistent"
        (:func:`~vigs_jax.fluid.ib.correct_velocity_consistent`, calibrated by
        ``sigma_ref``); two diagnostics of docs/coupling_factors.md:
        "cfdem_full" (passes after the first re-impose the fully covered faces
        only: the projection's leak without a second blend) and
        "consistent_body" (the consistent blend's rate from the body's speed).
      advection_substeps, advection_cfl: see :func:`~vigs_jax.fluid.navier_stokes.predictor`.
      geom: the spheres' :class:`Geometry` if already built (fluid sub-steps).
      force_timing: "start" (cfdemSolverIB: the force from the fields at the step's
        start, i.e. the previous step's answer to the spheres' previous motion) or
        "end" (from the fields this step leaves, which answer the motion ``v``, ``w``
        given now: one fluid step less lag in the held force; measured on the demo
        bed and a wall rebound: no gain, docs/coupling_factors.md).
        "implicit" (:mod:`~vigs_jax.fluid.ib_implicit`: on the prescribed spheres (those after
        the first ``n_free``) and the wall, the correction as an implicit penalisation solved
        with the pressure, ``solver_iterations`` PCG iterations; on the free spheres the
        consistent blend before it. One pass. Free spheres are left out of the joint solve
        because touching ones seal liquid pockets whose volume their relative motion changes:
        with them in it, the bed's first steps stopped on overlaps within 1.3 ms).
      n_free: the leading spheres that move freely (forcing "implicit"; default ``n_force``).
      slab: a :class:`~vigs_jax.fluid.porous.Slab` (the layer as a moving porous slab) whose
        Darcy-Forchheimer resistance joins the implicit penalisation (forcing "implicit" only).
      warm_start: forcing "implicit": the PCG starts from ``h.phi_ib`` (the last step's
        correction beyond the plain projection) and the returned Hydro carries this step's.
      iterations: correction + projection passes (multi-direct forcing, Luo et al.
        2007). One pass (cfdemSolverIB, the default) leaves the projection's leak
        through the spheres: at d/dx = 8 the force on a sphere of a simple cubic
        array is 11-27 % below Zick & Homsy's for phi = 0.027-0.216; 3 passes:
        -0.3 to -4.7 % (docs/fluid_validation.md), but with the explicit coupling
        they blow up the dense paper bed within 15 ms (docs/vigs.md).
    Returns:
      the new :class:`Hydro` (force/torque on the spheres from the fields at the
      start of the step, see the module docstring, or with ``force_timing="end"``
      from the fields it leaves).
    """
    if force_timing not in ("start", "end"):
        raise ValueError(f"force_timing = {force_timing!r}: must be 'start' or 'end'")
    if forcing == "implicit" and (iterations != 1 or ddt_voidfraction):
        raise ValueError(f"forcing 'implicit' solves the correction with the pressure in one pass and has no "
                         f"d(alpha)/dt source: iterations = {iterations} (must be 1), "
                         f"ddt_voidfraction = {ddt_voidfraction} (must be False)")
    if warm_start and (forcing != "implicit" or h.phi_ib is None):
        raise ValueError(f"a warm start needs forcing 'implicit' and a Hydro with phi_ib (the coupled model's "
                         f"fluid.ib_solver_warm_start): forcing = {forcing!r}, phi_ib = "
                         f"{'None' if h.phi_ib is None else 'set'}")
    if slab is not None and forcing != "implicit":
        raise ValueError(f"a porous slab is solved with the implicit penalisation: forcing = {forcing!r} "
                         f"(must be 'implicit')")
    solve = poisson_solver(grid, str(x.dtype))
    n = x.shape[0] if n_force is None else n_force
    if geom is None:
        free = (n if n_free is None else n_free) if forcing == "implicit" else None
        geom = geometry(grid, x, v, w, radius, h.s_wall, free)
    cov, coeffs, alpha = geom.cov, geom.coeffs, geom.alpha
    pu = padded_velocity(h.u, grid)  # shared by the force and the predictor
    cov_f = jax.tree_util.tree_map(lambda q: q[:n], cov)
    if force_timing == "start":
        f, t = ib.hydro_force(grid, cov_f, h.u, h.p, rho, nu, pu)
    u, p = navier_stokes.step(h.u, grid, solve, nu, dt, body, pu=pu, advection_substeps=advection_substeps,
                              advection_cfl=advection_cfl)
    source = (alpha - h.alpha) / dt if ddt_voidfraction else None
    u2, impulse, phi_ib = u, 0.0, h.phi_ib
    visc = nu * dt / grid.dx**2
    if forcing == "implicit":
        u_c, beta = implicit_penalty(grid, u, geom, nu, dt, sigma_ref, slab, h.u)
        u2, phi, g, _, departure = ib_implicit.weighted_projection(
            u_c, beta, grid, solve, dt, solver_iterations, h.phi_ib if warm_start else None)
        p = p + phi
        phi_ib = departure if warm_start else h.phi_ib
        # what the solids put in: the penalty and the pressure they withheld, dt (1 - beta) grad(phi)
        # (a plain projection's grad(phi) sums to the walls' pressure force, not the solids')
        impulse = rho * grid.cell_volume * jnp.stack([jnp.sum(u_c[c] - u[c] + dt * (1.0 - beta[c]) * g[c])
                                                      for c in range(3)])
    else:
        for k in range(iterations):
            # materialised: otherwise XLA fuses the correction into its consumers (the
            # divergence reads every face twice, the gradient update once more) and
            # recomputes it there; 164-169 against 177-189 ms per d/8 step, side by side
            if forcing.startswith("consistent"):
                rate = "body" if forcing == "consistent_body" else "slip"
                u_c = ib.correct_velocity_consistent(u2, grid, coeffs, visc, dt, sigma_ref, iterations, rate)
            elif forcing == "cfdem_full" and k > 0:
                # later passes re-impose the fully covered faces only (the leak, not the blend)
                u_c = ib.correct_velocity(u2, grid, tuple((jnp.where(t >= 1.0, t, 0.0), jnp.where(t >= 1.0, r, 0.0))
                                                          for t, r in coeffs))
            else:
                u_c = ib.correct_velocity(u2, grid, coeffs)
            u_c = jax.lax.optimization_barrier(u_c)
            impulse = impulse + rho * grid.cell_volume * jnp.stack([jnp.sum(u_c[c] - u2[c]) for c in range(3)])
            u2, phi = project(u_c, grid, solve, dt, source)
            p = p + phi
    if force_timing == "end":
        f, t = ib.hydro_force(grid, cov_f, u2, p, rho, nu)
    return h.set(u=u2, p=p, alpha=alpha, force=f, torque=t, impulse=impulse, cfl=max_cfl(u2, grid, dt),
                 phi_ib=phi_ib)


def max_cfl(u, grid: Grid, dt):
    """max over components of |u_c| dt / dx."""
    return max_abs(*u) * dt / grid.dx




def buoyancy(radius: float, rho_f, gravity, dtype):
    """Archimedes' force -rho_f V_p g on each sphere [N], (3,)."""
    vol = (4.0 / 3.0) * math.pi * radius**3
    return (-rho_f * vol * gravity).astype(dtype)


__all__ = ["Geometry", "Hydro", "buoyancy", "fluid_fraction", "geometry", "ib_fluid_step", "implicit_penalty",
           "max_cfl"]
