"""The vibrating layer as a moving porous slab (Darcy-Forchheimer), not as resolved spheres.

Why: the paper's layer is "a permeable vibrating wall allowing only liquid passage". Made of
touching spheres and resolved, its throats are ~1 cell at d/8 and the liquid the layer
displaces (3.14 m/s at Table I's vibration) passes them at 20-30x that speed, so the resolved
answer depends on the grid and needs ~40-50 advective sub-steps per fluid step
(docs/coupling_factors.md, "d/6, the paper bed"). A slab of the layer's thickness d and
porosity eps moving with the layer instead resists the liquid's motion relative to it with
OpenFOAM's DarcyForchheimer porosity source (explicitPorositySource),

    S = -(mu D + rho |U - v| F) (U - v)        [N/m^3],  U the superficial velocity,

with Ergun's coefficients (Ergun 1952) from the layer's porosity and diameter,

    D = A (1 - eps)^2 / (eps^3 d^2)   [1/m^2],   F = B (1 - eps) / (eps^3 d)   [1/m],

A = 150, B = 1.75 by default (OpenFOAM writes F as f/2). The rate lam = frac (nu D +
F |U - v|) [1/s] (frac: the part of the face's control volume inside the slab, so the slab
moves smoothly through the cells) enters the implicit penalisation of fluid/ib_implicit.py,
solved with the pressure: a steady state balances lam (U - v) against the pressure gradient
whatever dt_f (an explicit or split drag would give lam / (1 + lam dt) instead; lam dt ~ 1 at
Table I's step). |U - v| is taken from the step's start field (one Picard linearisation per
step, exact in a steady state).
"""
from __future__ import annotations

from typing import NamedTuple

import jax.numpy as jnp
import numpy as np

from .grid import EVEN, Grid, shift, to_centers


class Slab(NamedTuple):
    """A porous slab y_lo <= y <= y_hi moving with velocity ``v``.

    y_lo, y_hi: () [m]; v: (3,) [m/s]; darcy: D [1/m^2]; forch: F [1/m] (Ergun's, above).
    """

    y_lo: jnp.ndarray
    y_hi: jnp.ndarray
    v: jnp.ndarray
    darcy: float
    forch: float


def ergun_coefficients(porosity: float, diameter: float, a: float = 150.0, b: float = 1.75):
    """(D [1/m^2], F [1/m]) of Ergun's equation -dp/dy = mu D U + rho F U |U| for a bed of
    spheres of ``diameter`` [m] at ``porosity`` (U superficial)."""
    e = porosity
    return a * (1.0 - e) ** 2 / (e**3 * diameter**2), b * (1.0 - e) / (e**3 * diameter)


def layer_porosity(sites_xz: np.ndarray, cyl_radius: float, d: float, samples: int = 24) -> float:
    """Liquid fraction of the slab |y - y_layer| <= d/2, r <= R, holding the layer's spheres
    (host, once per scene). sites_xz: (Nw, 2) [m] sphere centres in the XZ plane (they may
    overlap: the union is counted). Midpoint sampling, ``samples`` points per diameter per
    axis. For an unbounded touching hexagonal layer the solid fraction is pi / (3 sqrt 3) =
    0.6046."""
    h = d / samples
    n = int(np.ceil(cyl_radius / h))
    c = (np.arange(-n, n) + 0.5) * h  # sample coordinates along x and z: c[i] = (i - n + 1/2) h
    ys = (np.arange(samples) + 0.5) * h - d / 2
    inside = np.zeros((2 * n, 2 * n, samples), bool)
    w = samples // 2 + 1
    for s in np.asarray(sites_xz):  # each site marks the samples of its own window
        i0, k0 = (int(np.floor(q / h)) + n - w for q in s)
        i0, k0 = max(i0, 0), max(k0, 0)
        xi, zk = c[i0:i0 + 2 * w], c[k0:k0 + 2 * w]
        r2 = (xi[:, None, None] - s[0]) ** 2 + (zk[None, :, None] - s[1]) ** 2 + ys[None, None, :] ** 2
        inside[i0:i0 + 2 * w, k0:k0 + 2 * w] |= r2 <= (d / 2) ** 2
    x, z = np.meshgrid(c, c, indexing="ij")
    keep = x**2 + z**2 <= cyl_radius**2
    return float(1.0 - inside[keep].mean())


