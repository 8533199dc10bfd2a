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

import jax
import jax.numpy as jnp
import numpy as np

from .grid import EVEN, GHOST, Grid, pad, padded, padded_velocity, view, window

_VERTS = np.array([[sx, sy, sz] for sx in (-0.5, 0.5) for sy in (-0.5, 0.5) for sz in (-0.5, 0.5)])


def block_size(radius: float, dx: float) -> int:
    """Cells per axis of a sphere's block (covers every cell it can touch)."""
    return int(math.ceil(2.0 * radius / dx - 1e-9)) + 1


class Cover(NamedTuple):
    """Cells covered by each sphere. P spheres, M = K^3 cells each.

    flat: (P, M) int32 flat cell index (grid.size where outside the grid).
    rel: (P, M, 3) cell centre minus sphere centre [m] (unwrapped).
    s: (P, M) solid fraction of each cell due to this sphere (also computed for
      entries outside the grid, which every use drops through ``flat``).
    lo: (P, 3) int32 index of the block's lower cell (unwrapped; kept within
      [-(GHOST - 1), n - K + 1] along wall axes, see :func:`cover`).
    """

    flat: jnp.ndarray
    rel: jnp.ndarray
    s: jnp.ndarray
    lo: jnp.ndarray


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
    # Along a wall axis the block is held within [-(GHOST - 1), n - K + 1] so that
    # the block stencils of :func:`hydro_force` read inside the padded fields. A
    # sphere pushed further out (overlapping a wall by more than ~1.5 dx) loses no
    # in-grid cell by this: its in-grid cells lie within the held block.
    lo = jnp.stack([lo[:, a] if grid.periodic[a] else jnp.clip(lo[:, a], 1 - GHOST, grid.shape[a] - k + 1)
                    for a in range(3)], axis=-1)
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
    # s is not masked by ``inside``: the flat index already drops those entries,
    # and XLA fused the mask's index arithmetic into each of the seven scatters
    # that read s (6 ms each at d/8, jax.profiler), barrier or not.
    return Cover(flat=flat, rel=rel, s=jnp.mean(segment_inside(rel, h, radius), axis=-1), lo=lo)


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
    """Sum per-entry ``values`` (P, M) into a cell field (grid shape); entries
    outside the grid (flat index = grid.size) are dropped."""
    out = jnp.zeros((grid.size,), values.dtype).at[cov.flat.reshape(-1)].add(values.reshape(-1), mode="drop")
    return out.reshape(grid.shape)


def rigid_moments(grid: Grid, cov: Cover, centers, vel, omega):
    """Cell fields S (grid shape), A and B (3-tuples of grid-shaped arrays) of the correction.

    One scatter of 7-value windows into a (7, cells) array, channel first, so
    every field is a contiguous row of it (no copy). Against one scatter per field
    it saves the index decoding of six scatters and six copies of the zero
    array: 139 against 157 ms per d/8 fluid step (medians of 7, side by side).
    (A channel-last (cells, 7) target was ~4x slower than per-field scatters: its
    fields had to be copied out.)
    """
    a_p = vel - jnp.cross(omega, centers)  # v_p - omega_p x x_p, (P, 3)
    s = cov.s[..., None]
    vals = jnp.concatenate([s, s * a_p[:, None, :], s * omega[:, None, :]], axis=-1)  # (P, M, 7)
    dn = jax.lax.ScatterDimensionNumbers(update_window_dims=(1,), inserted_window_dims=(1,),
                                         scatter_dims_to_operand_dims=(1,))
    # entries outside the grid (flat = grid.size) are dropped
    out = jax.lax.scatter_add(jnp.zeros((7, grid.size), vals.dtype), cov.flat.reshape(-1, 1),
                              vals.reshape(-1, 7), dn, mode="drop")
    f = [out[k].reshape(grid.shape) for k in range(7)]
    return f[0], tuple(f[1:4]), tuple(f[4:7])


