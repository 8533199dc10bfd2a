"""The immersed bed: the DEM coupled to the resolved fluid (CFDEMcoupling cfdemSolverIB).

Every ``coupling_interval`` DEM steps (one fluid step dt_f), after the DEM step
that completes the interval, in cfdemSolverIB's order (physics.md section 3):

  1. solid fractions of the cells each sphere (free and layer) covers, at the
     spheres' new positions (fluid/ib.py);
  2. hydrodynamic force and torque on each free sphere from the current fluid
     fields, integral of rho_f (nu lap U - grad p) over its cells; held over the
     next ``coupling_interval`` DEM steps together with buoyancy -rho_f V_p g;
  3. the whole-domain Navier-Stokes step, ignoring the particles (projection);
  4. velocity correction to v_p + omega_p x r inside the spheres, and to zero
     outside the cylinder (the side wall is a static immersed boundary);
  5. a second projection (steps 4-5 repeated ``fluid.ib_iterations`` times,
     multi-direct forcing), lap(phi) = div U / dt_f, U -= dt_f grad phi, p += phi,
     so the corrected field is divergence-free. CFDEM can add d(alpha)/dt to the
     source (``fluid.ddt_voidfraction``, opt-in as in CFDEM): measured on a sphere
     moving at 0.5 m/s at d/4 it makes the force oscillate at +-0.33 N, 50x the
     drag (7e-3 N without it), as the discrete alpha jumps cell by cell; so off.

The layer spheres are immersed boundaries moving with the layer, so the
vibrating wall is permeable to the liquid. Pressure is kinematic (p/rho_f) and
excludes the hydrostatic part: gravity acts on the liquid through buoyancy only.
"""
from __future__ import annotations

import dataclasses as _dc
import math
from typing import Any

import jax
import jax.numpy as jnp
from jax_md import dataclasses

from .dem.model import DEM, ERR_CFL, ERR_FLUID_NONFINITE, State
from .fluid import ib, navier_stokes
from .fluid.grid import Grid, divergence, max_abs, padded_velocity, to_centers
from .fluid.pressure import poisson_solver, project


@dataclasses.dataclass
class Hydro:
    """Fluid and coupling state of an immersed scene (a pytree in State.hydro).

    u: 3 face arrays of the grid shape, fluid velocity [m/s] (MAC, fluid/grid.py).
    p: (nx, ny, nz) kinematic pressure without the hydrostatic part [m^2/s^2].
    alpha: (nx, ny, nz) fluid fraction at the last correction.
    s_wall: (nx, ny, nz) static solid fraction of the cylinder wall.
    force, torque: (N, 3) stress force [N] and torque [N m] on the free spheres,
      held until the next fluid step (buoyancy is added in :meth:`Immersed.loads`).
    impulse: (3,) momentum the last velocity correction put into the fluid [kg m/s].
    cfl: () max |u_c| dt_f / dx of the last fluid step.
    """

    u: Any
    p: jnp.ndarray
    alpha: jnp.ndarray
    s_wall: jnp.ndarray
    force: jnp.ndarray
    torque: jnp.ndarray
    impulse: jnp.ndarray
    cfl: jnp.ndarray


