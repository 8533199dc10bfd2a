"""Boussinesq natural convection on the project's MAC grid (paper Table II, Fig. 15).

Equations (SI units, T in K):

    (1/gamma) du/dt + I [u . grad u] = -grad p + nu lap(u) - beta (T - T_ref) g,   div u = 0,
    dT/dt + div(u T) = kappa lap(T),

with p the kinematic pressure [m^2/s^2], g the gravity vector (pointing down) and
T_ref any constant (it only shifts p). The temperature is a cell-centred scalar
on the same grid as the velocity: advected in conservative flux form with the
same van Leer-limited upwind faces as momentum, diffused with the seven-point
Laplacian. Walls are Dirichlet (a fixed temperature: odd mirror about the wall
value) or adiabatic (even mirror).

Momentum is the projection step of :mod:`navier_stokes` with the buoyancy on the
vertical faces. Two regimes share it:

* ``inertia=True, gamma=1``: the full Boussinesq equations (de Vahl Davis' cavity
  at Pr = 0.71).
* ``inertia=False``: infinite Prandtl number (Stokes flow), the Table II fluids at
  Pr ~ 3.5e4 (Re ~ 1e-3). The physical momentum relaxation (nu k^2 ~ 1e5 faster
  than the thermal one) would need ~1e7 explicit steps, so the momentum equation
  is integrated in pseudo-time: ``gamma`` scales du/dt only. Steady states (and
  the marginal state at convection onset, which is steady: exchange of
  stabilities) do not depend on gamma; the driver runs to a measured steady
  state. gamma = kappa / nu puts momentum and heat on one clock, so the explicit
  time step is the thermal one.

The cylinder wall is the same direct-forcing immersed boundary as in the
immersed runs: every face is scaled by (1 - solid fraction) and re-projected
(``passes`` times), and the temperature of the solid cells is relaxed to the wall
temperature by the same fraction.
"""
from __future__ import annotations

import dataclasses
from typing import NamedTuple, Optional, Tuple

import jax
import jax.numpy as jnp
import numpy as np

from .grid import EVEN, FACE, Grid, enforce_walls, pad, shift
from .navier_stokes import predictor, upwind_padded
from .pressure import project

Walls = Tuple[Tuple[Optional[float], Optional[float]], ...]


@dataclasses.dataclass(frozen=True)
class Thermal:
    """Static description of a Boussinesq problem (hashable).

    Attributes:
      walls: per axis (lower, upper) wall temperature [K], None for adiabatic
        (ignored along periodic axes).
      solid_temperature: temperature imposed in the immersed solid [K] (None: no solid).
      inertia: keep u . grad u (False: Stokes flow, infinite Prandtl number).
      passes: immersed-boundary correction + projection passes per step.
    """

    walls: Walls
    solid_temperature: Optional[float] = None
    inertia: bool = True
    passes: int = 2


class Coefficients(NamedTuple):
    """Traced material numbers (SI): kinematic viscosity nu [m^2/s], diffusivity
    kappa [m^2/s], expansion beta [1/K], gravity g (3,) [m/s^2], T_ref [K] and the
    pseudo-time factor gamma [-] (1: physical time)."""

    nu: jnp.ndarray
    kappa: jnp.ndarray
    beta: jnp.ndarray
    g: jnp.ndarray
    t_ref: jnp.ndarray
    gamma: jnp.ndarray


class Flow(NamedTuple):
    """State: face velocity u (3 x grid.shape) [m/s], kinematic pressure p
    (grid.shape) [m^2/s^2], temperature T (grid.shape) [K]."""

    u: tuple
    p: jnp.ndarray
    T: jnp.ndarray


def pad_scalar(T, grid: Grid, axis: int, walls: Walls, w: int = 3):
    """``T`` with ``w`` ghost layers along ``axis``: wrap (periodic), even mirror
    (adiabatic) or odd mirror about the wall temperature (Dirichlet)."""
    per = grid.periodic[axis]
    ap = pad(T, axis, per, EVEN, w)
    if per:
        return ap
    lo, hi = walls[axis]
    m = ap.shape[axis]
    parts = [jax.lax.slice_in_dim(ap, 0, w, axis=axis), jax.lax.slice_in_dim(ap, w, m - w, axis=axis),
             jax.lax.slice_in_dim(ap, m - w, m, axis=axis)]
    if lo is not None:
        parts[0] = 2.0 * lo - parts[0]
    if hi is not None:
        parts[2] = 2.0 * hi - parts[2]
    return jnp.concatenate(parts, axis=axis)


def scalar_advection(T, u, grid: Grid, walls: Walls):
    """-div(u T) [K/s] on the cells: flux form with van Leer-limited upwind faces.

    Wall faces carry no flux (u_n = 0 there), so the heat content changes only by
    diffusion through the walls.
    """
    acc = 0.0
    for d in range(3):
        face = upwind_padded(pad_scalar(T, grid, d, walls), d, u[d], o=0)  # lower face of each cell
        flux = u[d] * face
        acc = acc - (shift(flux, 1, d, grid.periodic[d], FACE) - flux) / grid.dx
    return acc