def _face_avg(q, grid: Grid, axis: int):
    """Mean of the two cells either side of each lower face along ``axis``: on the
    faces 1..n-1 along a wall axis (face 0 is the wall, which the correction keeps
    at zero), on all n faces (wrapping) along a periodic axis."""
    n = q.shape[axis]
    if grid.periodic[axis]:
        qp = jax.lax.optimization_barrier(pad(q, axis, True, EVEN, 1))
        return 0.5 * (view(qp, 0, axis, n, 1) + view(qp, -1, axis, n, 1))
    # slices only: a one-cell shift costs a concatenate, 2-4 ms each at d/8
    return 0.5 * (jax.lax.slice_in_dim(q, 1, n, axis=axis) + jax.lax.slice_in_dim(q, 0, n - 1, axis=axis))


def correction_coefficients(grid: Grid, s_cells, a_cells, b_cells, s_wall=None):
    """Per face component c: (T_c, R_c) with the correction U_c <- (1 - T_c) U_c + R_c.

    T_c and R_c cover the faces 1..n-1 along a wall axis c (see :func:`_face_avg`)
    and all faces along a periodic one.
    s_cells, a_cells, b_cells: from :func:`rigid_moments` (grid shape; 3-tuples of it);
    s_wall: static wall fraction or None. T = min(S_p + S_wall, 1) on the face and
    R = S_p (A + B x x_face)_c, rescaled by 1/(S_p + S_wall) where the solids
    overlap. Computed once per fluid step and reused by every correction pass.
    """
    out = []
    for c in range(3):
        sp = _face_avg(s_cells, grid, c)
        sw = 0.0 if s_wall is None else _face_avg(s_wall, grid, c)
        c1, c2 = (c + 1) % 3, (c + 2) % 3
        # (B x x)_c from 1-D coordinates broadcast over the grid (no grid-sized constant)
        x1, x2 = (_coord(grid, ax, c, s_cells.dtype) for ax in (c1, c2))
        rig = _face_avg(a_cells[c], grid, c) + _face_avg(b_cells[c1], grid, c) * x2 \
            - _face_avg(b_cells[c2], grid, c) * x1
        total = sp + sw
        over = total > 1.0
        scale = jnp.where(over, 1.0 / jnp.where(over, total, 1.0), 1.0)
        out.append((jnp.minimum(total, 1.0), scale * rig))
    return tuple(out)


def with_wall_face(q, grid: Grid, axis: int, fill: float = 0.0):
    """``q`` given on the faces the correction covers along ``axis`` (1..n-1 along a wall axis,
    see :func:`_face_avg`) extended to all n faces: the wall face 0 prepended, holding ``fill``;
    unchanged along a periodic axis."""
    if grid.periodic[axis]:
        return q
    return jnp.concatenate([jnp.full_like(jax.lax.slice_in_dim(q, 0, 1, axis=axis), fill), q], axis=axis)


def _on_inner_faces(u, grid: Grid, fn) -> tuple:
    """``fn(c, u_c)`` on the faces the correction covers, per component: all
    faces along a periodic axis, faces 1..n-1 along a wall axis (wall faces stay zero,
    so a sphere touching a wall does not move the wall face)."""
    out = []
    for c in range(3):
        inner = u[c] if grid.periodic[c] else jax.lax.slice_in_dim(u[c], 1, u[c].shape[c], axis=c)
        out.append(with_wall_face(fn(c, inner), grid, c))
    return tuple(out)


def correct_velocity(u, grid: Grid, coeffs):
    """Impose the rigid-body velocity inside the solids (step 5 of physics.md section 3).

    u: face field (3 arrays); coeffs: from :func:`correction_coefficients`.
    Wall faces stay zero (a sphere touching a wall must not move the wall face).
    """
    return _on_inner_faces(u, grid, lambda c, uc: (1.0 - coeffs[c][0]) * uc + coeffs[c][1])


#: sigma_ref of :func:`correct_velocity_consistent`: the step (in viscous + advective
#: number) at which its blend equals cfdemSolverIB's; calibrated on Zick & Homsy's
#: phi = 0.343 array at d/8 (docs/ib_time_consistency.md). fluid.ib_sigma_ref's default.
SIGMA_REF = 0.035


