"""The whole-domain Navier-Stokes step (cfdemSolverIB's PISO step, done here by projection).

u* = u + dt (-div(u u) + nu lap(u) + b), then u = P(u*) with the pressure of the
projection. Advection is the conservative flux form on the MAC control volumes
with van Leer-limited upwind face values (TVD, second order in smooth regions;
the limiter's ghost values come from the same wall/periodic rules as every other
stencil), diffusion the explicit seven-point Laplacian with no-slip ghosts.
Because the diffusive update is applied before the projection, the projected
field is divergence-free to round-off next to the walls too (jax-cfd's
stand-alone explicit diffusion leaves ~0.1 there).

Stability (checked in config validation and by the CFL guard in the driver):
advective CFL = max|u| dt / dx below ~0.5 for forward Euler with a TVD limiter,
and the explicit viscous number nu dt / dx^2 <= 1/6.
"""
from __future__ import annotations

import jax
import jax.numpy as jnp

from .grid import EVEN, FACE, Grid, enforce_walls, laplacian_velocity, pad, shift, velocity_kind, view
from .pressure import project


CFL_CAP = 0.5  # TVD bound of forward Euler with a MUSCL-type limiter


def _van_leer(dm, dp):
    """Van Leer's harmonic-mean slope of two one-sided differences (0 at extrema)."""
    adm, adp = jnp.abs(dm), jnp.abs(dp)
    den = adm + adp
    # where, not maximum(den, eps): a masked branch keeps reverse-mode gradients finite
    return jnp.where(den > 0, (dm * adp + adm * dp) / jnp.where(den > 0, den, 1.0), 0.0)


def _upwind_face(phi, axis, periodic, kind, vel, o=0):
    """Limited value of ``phi`` between indices i+o-1 and i+o along ``axis`` (at
    index i), upwinded by the advecting velocity ``vel`` there."""
    return upwind_padded(pad(phi, axis, periodic, kind, 3), axis, vel, o)


def upwind_padded(ap, axis, vel, o=0):
    """:func:`_upwind_face` from ``ap``, the field already padded by 3 ghost layers
    along ``axis`` (lets a caller supply its own boundary values, e.g. a wall
    temperature)."""
    m = ap.shape[axis]
    n = m - 6
    # the limited slope of every point once (one division per point), then both
    # one-sided reconstructions are slices of it
    c = jax.lax.slice_in_dim(ap, 1, m - 1, axis=axis)
    slope = _van_leer(c - jax.lax.slice_in_dim(ap, 0, m - 2, axis=axis), jax.lax.slice_in_dim(ap, 2, m, axis=axis) - c)
    sv = lambda k: view(slope, k, axis, n, 2)  # noqa: E731  (slope is padded by 2)
    pv = lambda k: view(ap, k, axis, n, 3)  # noqa: E731
    left = pv(o - 1) + 0.5 * sv(o - 1)
    right = pv(o) - 0.5 * sv(o)
    return jnp.where(vel >= 0, left, right)


def _materialize(x):
    # Keep XLA from fusing the limiter into both users of the flux (each would
    # recompute it). Measured at 120x160x120 on a busy 2-core machine: 128 -> 125 ms,
    # within noise either way.
    return jax.lax.optimization_barrier(x)


def advection(u, grid: Grid, vmax=None) -> tuple:
    """-div(u u) of each component on its MAC control volume [m/s^2].

    ``vmax`` [m/s]: optional cap on the advecting velocity (see :func:`predictor`).
    """
    cap = (lambda v: v) if vmax is None else (lambda v: jnp.clip(v, -vmax, vmax))  # noqa: E731
    out = []
    for c in range(3):
        acc = 0.0
        for d in range(3):
            per = grid.periodic[d]
            if d == c:
                # control-volume faces at cell centres: between faces i and i+1.
                vel = cap(0.5 * (u[c] + shift(u[c], 1, c, per, FACE)))
                phi_f = _upwind_face(u[c], c, per, FACE, vel, o=1)
                flux = _materialize(vel * phi_f)  # at centre i
                acc = acc - (flux - shift(flux, -1, c, per, EVEN)) / grid.dx
            else:
                # control-volume faces on edges: lower face of cell j along d.
                vel = cap(0.5 * (u[d] + shift(u[d], -1, c, grid.periodic[c], velocity_kind(d, c))))
                phi_f = _upwind_face(u[c], d, per, velocity_kind(c, d), vel)
                flux = _materialize(vel * phi_f)  # on the lower d-face of each index; zero on walls
                acc = acc - (shift(flux, 1, d, per, FACE) - flux) / grid.dx
        out.append(acc)
    return tuple(out)


def predictor(u, grid: Grid, nu, dt, body=None, cfl_cap=CFL_CAP, lap=None, inertia: bool = True) -> tuple:
    """u* = u + dt (advection + nu lap(u) + body); wall faces kept at zero.

    Args:
      u: face field (3 arrays of grid.shape) [m/s]. nu: kinematic viscosity [m^2/s].
      dt: fluid step [s]. body: optional (3,) acceleration [m/s^2] (a driving
        pressure gradient in periodic tests; gravity is carried by the pressure).
      cfl_cap: the advecting velocity is clipped to cfl_cap dx/dt (None: no cap).
        Where the flow is slower (everywhere in the validation cases) nothing
        changes; in the jets through the vibrating layer's holes (CFL 2-4) the
        explicit TVD update would blow up, and the cap keeps it bounded at the
        price of under-transporting momentum in those cells. The driver records
        the uncapped CFL (Hydro.cfl) so the affected runs are known.
      lap: lap(u) if already computed (the coupling shares it with the force).
      inertia: False drops the advection term (Stokes flow; the Boussinesq solver
        at Prandtl ~ 3.5e4).
    """
    if inertia:
        adv = advection(u, grid, None if cfl_cap is None else cfl_cap * grid.dx / dt)
    else:
        adv = (0.0, 0.0, 0.0)
    lap = laplacian_velocity(u, grid) if lap is None else lap
    new = []
    for c in range(3):
        rhs = adv[c] + nu * lap[c]
        if body is not None:
            rhs = rhs + body[c]
        new.append(u[c] + dt * rhs)
    return enforce_walls(tuple(new), grid)


def step(u, grid: Grid, solve, nu, dt, body=None, cfl_cap=CFL_CAP, lap=None):
    """One projection step: returns (u_{n+1}, p) with p the kinematic pressure [m^2/s^2]."""
    u_star = predictor(u, grid, nu, dt, body, cfl_cap, lap)
    return project(u_star, grid, solve, dt)