def scalar_laplacian(T, grid: Grid, walls: Walls):
    """Seven-point lap(T) [K/m^2] with the wall ghosts of :func:`pad_scalar`."""
    acc = 0.0
    n = T.shape
    for d in range(3):
        ap = pad_scalar(T, grid, d, walls, 1)
        acc = acc + (jax.lax.slice_in_dim(ap, 0, n[d], axis=d) + jax.lax.slice_in_dim(ap, 2, n[d] + 2, axis=d) - 2.0 * T)
    return acc / grid.dx**2


def buoyancy(T, grid: Grid, co: Coefficients):
    """-beta (T - T_ref) g on each face component [m/s^2] (T averaged to the face)."""
    out = []
    for c in range(3):
        tf = 0.5 * (T + shift(T, -1, c, grid.periodic[c], EVEN))
        out.append(-co.beta * (tf - co.t_ref) * co.g[c])
    return tuple(out)


def wall_gradient(T, grid: Grid, axis: int, side: int, t_wall: float):
    """dT/dn into the fluid at a Dirichlet wall [K/m], per wall face (the other two axes).

    Second-order one-sided difference through the wall value and the first two
    cell centres (at dx/2 and 3dx/2): (9 T_0 - T_1 - 8 T_w) / (3 dx).
    """
    take = lambda i: jax.lax.index_in_dim(T, i, axis=axis, keepdims=False)  # noqa: E731
    n = T.shape[axis]
    t0, t1 = (take(0), take(1)) if side == 0 else (take(n - 1), take(n - 2))
    return (9.0 * t0 - t1 - 8.0 * t_wall) / (3.0 * grid.dx)


def stable_dt(grid: Grid, nu_eff, kappa, u_max=0.0, cfl: float = 0.4, safety: float = 0.9):
    """Largest explicit step [s] of the coupled advection-diffusion update.

    Forward Euler of the seven-point diffusion plus upwinded advection is stable
    (positive coefficients) while dt (2 n D / dx^2 + n |u|max / dx) <= 1, with n the
    number of non-trivial axes and D = max(gamma nu, kappa); the advective CFL
    |u|max dt / dx <= cfl is the TVD bound of the limiter. ``u_max`` may be traced.
    """
    dims = sum(1 for n in grid.shape if n > 1)
    rate = 2.0 * dims * max(nu_eff, kappa) / grid.dx**2 + dims * u_max / grid.dx
    return jnp.minimum(safety / rate, cfl * grid.dx / jnp.maximum(u_max, 1e-30))


def make_step(grid: Grid, th: Thermal, solve, solid=None, solid_faces=None):
    """``step(flow, co, dt) -> flow``: heat, then momentum with the new temperature.

    solve: the pressure solver (:func:`pressure.poisson_solver`).
    solid: static cell solid fraction (grid.shape) or None; solid_faces: its face
    averages per component (3 x grid.shape), the correction T_c of ``ib``.
    """
    walls = th.walls

    def step(f: Flow, co: Coefficients, dt) -> Flow:
        T = f.T + dt * (scalar_advection(f.T, f.u, grid, walls) + co.kappa * scalar_laplacian(f.T, grid, walls))
        if solid is not None:
            T = (1.0 - solid) * T + solid * th.solid_temperature
        g = co.gamma
        u = predictor(f.u, grid, g * co.nu, dt, cfl_cap=None, inertia=th.inertia)
        b = buoyancy(T, grid, co)
        u = enforce_walls(tuple(u[c] + dt * g * b[c] for c in range(3)), grid)
        # the projection's pressure is gamma * p over a pseudo step (kinematic p for gamma = 1)
        u, phi = project(u, grid, solve, dt)
        p = phi
        if solid_faces is not None:
            for _ in range(th.passes):
                u = enforce_walls(tuple((1.0 - solid_faces[c]) * u[c] for c in range(3)), grid)
                u, phi = project(u, grid, solve, dt)
                p = p + phi
        return Flow(u=u, p=p / g, T=T)

    return step


def face_fractions(grid: Grid, solid) -> tuple:
    """Face averages of a cell solid fraction per component (the IB's T_c), clipped to 1."""
    s = jnp.asarray(solid)
    return tuple(jnp.minimum(0.5 * (s + shift(s, -1, c, grid.periodic[c], EVEN)), 1.0) for c in range(3))


def conduction_profile(grid: Grid, axis: int, t_lo: float, t_hi: float, dtype=np.float64):
    """Linear conduction temperature between walls at t_lo (lower) and t_hi (upper) [K]."""
    y = (np.arange(grid.shape[axis]) + 0.5) / grid.shape[axis]
    shape = [1, 1, 1]
    shape[axis] = -1
    return np.broadcast_to((t_lo + (t_hi - t_lo) * y).reshape(shape), grid.shape).astype(dtype)


__all__ = ["Coefficients", "Flow", "Thermal", "buoyancy", "conduction_profile", "face_fractions", "make_step",
           "pad_scalar", "scalar_advection", "scalar_laplacian", "stable_dt", "wall_gradient"]