def correct_velocity_consistent(u, grid: Grid, coeffs, visc_number, dt: float, sigma_ref: float, passes: int = 1,
                                rate: str = "slip"):
    """:func:`correct_velocity` with a blend that is consistent in time.

    cfdemSolverIB's blend U <- (1 - T) U + T v_p is applied once per fluid step
    whatever the step: in a partial cell the slip it leaves at steady state is
    (1 - T) / T times the step's increment of U, so it vanishes as dt_f -> 0 (every
    touched cell becomes rigid, the sphere grows by up to a cell) and grows at large
    dt_f (the sphere shrinks): Zick & Homsy's K (phi = 0.343, d/8) is -38 % at
    nu dt_f / dx^2 = 0.15, +46 % at 0.01 and +217 % at 1e-4 (docs/ib_time_consistency.md). Here the
    blend is a relaxation at a rate fixed in physical time:
    U <- U + T' (v_p - U), T' = 1 - (1 - T)^sigma, with
    sigma = (nu dt_f / dx^2 + |U_c - v_p,c| dt_f / dx) / (sigma_ref * passes),
    the viscous and the face's advective number of the step. At sigma = 1 (a step
    of sigma_ref) it is cfdemSolverIB's blend; over a time t the relaxation is the
    same whatever dt_f, so the steady slip is a property of the geometry. Fully
    covered faces (T = 1) are rigid at every step as before.
    visc_number: nu dt_f / dx^2; dt [s]; sigma_ref: the calibration (fluid.ib_sigma_ref);
    passes: the correction passes of the step (the rate is shared among them);
    rate: "slip" or "body" (:func:`relaxation_exponent`).
    """
    def blend(c, uc):
        full, part, v_rig, x = relaxation_exponent(uc, *coeffs[c], visc_number, dt, grid.dx, sigma_ref, passes, rate)
        teff = jnp.where(full, 1.0, jnp.where(part, -jnp.expm1(-x), 0.0))
        return uc + teff * (v_rig - uc)

    return _on_inner_faces(u, grid, blend)


def relaxation_exponent(uc, t, r, visc_number, dt: float, dx: float, sigma_ref: float, passes: int = 1,
                        rate: str = "slip"):
    """The consistent blend's relaxation of one face component over a step, shared by
    :func:`correct_velocity_consistent` and the implicit correction (fluid/ib_implicit.py).

    uc: the face values (the faces ``t`` covers); t, r: the face's (T_c, R_c) of
    :func:`correction_coefficients`; visc_number: nu dt / dx^2; dt [s]; dx [m].
    Returns (full, part, v_rig, x): the fully and partly covered faces, the rigid
    velocity R / T there, and x = sigma (-ln(1 - T)) >= 0 with
    sigma = (nu dt/dx^2 + |U - v_rig| dt/dx) / (sigma_ref passes), linear in dt
    (x = lam dt, lam fixed in physical time); x is 0 on full faces (handled apart).
    rate: "slip" (the face's slip, default) or "body" (the body's own speed, a
    diagnostic of docs/coupling_factors.md: not Galilean invariant).
    """
    full, part = t >= 1.0, t > 0.0
    v_rig = r / jnp.where(part, t, 1.0)
    adv = jnp.abs(uc - v_rig) if rate == "slip" else jnp.abs(v_rig)
    sigma = (visc_number + adv * (dt / dx)) / (sigma_ref * passes)
    return full, part, v_rig, sigma * -jnp.log1p(-jnp.where(full, 0.0, t))


def _coord(grid: Grid, axis: int, staggered: int, dtype):
    """Coordinate along ``axis`` of a field staggered along ``staggered``, broadcastable."""
    x = grid.faces(axis) if axis == staggered else grid.centers(axis)
    shape = [1, 1, 1]
    shape[axis] = -1
    return jnp.asarray(x, dtype).reshape(shape)


def _stress(get_u, get_p, c: int, dx: float, rho, nu):
    """rho (nu lap U - grad p)_c at cell centres, the one formula of both force paths.

    ``get_u(c, off)`` / ``get_p(off)``: the field at i + off over the cells wanted
    (component c's face i is the lower face of cell i). lap U_c is averaged from
    the cell's two c-faces (zero on wall faces through the ghosts), grad p is the
    central difference (even ghosts at walls)."""
    up = [0, 0, 0]
    up[c] = 1

    def lap(base):
        acc = -6.0 * get_u(c, base)
        for a in range(3):
            for k in (1, -1):
                off = list(base)
                off[a] += k
                acc = acc + get_u(c, off)
        return acc

    gp = (get_p(up) - get_p([-k for k in up])) / (2.0 * dx)
    return rho * (nu * (0.5 * (lap([0, 0, 0]) + lap(up)) / dx**2) - gp)


