"""Particles as resolved, moving immersed boundaries (CFDEMcoupling cfdemSolverIB).

Every sphere (free and layer) covers a fixed K x K x K block of cells around its
centre, K = ceil(d/dx) + 1, so the work is P K^3 cell-particle entries with
static shapes, gathered and scattered with segment sums. Per entry:

  * solid fraction s (CFDEM voidFractionModel IB): the mean over the cell's 8
    vertices of the fraction of the centre-to-vertex segment inside the sphere
    (1 when the whole cell is inside). The cell's fluid fraction is
    alpha = 1 - min(sum_p s_p + s_wall, 1).
  * velocity correction (physics.md section 3, step 5): on each face,
    U <- (1 - S) U + sum_p s_p (v_p + omega_p x (x - x_p)). The particle sums are
    scattered to cell centres as S = sum s_p, A = sum s_p (v_p - omega_p x x_p)
    and B = sum s_p omega_p, averaged onto the faces, and evaluated there as
    A + B x x_face, which is exact wherever one sphere covers both cells of a face.
  * hydrodynamic force and torque (ShirgaonkarIB, Eq. 9-11): the integral of
    rho_f (nu lap U - grad p) over the cells the sphere covers (s_p > 0),
    unweighted, and of (x_cell - x_p) x (the same).

The cylinder's side wall is a static immersed boundary: the fraction of each
cell outside r <= R (computed once, by the same vertex rule) with velocity zero.
"""
from __future__ import annotations

import math
from typing import NamedTuple

import jax.numpy as jnp
import numpy as np

from .grid import EVEN, FACE, Grid, enforce_walls, laplacian_velocity, shift

_VERTS = np.array([[sx, sy, sz] for sx in (-0.5, 0.5) for sy in (-0.5, 0.5) for sz in (-0.5, 0.5)])


def block_size(radius: float, dx: float) -> int:
    """Cells per axis of a sphere's block (covers every cell it can touch)."""
    return int(math.ceil(2.0 * radius / dx - 1e-9)) + 1


class Cover(NamedTuple):
    """Cells covered by each sphere. P spheres, M = K^3 cells each.

    flat: (P, M) int32 flat cell index (grid.size where outside the grid).
    rel: (P, M, 3) cell centre minus sphere centre [m] (unwrapped).
    s: (P, M) solid fraction of each cell due to this sphere.
    """

    flat: jnp.ndarray
    rel: jnp.ndarray
    s: jnp.ndarray


def segment_inside(rel, h, radius):
    """Fraction of the segment rel -> rel + h inside a sphere at the origin.

    rel: (..., 3) segment start; h: (V, 3) segment vectors; returns (..., V).
    """
    a = jnp.sum(h * h, axis=-1)
    # explicit products: an einsum with a contraction of 3 became a slow dot here
    b = 2.0 * (rel[..., 0:1] * h[:, 0] + rel[..., 1:2] * h[:, 1] + rel[..., 2:3] * h[:, 2])
    c = jnp.sum(rel * rel, axis=-1, keepdims=True) - radius**2
    disc = b * b - 4.0 * a * c
    hit = disc > 0
    root = jnp.sqrt(jnp.where(hit, disc, 1.0))   # double where: finite reverse-mode gradients at disc <= 0
    t1 = (-b - root) / (2.0 * a)
    t2 = (-b + root) / (2.0 * a)
    return jnp.where(hit, jnp.clip(jnp.minimum(t2, 1.0) - jnp.maximum(t1, 0.0), 0.0, 1.0), 0.0)


def cover(grid: Grid, centers, radius: float) -> Cover:
    """The K^3 cells around each sphere and their solid fractions.

    centers: (P, 3) sphere centres [m]; radius [m].
    """
    dx = grid.dx
    k = block_size(radius, dx)
    origin = jnp.asarray(grid.origin, centers.dtype)
    offs = np.stack(np.meshgrid(*(np.arange(k),) * 3, indexing="ij"), -1).reshape(-1, 3)
    lo = jnp.floor((centers - radius - origin) / dx).astype(jnp.int32)  # (P, 3)
    idx = lo[:, None, :] + jnp.asarray(offs, jnp.int32)[None]  # (P, M, 3) unwrapped
    rel = origin + (idx.astype(centers.dtype) + 0.5) * dx - centers[:, None, :]
    shape = jnp.asarray(grid.shape, jnp.int32)
    inside = jnp.ones(idx.shape[:2], bool)
    wrapped = []
    for a in range(3):
        if grid.periodic[a]:
            wrapped.append(jnp.mod(idx[..., a], shape[a]))
        else:
            inside &= (idx[..., a] >= 0) & (idx[..., a] < shape[a])
            wrapped.append(jnp.clip(idx[..., a], 0, shape[a] - 1))
    flat = (wrapped[0] * grid.shape[1] + wrapped[1]) * grid.shape[2] + wrapped[2]
    flat = jnp.where(inside, flat, grid.size).astype(jnp.int32)
    h = jnp.asarray(_VERTS * dx, centers.dtype)
    s = jnp.mean(segment_inside(rel, h, radius), axis=-1)
    return Cover(flat=flat, rel=rel, s=jnp.where(inside, s, 0.0))


