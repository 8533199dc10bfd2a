"""The resolved touching hexagonal layer's Stokes permeability against Ergun's (fluid/porous.py).

fluid.layer: porous resists the liquid's motion through the layer with Ergun's Darcy coefficient
D = 150 (1 - eps)^2 / (eps^3 d^2). Here the layer itself is resolved: one periodic cell of the
touching hexagonal lattice (x period d, z period sqrt(3) d rounded to whole cells, two spheres),
layers stacked H = 4 d apart along y, Stokes flow along y driven by a body force g, solved to its
steady state with the implicit correction (forcing "implicit", the spheres prescribed) by
Newton-GMRES (cases.steady_state), so the answer is the time-consistent drag of the grid.
D_resolved = g H / (nu U L), U the superficial speed, L = d the layer's thickness.

    python validation/layer_permeability.py [--grids 8 12 16] [--json docs/layer_permeability.json]
"""
from __future__ import annotations

import argparse
import json
import math
import time

import jax
import jax.numpy as jnp


def resolved(cpd: int, height_d: float = 4.0, visc_number: float = 0.15, solver_iterations: int = 30):
    """One periodic cell of the touching hexagonal layer at d / dx = ``cpd``; a dict."""
    jax.config.update("jax_enable_x64", True)
    from vigs_jax.fluid.cases import steady_state
    from vigs_jax.fluid.grid import Grid
    from vigs_jax.fluid.ib_step import Hydro, fluid_fraction, ib_fluid_step
    from vigs_jax.fluid import ib
    from vigs_jax.fluid.porous import ergun_coefficients

    d, nu, rho = 1.0, 1.0, 1.0
    dx = d / cpd
    nz = int(round(math.sqrt(3.0) * cpd))
    ny = int(round(height_d * cpd))
    grid = Grid((cpd, ny, nz), dx, origin=(0.0, 0.0, 0.0), periodic=(True, True, True))
    lz = nz * dx
    yc = 0.5 * ny * dx
    x = jnp.asarray([[0.25 * d, yc, 0.25 * lz], [0.75 * d, yc, 0.75 * lz]])
    z = jnp.zeros(grid.shape)
    h = Hydro(u=(z, z, z), p=z, alpha=fluid_fraction(grid, ib.cover(grid, x, d / 2), z), s_wall=z,
              force=jnp.zeros((0, 3)), torque=jnp.zeros((0, 3)), impulse=jnp.zeros(3), cfl=jnp.zeros(()))
    g = 1e-3  # Re = U d / nu ~ 1e-6: Stokes
    dt = visc_number * dx**2 / nu
    body = jnp.asarray([0.0, g, 0.0])
    zero = jnp.zeros_like(x)

    def step(u):
        return ib_fluid_step(grid, h.set(u=u), x, zero, zero, d / 2, rho, nu, dt, n_force=0, body=body,
                             forcing="implicit", solver_iterations=solver_iterations, n_free=0).u

    t0 = time.perf_counter()
    u, info = steady_state(step, h.u)
    wall = time.perf_counter() - t0
    u_sup = float(jnp.mean(u[1]))
    solid = 2.0 * (math.pi / 6.0) * d**3 / (d * lz * d)  # the two spheres in their slab d x lz x d
    eps = 1.0 - solid
    darcy_e, _ = ergun_coefficients(eps, d)
    darcy_r = g * ny * dx / (nu * u_sup * d)
    return {"cells_per_d": cpd, "cells": list(grid.shape), "z_period_over_sqrt3d": lz / (math.sqrt(3.0) * d),
            "porosity": eps, "darcy_resolved_d2": darcy_r * d**2, "darcy_ergun_d2": darcy_e * d**2,
            "resolved_over_ergun": darcy_r / darcy_e, "steady_residual": info["residual"],
            "newton": info["newton"], "jacobian_products": info["products"], "wall_s": wall}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--grids", type=int, nargs="+", default=[8, 12, 16])
    ap.add_argument("--json", default="docs/layer_permeability.json")
    args = ap.parse_args(argv)
    rows = []
    for cpd in args.grids:
        rows.append(resolved(cpd))
        print(json.dumps(rows[-1]), flush=True)
        with open(args.json, "w") as f:
            json.dump(rows, f, indent=1)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
