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
    offsets from its nearest lattice node (sorted by length, so the slots within
    a smaller h are a prefix), so the pairs need neither the dense point-sphere
    distances nor a compaction, and cannot overflow.
    """

    def __init__(self, points, spacing: float, cutoff: float):
        pts = np.asarray(points, np.float64)
        self.points, self.spacing, self.cutoff = pts, float(spacing), float(cutoff)
        self.origin = pts.min(axis=0)
        ijk = np.round((pts - self.origin) / spacing).astype(int)
        if np.max(np.abs(ijk * spacing + self.origin - pts)) > 1e-6 * spacing:
            raise ValueError("MeshLattice: the mesh points are not on a cubic lattice of the given spacing")
        reach = cutoff / spacing + math.sqrt(3.0) / 2.0  # node-to-sphere distance is at most s sqrt(3)/2
        # one node of margin: nearest nodes up to one spacing outside the mesh's box stay exact
        self.pad = int(math.ceil(reach)) + 1
        self.top = ijk.max(axis=0) + 1
        k = np.arange(-self.pad, self.pad + 1)
        offs = np.stack(np.meshgrid(k, k, k, indexing="ij"), -1).reshape(-1, 3)
        norm = np.linalg.norm(offs, axis=1)
        order = np.argsort(norm, kind="stable")
        keep = norm[order] <= reach
        self.offsets, self.offset_norm = offs[order][keep], norm[order][keep]
        shape = ijk.max(axis=0) + 1 + 2 * self.pad
        lookup = np.full(shape, -1, np.int64)
        lookup[tuple((ijk + self.pad).T)] = np.arange(len(pts))
        self.shape, self.lookup = tuple(int(n) for n in shape), lookup.reshape(-1)

    def prefix(self, h: float) -> int:
        """Number of leading offsets that can reach a mesh point within ``h`` [m] of a sphere."""
        return int(np.searchsorted(self.offset_norm, h / self.spacing + math.sqrt(3.0) / 2.0 + 1e-9, side="right"))

    def slots(self, x):
        """(point (N, K) int32, r2 (N, K)) for spheres x (N, 3) [m] and the K offsets: the mesh
        point of each slot (M where none or beyond the cutoff) and its squared distance [m^2]."""
        dt = x.dtype
        m = len(self.points)
        base = jnp.round((x - jnp.asarray(self.origin, dt)) / self.spacing).astype(jnp.int32)
        # inside the margin no slot leaves the lookup box (and none wraps into another row)
        base = jnp.clip(base, -1, jnp.asarray(self.top, jnp.int32))
        # node - sphere, so r2 needs no gather of mesh coordinates
        delta = jnp.asarray(self.origin, dt) + base.astype(dt) * self.spacing - x
        sh = self.shape
        o = self.offsets
        oflat = jnp.asarray((o[:, 0] * sh[1] + o[:, 1]) * sh[2] + o[:, 2], jnp.int32)
        b = base + self.pad
        flat = ((b[:, 0] * sh[1] + b[:, 1]) * sh[2] + b[:, 2])[:, None] + oflat[None]
        pt = jnp.asarray(self.lookup, jnp.int32)[flat]  # -1 where no mesh point
        r2 = jnp.sum((delta[:, None, :] + jnp.asarray(o * self.spacing, dt)[None]) ** 2, axis=-1)
        return jnp.where((pt >= 0) & (r2 <= self.cutoff**2), pt, m), r2

    def pairs(self, x) -> Pairs:
        """All (mesh point, sphere) pairs within the cutoff: (N K,) entries, K offsets."""
        m, n = len(self.points), x.shape[0]
        pt, r2 = self.slots(x)
        ok = pt < m
        particle = jnp.broadcast_to(jnp.arange(n, dtype=jnp.int32)[:, None], pt.shape)
        return Pairs(pt.reshape(-1), jnp.where(ok, particle, n).reshape(-1),
                     jnp.where(ok, r2, jnp.inf).reshape(-1), jnp.sum(ok), jnp.array(False))


# above this many point-sphere distances the final sum goes through the slots, not a dense matrix
DENSE_LIMIT = 1 << 25


def _wt_by_shells(lattice: MeshLattice, pt, r2, vol, hs):
    """W_t(h) (M, H) for every candidate h from the slots, shell by shell: the slots of
    offsets between the reach of h_{g-1} and h_g only contribute to h_g, ..., h_max, so
    each shell evaluates only those (2.9x fewer exponentials than every h on every slot)."""
    m = len(lattice.points)
    dt = r2.dtype
    hj = jnp.asarray(hs, dt)
    support = (4.0 / 3.0) * math.pi * hj**3
    wt = jnp.zeros((m + 1, len(hs)), dt)
    lo = 0
    for g in range(len(hs)):
        hi = lattice.prefix(float(hs[g])) if g < len(hs) - 1 else pt.shape[1]
        if hi <= lo:
            continue
        hk, r2g = hj[g:], r2[:, lo:hi, None]
        w = jnp.where(r2g <= hk * hk, vol[:, None, None] / support[g:] * jnp.exp(-r2g / (2.0 * hk * hk)), 0.0)
        # vol may be wider than the positions (a float64 radius of a float32 run): the sum
        # is in the positions' precision, as the scatter cast it (an error in later jax)
        wt = wt.at[pt[:, lo:hi].reshape(-1), g:].add(w.reshape(-1, len(hs) - g).astype(dt))
        lo = hi
    return wt[:m]


def interpolate_on_lattice(lattice: MeshLattice, x, vol, values, hs, normalise: bool = False) -> Interpolation:
    """:func:`interpolate` on a :class:`MeshLattice` (its cutoff >= max(hs)); no capacity.

    W_t for the candidates is summed over the lattice slots (:func:`_wt_by_shells`); the
    field at the chosen h is one dense (M, N) weight matrix times the values when
    M N <= :data:`DENSE_LIMIT` (a matrix product instead of a scatter-add: 5 ms against
    38 ms on the paper bed, measured), else a scatter-add over the slots. Pure, one
    program; :func:`interpolate_on_slots` is the same after ``lattice.slots(x)``.
    """
    # the barrier keeps XLA from fusing the slot gathers into the shells' scatters (45
    # against 50 ms, measured); two programs (interpolate_on_slots) do better still
    return interpolate_on_slots(lattice, *jax.lax.optimization_barrier(lattice.slots(x)), x, vol, values, hs,
                                normalise)


def _check_lattice(lattice: MeshLattice, hs):
    if lattice.cutoff < float(np.max(hs)) * (1 - 1e-12):
        raise ValueError(f"MeshLattice cutoff = {lattice.cutoff:g} m is below the largest h = {np.max(hs):g} m")
    if np.any(np.diff(np.asarray(hs, np.float64)) <= 0):
        raise ValueError("interpolate_on_lattice: the candidate h must increase")


def interpolate_on_slots(lattice: MeshLattice, pt, r2, x, vol, values, hs, normalise: bool = False) -> Interpolation:
    """:func:`interpolate_on_lattice` from the slots ``pt, r2 = lattice.slots(x)``.

    Jitted as a program of its own (slots computed by another), it is 2x faster on
    XLA's CPU backend than the two in one program (measured on the paper bed: 1 + 23
    against 45 ms with an optimization barrier between them), so ``vigs analyze``
    calls it this way.
    """
    _check_lattice(lattice, hs)
    hs = np.asarray(hs, np.float64)
    m, n = len(lattice.points), x.shape[0]
    dt = x.dtype
    wt_all = jax.lax.optimization_barrier(_wt_by_shells(lattice, pt, r2, vol, hs))
    best = jnp.argmin(jnp.abs(1.0 - wt_all), axis=1)
    hj = jnp.asarray(hs, dt)
    h = hj[best]
    inv2h2, inv_support = 1.0 / (2.0 * h * h), 1.0 / ((4.0 / 3.0) * math.pi * h**3)
    yv = values * vol[:, None]
    if m * n <= DENSE_LIMIT:
        mesh = jnp.asarray(lattice.points, dt)
        d2 = jnp.sum((mesh[:, None, :] - x[None, :, :]) ** 2, axis=-1)  # (M, N)
        w = jnp.where(d2 <= (h * h)[:, None], jnp.exp(-d2 * inv2h2[:, None]), 0.0) * inv_support[:, None]
        f = w @ yv
    else:
        table = jnp.concatenate([jnp.stack([inv2h2, inv_support, h * h], 1), jnp.zeros((1, 3), dt)])[pt]
        w = jnp.where(r2 <= table[..., 2], table[..., 1] * jnp.exp(-r2 * table[..., 0]), 0.0)  # (N, K)
        f = jax.ops.segment_sum((w[..., None] * yv[:, None, :]).reshape(-1, yv.shape[1]), pt.reshape(-1),
                                num_segments=m + 1)[:m]
    wt = jnp.take_along_axis(wt_all, best[:, None], axis=1)[:, 0]
    if normalise:
        f = f / jnp.maximum(wt, 1e-30)[:, None]
    return Interpolation(f, wt, h, jnp.array(False))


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