def stress_density(u, p, grid: Grid, rho, nu, pu=None) -> tuple:
    """rho (nu lap U - grad p) at cell centres [N/m^3], 3 arrays of the grid shape;
    p kinematic [m^2/s^2] (formula: :func:`_stress`). ``pu``:
    :func:`~vigs_jax.fluid.grid.padded_velocity` of ``u`` if already built."""
    pu = padded_velocity(u, grid) if pu is None else pu
    pp = padded(p, grid, (EVEN,) * 3, 1)
    comps = tuple(_stress(lambda k, off: window(pu[k], off), lambda off: window(pp, off, w=1), c, grid.dx, rho, nu)
                  for c in range(3))
    # materialised: otherwise XLA fuses the stencils into the force gather and
    # evaluates them per gathered entry (gather 20 -> 15 ms at d/8, jax.profiler)
    return jax.lax.optimization_barrier(comps)


def hydro_force(grid: Grid, cov: Cover, u, p, rho, nu, pu=None):
    """Force [N] and torque [N m] on each sphere of ``cov``, (P, 3) each: the
    integral of :func:`_stress` over the cells a sphere covers (s > 0).

    u: face field (3 arrays), p: kinematic pressure [m^2/s^2], rho [kg/m^3], nu
    [m^2/s]; ``pu``: :func:`~vigs_jax.fluid.grid.padded_velocity` of ``u`` if built.

    On a grid without periodic axes (every immersed scene) each sphere's fields
    are cut out as one (K+3)^3 block per field and the stencils evaluated on the
    blocks: contiguous copies instead of a gather per cell entry, 7 ms less per
    d/8 fluid step (147 against 154 ms, side by side). A periodic grid (validation
    cases) uses :func:`hydro_force_gather`; tests/test_fluid.py checks the two
    agree to round-off.
    """
    if any(grid.periodic):
        return hydro_force_gather(grid, cov, stress_density(u, p, grid, rho, nu, pu))
    pu = padded_velocity(u, grid) if pu is None else pu
    k = round(cov.s.shape[1] ** (1.0 / 3.0))  # K (M = K^3 cells per sphere)
    size = k + 3  # cells lo-1 .. lo+K+1: the Laplacian of face lo+K reads lo+K+1
    start = cov.lo + (GHOST - 1)  # held >= 0 and within the padded fields by cover()
    cut = jax.vmap(lambda a, s0: jax.lax.dynamic_slice(a, s0, (size,) * 3), in_axes=(None, 0))
    bu = [cut(pu[c], start) for c in range(3)]
    bp = cut(padded(p, grid, (EVEN,) * 3, GHOST), start)

    def sl(b, off):  # the K^3 cells lo + off .. of a block
        return b[:, 1 + off[0]:1 + off[0] + k, 1 + off[1]:1 + off[1] + k, 1 + off[2]:1 + off[2] + k]

    dens = [_stress(lambda c_, off: sl(bu[c_], off), lambda off: sl(bp, off), c, grid.dx, rho, nu)
            for c in range(3)]
    f = jnp.stack([d.reshape(cov.s.shape) for d in dens], axis=-1)
    return _integrate(grid, cov, f)


def hydro_force_gather(grid: Grid, cov: Cover, density):
    """:func:`hydro_force` from the cell fields of :func:`stress_density`, one
    gather per component (any grid; the reference of the block path)."""
    idx = cov.flat.reshape(-1)
    # one gather per component, out-of-grid entries filled with 0 (no padded copy)
    f = jnp.stack([jnp.take(density[k].reshape(-1), idx, mode="fill", fill_value=0.0)
                   for k in range(3)], axis=-1).reshape(cov.flat.shape + (3,))
    return _integrate(grid, cov, f)


def _integrate(grid: Grid, cov: Cover, f):
    """Sum of the (P, M, 3) per-cell densities over the covered in-grid cells
    (s > 0), times the cell volume, and of (x_cell - x_p) x (the same)."""
    on = ((cov.s > 0) & (cov.flat < grid.size))[..., None]
    f = jnp.where(on, f, 0.0) * grid.cell_volume
    return jnp.sum(f, axis=1), jnp.sum(jnp.cross(cov.rel, f), axis=1)