def cylinder_wall_fraction(grid: Grid, radius: float, axis: int = 1, samples: int = 64) -> np.ndarray:
    """Static solid fraction of each cell outside a cylinder r <= radius about ``axis``
    through the box centre line (x = z = 0), by the vertex rule (host, once)."""
    others = [a for a in range(3) if a != axis]
    c = [grid.centers(a) for a in others]
    cx, cz = np.meshgrid(*c, indexing="ij")
    t = (np.arange(samples) + 0.5) / samples
    frac = np.zeros_like(cx)
    for vx in (-0.5, 0.5):
        for vz in (-0.5, 0.5):
            px = cx[..., None] + t * vx * grid.dx
            pz = cz[..., None] + t * vz * grid.dx
            frac += np.mean(np.hypot(px, pz) > radius, axis=-1) / 4.0
    shape = [1, 1, 1]
    for a in others:
        shape[a] = grid.shape[a]
    return np.broadcast_to(frac.reshape(shape), grid.shape).copy()


def scatter(grid: Grid, cov: Cover, values) -> jnp.ndarray:
    """Sum per-entry ``values`` (P, M[, k]) into a flat cell field (size[, k])."""
    extra = values.shape[2:]
    out = jnp.zeros((grid.size + 1,) + extra, values.dtype)
    out = out.at[cov.flat.reshape(-1)].add(values.reshape((-1,) + extra))
    return out[:-1]


def rigid_moments(grid: Grid, cov: Cover, centers, vel, omega):
    """Cell fields S (shape), A (shape + (3,)), B (shape + (3,)) of the correction."""
    s = cov.s[..., None]
    a_p = vel - jnp.cross(omega, centers)  # v_p - omega_p x x_p, (P, 3)
    vals = jnp.concatenate([cov.s[..., None], s * a_p[:, None, :], s * omega[:, None, :]], axis=-1)
    f = scatter(grid, cov, vals).reshape(grid.shape + (7,))
    return f[..., 0], f[..., 1:4], f[..., 4:7]


def correction_coefficients(grid: Grid, s_cells, a_cells, b_cells, s_wall=None):
    """Per face component c: (T_c, R_c) with the correction U_c <- (1 - T_c) U_c + R_c.

    s_cells, a_cells, b_cells: from :func:`rigid_moments` (grid shape, + (3,));
    s_wall: static wall fraction or None. T = min(S_p + S_wall, 1) on the face and
    R = S_p (A + B x x_face)_c, rescaled by 1/(S_p + S_wall) where the solids
    overlap. Computed once per fluid step and reused by every correction pass.
    """
    out = []
    for c in range(3):
        per = grid.periodic[c]
        face_avg = lambda q: 0.5 * (q + shift(q, -1, c, per, EVEN))  # noqa: E731
        sp = face_avg(s_cells)
        sw = 0.0 if s_wall is None else face_avg(s_wall)
        a = face_avg(a_cells[..., c])
        c1, c2 = (c + 1) % 3, (c + 2) % 3
        # (B x x)_c from 1-D coordinates broadcast over the grid (no grid-sized constant)
        x1, x2 = (_coord(grid, ax, c, s_cells.dtype) for ax in (c1, c2))
        rig = a + face_avg(b_cells[..., c1]) * x2 - face_avg(b_cells[..., c2]) * x1
        total = sp + sw
        over = total > 1.0
        scale = jnp.where(over, 1.0 / jnp.where(over, total, 1.0), 1.0)
        out.append((jnp.minimum(total, 1.0), scale * rig))
    return tuple(out)


def correct_velocity(u, grid: Grid, coeffs):
    """Impose the rigid-body velocity inside the solids (step 5 of physics.md section 3).

    u: face field (3 arrays); coeffs: from :func:`correction_coefficients`.
    Wall faces stay zero (a sphere touching a wall must not move the wall face).
    """
    return enforce_walls(tuple((1.0 - t) * u[c] + r for c, (t, r) in enumerate(coeffs)), grid)


def _coord(grid: Grid, axis: int, staggered: int, dtype):
    """Coordinate along ``axis`` of a field staggered along ``staggered``, broadcastable."""
    x = grid.faces(axis) if axis == staggered else grid.centers(axis)
    shape = [1, 1, 1]
    shape[axis] = -1
    return jnp.asarray(x, dtype).reshape(shape)


def stress_density(u, p, grid: Grid, rho, nu, lap=None):
    """rho (nu lap U - grad p) at cell centres [N/m^3], shape + (3,); p kinematic [m^2/s^2].

    ``lap``: lap(u) on the faces if already computed."""
    lap = laplacian_velocity(u, grid) if lap is None else lap
    comps = []
    for c in range(3):
        per = grid.periodic[c]
        lap_c = 0.5 * (lap[c] + shift(lap[c], 1, c, per, FACE))
        gp = (shift(p, 1, c, per, EVEN) - shift(p, -1, c, per, EVEN)) / (2.0 * grid.dx)
        comps.append(rho * (nu * lap_c - gp))
    return jnp.stack(comps, axis=-1)


def hydro_force(grid: Grid, cov: Cover, density_field):
    """Force [N] and torque [N m] on each sphere, (P, 3) each."""
    idx = cov.flat.reshape(-1)
    on = (cov.s > 0)[..., None]
    # one gather per component, out-of-grid entries filled with 0 (no padded copy)
    f = jnp.stack([jnp.take(density_field[..., k].reshape(-1), idx, mode="fill", fill_value=0.0)
                   for k in range(3)], axis=-1).reshape(cov.flat.shape + (3,))
    f = jnp.where(on, f, 0.0) * grid.cell_volume
    return jnp.sum(f, axis=1), jnp.sum(jnp.cross(cov.rel, f), axis=1)