@_dc.dataclass(frozen=True, eq=False)
class Immersed(DEM):
    """A :class:`DEM` whose step also advances the fluid every coupling interval."""

    grid: Grid = None
    dry: DEM = None

    @classmethod
    def create(cls, **kw) -> "Immersed":
        fl = kw["scene"].fluid
        grid = Grid(tuple(fl.shape), fl.dx, tuple(fl.origin))
        return cls(grid=grid, dry=DEM(**kw), **kw)

    @property
    def n_couple(self) -> int:
        return self.scene.fluid.coupling_interval

    # ---- state --------------------------------------------------------------
    def init_state(self, pos, params, vel=None, omega=None) -> State:
        return self.attach(self.dry.init_state(pos, params, vel, omega), params)

    def attach(self, state: State, params) -> State:
        """``state`` immersed in liquid at rest (host call; replaces any fluid state)."""
        g, dt = self.grid, state.pos.dtype
        zeros = jnp.zeros(g.shape, dt)
        s_wall = jnp.asarray(ib.cylinder_wall_fraction(g, self.scene.cyl_radius), dt)
        x = self.all_positions(state.pos, state.phase, params)
        alpha = fluid_fraction(g, ib.cover(g, x, self.scene.radius), s_wall)
        n = self.scene.n_particles
        hydro = Hydro(u=(zeros, zeros, zeros), p=zeros, alpha=alpha, s_wall=s_wall,
                      force=jnp.zeros((n, 3), dt), torque=jnp.zeros((n, 3), dt),
                      impulse=jnp.zeros((3,), dt), cfl=jnp.zeros((), dt))
        return state.set(hydro=hydro)

    # ---- loads on the spheres -------------------------------------------------
    def buoyancy(self, params, dtype):
        """Archimedes' force -rho_f V_p g on each sphere [N], (3,)."""
        vol = (4.0 / 3.0) * math.pi * self.scene.radius**3
        return (-params.fluid_density * vol * params.gravity).astype(dtype)

    def loads(self, state: State, params):
        h = state.hydro
        return (state.force + h.force + self.buoyancy(params, state.pos.dtype), state.torque + h.torque)

    # ---- the coupling -------------------------------------------------------
    def couple(self, state: State, params) -> State:
        return jax.lax.cond(state.step % self.n_couple == 0, lambda s: self.fluid_step(s, params),
                            lambda s: s, state)

    def advance_steps(self, state: State, params, k: int) -> State:
        """``k`` DEM steps with the fluid step after every step whose count is a
        multiple of the coupling interval: the same operations as ``k`` calls of
        :meth:`step` (tested equal to round-off: XLA fuses the two programs
        differently), but the coupling test is not a ``cond``
        in every DEM step. XLA copied the fluid arrays through the untaken branch of
        each per-step ``cond``: 248-251 ms against 195-207 ms per coupled step at d/8
        (2 cores, side by side). Forward runs only (dynamic trip counts); gradients
        go through :meth:`step` (sensitivity.py)."""
        n = self.n_couple
        dem_steps = lambda s, m: jax.lax.fori_loop(0, m, lambda _, x: self.dem_step(x, params), s)  # noqa: E731
        first = n - state.step % n  # the first coupling comes after this many steps (1..n)
        head = jnp.minimum(first, k)
        count = jnp.where(first <= k, (k - first) // n + 1, 0)  # couplings in this block

        def interval(i, s):
            s = self.fluid_step(s, params)
            return dem_steps(s, jnp.minimum(n, k - first - i * n))  # up to the next coupling or the end

        return jax.lax.fori_loop(0, count, interval, dem_steps(state, head))

    def couple_batched(self, state: State, params) -> State:
        # The step count is the same in every member: test it once (unbatched), so
        # that the vmapped fluid step runs only on coupling steps, not as a select.
        return jax.lax.cond(state.step[0] % self.n_couple == 0, jax.vmap(self.fluid_step),
                            lambda s, p: s, state, params)

    def fluid_step(self, state: State, params) -> State:
        """Steps 1-5 of the module docstring (pure; one fluid step dt_f)."""
        h = state.hydro
        x, v, w = self.all_motion(state, params)
        out = ib_fluid_step(self.grid, h, x, v, w, self.scene.radius, params.fluid_density, params.viscosity,
                            params.dt * self.n_couple, n_force=self.scene.n_particles,
                            ddt_voidfraction=self.scene.fluid.ddt_voidfraction,
                            iterations=self.scene.fluid.ib_iterations)
        # out.cfl is max|u| dt/dx: a NaN or inf anywhere in u reaches it (grid.max_abs
        # propagates both), so two reductions test everything (4 isfinite passes and
        # their reductions cost ~10 ms at d/8)
        bad = ~(jnp.isfinite(out.cfl) & jnp.isfinite(max_abs(out.p)))
        err = state.error | jnp.where(bad, ERR_FLUID_NONFINITE, 0) | jnp.where(
            out.cfl > self.scene.fluid.max_cfl, ERR_CFL, 0)
        return state.set(hydro=out, error=err.astype(jnp.int32))

    # ---- observables --------------------------------------------------------
    def snapshot_extras(self, state: State, params) -> dict:
        return {"fluid_force": state.hydro.force, "fluid_torque": state.hydro.torque}

    def series_extras(self, state: State, params) -> dict:
        return {"fluid_ke": self.fluid_kinetic_energy(state, params), "cfl": state.hydro.cfl}

    def fields(self, state: State, params) -> dict:
        """Cell-centred fields for output: velocity (nx, ny, nz, 3) [m/s], pressure
        (nx, ny, nz) [Pa, hydrostatic part excluded], fluid fraction alpha."""
        h = state.hydro
        return {"velocity": to_centers(h.u, self.grid), "pressure": params.fluid_density * h.p, "alpha": h.alpha}

    def fluid_kinetic_energy(self, state: State, params):
        """0.5 rho_f sum |u|^2 dV over the grid faces [J]."""
        return 0.5 * params.fluid_density * self.grid.cell_volume * sum(jnp.sum(c * c) for c in state.hydro.u)

    def max_divergence(self, state: State, fluid_only: bool = True):
        """max |div U| dx / max|U| in the cells (fluid cells with alpha = 1 only by default)."""
        h = state.hydro
        div = jnp.abs(divergence(h.u, self.grid)) * self.grid.dx
        if fluid_only:
            div = jnp.where(h.alpha >= 1.0, div, 0.0)
        umax = max_abs(*h.u)
        return jnp.max(div) / jnp.maximum(umax, 1e-30)


def fluid_fraction(grid: Grid, cov, s_wall, s_p=None):
    """alpha = 1 - min(sum_p s_p + s_wall, 1) per cell; ``s_p``: the summed sphere
    fractions if already scattered (else from ``cov``)."""
    s_p = ib.scatter(grid, cov, cov.s) if s_p is None else s_p
    return 1.0 - jnp.minimum(s_p + s_wall, 1.0)


def ib_fluid_step(grid: Grid, h: Hydro, x, v, w, radius: float, rho, nu, dt, n_force=None, body=None,
                  ddt_voidfraction: bool = False, iterations: int = 1) -> Hydro:
    """One fluid step with immersed spheres (steps 1-5 of the module docstring).

    Args:
      grid: the fluid grid; h: the current :class:`Hydro`.
      x, v, w: (P, 3) centres [m], velocities [m/s], angular velocities [rad/s]
        of every immersed sphere (free ones first).
      radius [m]; rho [kg/m^3]; nu [m^2/s]; dt: fluid step [s].
      n_force: forces are returned for the first ``n_force`` spheres (default all).
      body: optional (3,) body acceleration of the liquid [m/s^2] (validation cases).
      iterations: correction + projection passes (multi-direct forcing, Luo et al.
        2007). One pass (cfdemSolverIB, the default) leaves the projection's leak
        through the spheres: at d/dx = 8 the force on a sphere of a simple cubic
        array is 11-27 % below Zick & Homsy's for phi = 0.027-0.216; 3 passes:
        -0.3 to -4.7 % (docs/fluid_validation.md), but with the explicit coupling
        they blow up the dense paper bed within 15 ms (docs/vigs.md).
    Returns:
      the new :class:`Hydro` (force/torque on the spheres from the fields at the
      start of the step, see the module docstring).
    """
    solve = poisson_solver(grid, str(x.dtype))
    cov = ib.cover(grid, x, radius)
    s_p, a, b = ib.rigid_moments(grid, cov, x, v, w)
    n = x.shape[0] if n_force is None else n_force
    pu = padded_velocity(h.u, grid)  # shared by the force and the predictor
    f, t = ib.hydro_force(grid, jax.tree_util.tree_map(lambda q: q[:n], cov), h.u, h.p, rho, nu, pu)
    u, p = navier_stokes.step(h.u, grid, solve, nu, dt, body, pu=pu)
    coeffs = ib.correction_coefficients(grid, s_p, a, b, h.s_wall)
    alpha = fluid_fraction(grid, cov, h.s_wall, s_p)
    source = (alpha - h.alpha) / dt if ddt_voidfraction else None
    u2, impulse = u, 0.0
    for _ in range(iterations):
        # materialised: otherwise XLA fuses the correction into its consumers (the
        # divergence reads every face twice, the gradient update once more) and
        # recomputes it there; 164-169 against 177-189 ms per d/8 step, side by side
        u_c = jax.lax.optimization_barrier(ib.correct_velocity(u2, grid, coeffs))
        impulse = impulse + rho * grid.cell_volume * jnp.stack([jnp.sum(u_c[c] - u2[c]) for c in range(3)])
        u2, phi = project(u_c, grid, solve, dt, source)
        p = p + phi
    return h.set(u=u2, p=p, alpha=alpha, force=f, torque=t, impulse=impulse, cfl=max_cfl(u2, grid, dt))


def max_cfl(u, grid: Grid, dt):
    """max over components of |u_c| dt / dx."""
    return max_abs(*u) * dt / grid.dx


__all__ = ["Hydro", "Immersed", "fluid_fraction", "ib_fluid_step", "max_cfl"]
