"""Voronoi-weighted Gaussian interpolation (VWGI, paper Eq. 14-16) and its baselines.

Discrete sphere values y_j (velocity, E_K, C, ...) become a field on a cubic mesh
of spacing 0.8 d inside the cylinder:

    W_ij(h) = Vo_j / V(h) exp(-r_ij^2 / (2 h^2)) for r_ij <= h,   V(h) = 4/3 pi h^3,
    W_t,i(h) = sum_j W_ij(h),
    h_i = the candidate (d, 1.5 d, ..., 6 d) whose W_t,i is closest to 1,
    f(X_i) = sum_j y_j W_ij(h_i).

The work is done on a list of (mesh point, sphere) pairs within the largest h,
as segment sums over the pairs, so one snapshot is one jitted call and a batch
of snapshots one vmap. On the cubic mesh each sphere enumerates its mesh points
as fixed lattice offsets (:class:`MeshLattice`, no overflow possible); for
arbitrary points :func:`pair_list` builds a fixed-capacity list from the dense
distances (overflow flagged). Both give the same pairs (tested).

Note on W_t. Where Voronoi cells tile the space around a point, sum_j Vo_j g(r_j)
approximates the integral of g over the ball, so W_t -> 3 int_0^1 s^2 exp(-s^2/2) ds
= 0.7546 for every h large against the cell size (:data:`BULK_WT`); W_t near 1
then comes from fluctuations at small h or from the large cells of the bed's
surface. f is therefore not a normalised average: a constant field is reproduced
exactly only where W_t = 1 (tested), and :func:`interpolate` also returns W_t so
that users can divide by it (``normalise=True``).
"""
from __future__ import annotations

import math
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

# 3 * int_0^1 s^2 exp(-s^2/2) ds: W_t of a space-filling tiling at large h.
BULK_WT = 3.0 * (math.sqrt(math.pi / 2.0) * math.erf(1.0 / math.sqrt(2.0)) - math.exp(-0.5))


def h_candidates(diameter: float, lo: float = 1.0, hi: float = 6.0, step: float = 0.5) -> np.ndarray:
    """Candidate support radii [m]: d to 6 d in steps of 0.5 d (paper Sec. II B)."""
    n = int(round((hi - lo) / step)) + 1
    return diameter * (lo + step * np.arange(n))


def cylinder_mesh(radius: float, y0: float, y1: float, spacing: float) -> np.ndarray:
    """Cubic mesh points [m] (M, 3) of spacing ``spacing`` inside r <= radius, y0 <= y <= y1.

    The mesh has points on the axis and on the planes X = 0 and Z = 0:
    x, z = k spacing, |k| <= R / spacing.
    """
    kmax = int(math.floor(radius / spacing + 1e-9))
    c = np.arange(-kmax, kmax + 1) * spacing
    ys = y0 + (np.arange(int(math.floor((y1 - y0) / spacing))) + 0.5) * spacing
    x, y, z = np.meshgrid(c, ys, c, indexing="ij")
    pts = np.stack([x.ravel(), y.ravel(), z.ravel()], -1)
    return pts[np.hypot(pts[:, 0], pts[:, 2]) <= radius]


class Pairs(NamedTuple):
    """(mesh point, sphere) pairs within the cutoff, padded to a fixed capacity.

    point, particle: (C,) int32 indices (M and N on padding entries).
    r2: (C,) squared distance [m^2] (inf on padding).
    count: () number of real pairs; overflow: () bool, count > C.
    """

    point: jnp.ndarray
    particle: jnp.ndarray
    r2: jnp.ndarray
    count: jnp.ndarray
    overflow: jnp.ndarray