def face_fractions(grid: Grid, y_lo, y_hi, dtype) -> tuple:
    """Per velocity component c, the part of each face's control volume in y that lies in
    [y_lo, y_hi]: (1, ny, 1) arrays broadcasting over the face arrays. The control volume of
    an x or z face spans its cell in y, that of a y face the half-cells either side of it."""
    y0, dx, ny = grid.origin[1], grid.dx, grid.shape[1]
    j = jnp.arange(ny, dtype=dtype)
    out = []
    for c in range(3):
        lo = y0 + (j - 0.5) * dx if c == 1 else y0 + j * dx
        frac = jnp.clip(jnp.minimum(lo + dx, y_hi) - jnp.maximum(lo, y_lo), 0.0, dx) / dx
        if c == 1 and not grid.periodic[1]:
            frac = frac.at[0].set(0.0)  # the lid face stays a wall
        out.append(frac.reshape(1, ny, 1))
    return tuple(out)


def penalise(u_pen, beta, grid: Grid, slab: Slab, u_ref, nu, dt, occupied=None):
    """Add the slab's resistance to an implicit penalisation (fluid/ib_implicit.py).

    u_pen, beta: the penalised predictor beta U* + (1 - beta) v_s and beta = 1 / (1 + lam_s dt)
    of the other solids (3 face arrays each); u_ref: the field (3 face arrays) whose slip
    |u_ref - v| sets the Forchheimer rate (the step's start field). occupied: per component the
    free spheres' solid fraction T of each face (3 face arrays) or None: the slab acts on the
    liquid only, so its rate is scaled by 1 - T (a sphere resting in the layer's hollows fills
    the slab's pores there; without it the slab would drag the fluid inside the sphere towards
    the layer's velocity and, through the stress integral, glue the sphere to the layer).
    Returns (u_pen, beta) of the combined penalty
    U = (U* + dt lam_s v_s + dt lam v) / (1 + dt lam_s + dt lam); faces inside a solid
    (beta = 0) are left rigid.
    """
    fr = face_fractions(grid, slab.y_lo, slab.y_hi, u_pen[0].dtype)
    rel = to_centers(u_ref, grid) - slab.v
    # sqrt(|rel|^2 + tiny): |.| has no derivative at 0 (liquid at rest, layer at a turning point),
    # and the sensitivities differentiate through this
    speed = jnp.sqrt(jnp.sum(rel * rel, axis=-1) + jnp.finfo(rel.dtype).tiny)
    out_u, out_b = [], []
    for c in range(3):
        # the cell speeds averaged onto the lower faces along c (face 0 of a wall axis: unused)
        s_face = 0.5 * (speed + shift(speed, -1, c, grid.periodic[c], EVEN))
        lam_dt = dt * fr[c] * (nu * slab.darcy + slab.forch * s_face)
        if occupied is not None:
            lam_dt = lam_dt * (1.0 - occupied[c])
        solid = beta[c] <= 0.0
        inv = 1.0 / jnp.where(solid, 1.0, beta[c])  # 1 + dt lam_s
        b = jnp.where(solid, 0.0, 1.0 / (inv + lam_dt))
        out_u.append(jnp.where(solid, u_pen[c], b * (u_pen[c] * inv + lam_dt * slab.v[c])))
        out_b.append(b)
    return tuple(out_u), tuple(out_b)


__all__ = ["Slab", "ergun_coefficients", "face_fractions", "layer_porosity", "penalise"]