def pair_list(mesh, x, cutoff: float, capacity: int) -> Pairs:
    """All (i, j) with |X_i - x_j| <= cutoff, mesh (M, 3), spheres x (N, 3) [m].

    One dense distance pass and a fixed-size compaction (jnp.nonzero with size),
    so the shapes are static; ``overflow`` is set when more pairs exist than
    ``capacity`` (the caller re-allocates, as the DEM's neighbour lists do).
    """
    m, n = mesh.shape[0], x.shape[0]
    d2 = jnp.sum((mesh[:, None, :] - x[None, :, :]) ** 2, axis=-1)
    within = d2 <= cutoff * cutoff
    count = jnp.sum(within)
    flat = jnp.nonzero(within.reshape(-1), size=capacity, fill_value=m * n)[0]
    valid = flat < m * n
    point = jnp.where(valid, flat // n, m).astype(jnp.int32)
    particle = jnp.where(valid, flat % n, n).astype(jnp.int32)
    r2 = jnp.where(valid, d2.reshape(-1)[jnp.minimum(flat, m * n - 1)], jnp.inf)
    return Pairs(point, particle, r2, count, count > capacity)


def weights(pairs: Pairs, vol, hs):
    """W_ij(h) of each pair for each candidate h: (C, H); vol: (N,) Voronoi volumes [m^3]."""
    hs = jnp.asarray(hs, vol.dtype)
    v = jnp.concatenate([vol, jnp.zeros((1,), vol.dtype)])[pairs.particle]  # padding -> 0
    r2 = jnp.where(jnp.isfinite(pairs.r2), pairs.r2, 0.0)[:, None]
    support = (4.0 / 3.0) * math.pi * hs**3
    w = v[:, None] / support * jnp.exp(-r2 / (2.0 * hs * hs))
    return jnp.where(r2 <= hs * hs, w, 0.0)


class Interpolation(NamedTuple):
    """Result of :func:`interpolate` for one snapshot.

    values: (M, k) interpolated fields; wt: (M,) cumulative weight W_t at the chosen h;
    h: (M,) chosen support radius [m]; overflow: () bool (pair list too small).
    """

    values: jnp.ndarray
    wt: jnp.ndarray
    h: jnp.ndarray
    overflow: jnp.ndarray


def _interpolate_pairs(pairs: Pairs, m: int, vol, values, hs, normalise: bool) -> Interpolation:
    """The VWGI sums over a pair list (padding entries point at index m)."""
    w = weights(pairs, vol, hs)  # (C, H)
    wt_all = jax.ops.segment_sum(w, pairs.point, num_segments=m + 1)[:m]  # (M, H)
    best = jnp.argmin(jnp.abs(1.0 - wt_all), axis=1)  # (M,)
    best_pad = jnp.concatenate([best, jnp.zeros((1,), best.dtype)])
    w_sel = jnp.take_along_axis(w, best_pad[pairs.point][:, None], axis=1)[:, 0]  # (C,)
    y = jnp.concatenate([values, jnp.zeros((1,) + values.shape[1:], values.dtype)])[pairs.particle]
    f = jax.ops.segment_sum(w_sel[:, None] * y, pairs.point, num_segments=m + 1)[:m]
    wt = jnp.take_along_axis(wt_all, best[:, None], axis=1)[:, 0]
    if normalise:
        f = f / jnp.maximum(wt, 1e-30)[:, None]
    return Interpolation(f, wt, jnp.asarray(hs, vol.dtype)[best], pairs.overflow)


def interpolate(mesh, x, vol, values, hs, capacity: int, normalise: bool = False) -> Interpolation:
    """VWGI of per-sphere ``values`` (N, k) at arbitrary ``mesh`` points (M, 3).

    x: (N, 3) sphere centres [m]; vol: (N,) their Voronoi volumes [m^3];
    hs: (H,) candidate support radii [m] (static numpy); capacity: pair-list size.
    ``normalise``: divide by W_t (a partition of unity; off = the paper's Eq. 14).
    Pure; jit with the static arguments bound, vmap over snapshots. On the
    regular cubic mesh :func:`interpolate_on_lattice` gives the same result faster.
    """
    pairs = pair_list(mesh, x, float(np.max(hs)), capacity)
    return _interpolate_pairs(pairs, mesh.shape[0], vol, values, hs, normalise)


class MeshLattice:
    """A cubic mesh (from :func:`cylinder_mesh`) with its lattice structure (host, static).

    Lets every sphere enumerate the mesh points within the cutoff as fixed
    offsets from its nearest lattice node, so the pair list needs neither the
    dense point-sphere distances nor a compaction, and cannot overflow.
    """

    def __init__(self, points, spacing: float, cutoff: float):
        pts = np.asarray(points, np.float64)
        self.points, self.spacing, self.cutoff = pts, float(spacing), float(cutoff)
        self.origin = pts.min(axis=0)
        ijk = np.round((pts - self.origin) / spacing).astype(int)
        if np.max(np.abs(ijk * spacing + self.origin - pts)) > 1e-6 * spacing:
            raise ValueError("MeshLattice: the mesh points are not on a cubic lattice of the given spacing")
        reach = cutoff / spacing + math.sqrt(3.0) / 2.0  # node-to-sphere distance is at most s sqrt(3)/2
        self.pad = int(math.ceil(reach))
        k = np.arange(-self.pad, self.pad + 1)
        offs = np.stack(np.meshgrid(k, k, k, indexing="ij"), -1).reshape(-1, 3)
        self.offsets = offs[np.linalg.norm(offs, axis=1) <= reach]
        shape = ijk.max(axis=0) + 1 + 2 * self.pad
        lookup = np.full(shape, -1, np.int64)
        lookup[tuple((ijk + self.pad).T)] = np.arange(len(pts))
        self.shape, self.lookup = tuple(int(n) for n in shape), lookup.reshape(-1)

    def pairs(self, x) -> Pairs:
        """All (mesh point, sphere) pairs within the cutoff: (N K,) entries, K offsets."""
        dt = x.dtype
        m, n = len(self.points), x.shape[0]
        base = jnp.round((x - jnp.asarray(self.origin, dt)) / self.spacing).astype(jnp.int32) + self.pad
        node = jnp.clip(base[:, None, :] + jnp.asarray(self.offsets, jnp.int32)[None], 0,
                        jnp.asarray(self.shape, jnp.int32) - 1)
        flat = (node[..., 0] * self.shape[1] + node[..., 1]) * self.shape[2] + node[..., 2]
        pt = jnp.asarray(self.lookup, jnp.int32)[flat]  # (N, K), -1 where no mesh point
        r2 = jnp.sum((jnp.asarray(self.points, dt)[jnp.maximum(pt, 0)] - x[:, None, :]) ** 2, axis=-1)
        ok = (pt >= 0) & (r2 <= self.cutoff**2)
        particle = jnp.broadcast_to(jnp.arange(n, dtype=jnp.int32)[:, None], pt.shape)
        return Pairs(jnp.where(ok, pt, m).reshape(-1), jnp.where(ok, particle, n).reshape(-1),
                     jnp.where(ok, r2, jnp.inf).reshape(-1), jnp.sum(ok), jnp.array(False))


def interpolate_on_lattice(lattice: MeshLattice, x, vol, values, hs, normalise: bool = False) -> Interpolation:
    """:func:`interpolate` on a :class:`MeshLattice` (its cutoff >= max(hs)); no capacity."""
    if lattice.cutoff < float(np.max(hs)) * (1 - 1e-12):
        raise ValueError(f"MeshLattice cutoff = {lattice.cutoff:g} m is below the largest h = {np.max(hs):g} m")
    return _interpolate_pairs(lattice.pairs(x), len(lattice.points), vol, values, hs, normalise)


def interpolate_bruteforce(mesh, x, vol, values, hs, normalise: bool = False):
    """O(M N H) numpy reference of :func:`interpolate`: (values (M, k), W_t (M,), h (M,))."""
    mesh, x, vol, values = (np.asarray(a, np.float64) for a in (mesh, x, vol, values))
    r2 = np.sum((mesh[:, None] - x[None]) ** 2, -1)  # (M, N)
    hs = np.asarray(hs, np.float64)
    w = vol[None, :, None] / ((4 / 3) * np.pi * hs**3) * np.exp(-r2[..., None] / (2 * hs**2))
    w = np.where(r2[..., None] <= hs**2, w, 0.0)  # (M, N, H)
    wt_all = w.sum(1)
    best = np.argmin(np.abs(1 - wt_all), 1)
    wb = w[np.arange(len(mesh)), :, best]  # (M, N)
    f = wb @ values
    wt = wt_all[np.arange(len(mesh)), best]
    if normalise:
        f = f / wt[:, None]
    return f, wt, hs[best]


def gaussian_interpolate(mesh, x, values, h: float):
    """Plain (normalised) Gaussian interpolation, the paper's baseline: sum y g / sum g,
    g = exp(-r^2/2h^2) for r <= h; NaN where no sphere is within h. (M, k)."""
    r2 = jnp.sum((mesh[:, None] - x[None]) ** 2, -1)
    g = jnp.where(r2 <= h * h, jnp.exp(-r2 / (2 * h * h)), 0.0)
    s = jnp.sum(g, 1, keepdims=True)
    return jnp.where(s > 0, (g @ values) / jnp.where(s > 0, s, 1.0), jnp.nan)


def cell_average(mesh, x, values, spacing: float):
    """Plain cell averaging: the mean of the spheres whose centre lies in the mesh
    point's cube of side ``spacing``; NaN in empty cubes. (M, k)."""
    inside = jnp.all(jnp.abs(mesh[:, None] - x[None]) <= 0.5 * spacing, axis=-1).astype(values.dtype)
    cnt = jnp.sum(inside, 1, keepdims=True)
    return jnp.where(cnt > 0, (inside @ values) / jnp.where(cnt > 0, cnt, 1.0), jnp.nan)


def bed_mask(c_mean, c_crit: float):
    """Mesh points inside the bed: time-averaged volume fraction >= ``c_crit`` (Sec. II B)."""
    return c_mean >= c_crit


__all__ = ["BULK_WT", "Interpolation", "MeshLattice", "Pairs", "bed_mask", "cell_average", "cylinder_mesh",
           "gaussian_interpolate", "h_candidates", "interpolate", "interpolate_bruteforce", "interpolate_on_lattice",
           "pair_list",
           "weights"]
