"""Voronoi volumes of the spheres, bounded by the container (paper Eq. 19, Sec. II B).

The volume of the set of points of the container (r <= R about the Y axis,
y0 <= y <= y1) closer to sphere i than to any other generator. The analyses'
default estimator is the ray-cast one (:mod:`vigs_jax.analysis.voronoi_rays`,
within 1 % per cell at a third of the d/6 lattice's cost); this module holds the
lattice estimator and the exact reference:

* :func:`voronoi_volumes` -- jittable, static shapes. The container is sampled by
  a cubic lattice of spacing ``s``; every lattice point gets its nearest
  generator by the jump-flooding algorithm (Rong & Tan 2006: passes with steps
  n/2, n/4, ..., 1 over the 26 neighbours, then 2 and 1 again, "JFA+2"), and the volume
  of a generator is the segment sum of the lattice cells it owns, each weighted
  by the fraction of the cell inside the cylinder. The flooding runs on a
  coarse lattice (spacing <= d/2; seeds sharing a coarse cell are moved to a
  free neighbour, :func:`_place_seeds`); each fine point then picks the nearest
  of the owners of the 27 coarse points around it (:func:`_two_nearest`). The lattice is built once per
  scene (:func:`make_lattice`); the error against the exact cells versus ``s``
  is in docs/analysis.md (validation/analysis_accuracy.py).
* :func:`exact_voronoi_volumes` -- the reference (host, numpy): voro++ (pyvoro)
  cells in the container's bounding box, and the cells that reach beyond the
  side wall intersected with the cylinder, replaced by the regular polygon of
  equal area with 2048 sides (volume error ~1e-6 relative), by
  half-space intersection (scipy/Qhull).

Generators are the free spheres and, when the scene has a vibrating layer, the
layer spheres at the snapshot's displacement, so the free spheres' cells end at
the layer (as the container ends the top ones at the lid).
"""
from __future__ import annotations

import dataclasses
import math

import jax
import jax.numpy as jnp
import numpy as np

_FAR = 1e6  # coordinate of "no seed yet" [m]: far outside any container


@dataclasses.dataclass(frozen=True, eq=False)
class Lattice:
    """Sampling lattice of the container (static; built on the host).

    shape: (nx, ny, nz) points at cell centres origin + (i + 1/2) s, multiples of refine.
    spacing: s [m]; origin: (3,) lower corner [m].
    weight: (nx, ny, nz) fraction of each lattice cell inside the container (numpy).
    refine: the jump flooding runs on the lattice coarsened ``refine`` times.
    """

    shape: tuple
    spacing: float
    origin: tuple
    weight: np.ndarray
    refine: int = 1

    @property
    def cell_volume(self) -> float:
        return self.spacing**3

    def points(self, dtype=np.float64) -> np.ndarray:
        """Lattice point coordinates [m], shape + (3,)."""
        ax = [self.origin[a] + (np.arange(n) + 0.5) * self.spacing for a, n in enumerate(self.shape)]
        return np.stack(np.meshgrid(*ax, indexing="ij"), -1).astype(dtype)


def make_lattice(radius: float, y0: float, y1: float, spacing: float, diameter: float,
                 subsamples: int = 8) -> Lattice:
    """The lattice of the cylinder r <= ``radius`` about Y, ``y0 <= y <= y1`` [m].

    ``spacing`` must be at most d/2, and the jump flooding runs on the coarsest
    multiple of it that is still at most d/2, so that two generators never share
    a coarse cell (their seeds would collide). The lattice may overhang the
    container (shape rounded up to that multiple); cells are weighted by their
    part inside it.
    """
    if not 0 < spacing <= 0.5 * diameter * (1 + 1e-9):
        raise ValueError(f"Voronoi lattice spacing = {spacing:g} m is out of range: must be in (0, d/2 = "
                         f"{0.5 * diameter:g}] m")
    refine = max(int(math.floor(0.5 * diameter / spacing + 1e-9)), 1)
    up = lambda n: -(-n // refine) * refine  # noqa: E731
    n_xz = up(int(math.ceil(2 * radius / spacing - 1e-9)))
    n_y = up(int(math.ceil((y1 - y0) / spacing - 1e-9)))
    lo = -0.5 * n_xz * spacing  # centred on the axis
    origin = (lo, y0, lo)
    c = lo + (np.arange(n_xz) + 0.5) * spacing
    t = ((np.arange(subsamples) + 0.5) / subsamples - 0.5) * spacing
    px = c[:, None, None, None] + t[None, :, None, None]
    pz = c[None, None, :, None] + t[None, None, None, :]
    frac_xz = np.mean(np.hypot(px, pz) <= radius, axis=(1, 3))  # (nx, nz)
    top = np.clip((y1 - (y0 + np.arange(n_y) * spacing)) / spacing, 0.0, 1.0)  # (ny,)
    weight = frac_xz[:, None, :] * top[None, :, None]
    return Lattice(shape=(n_xz, n_y, n_xz), spacing=float(spacing), origin=origin, weight=weight, refine=refine)


_OFFSETS = np.array([(i, j, k) for i in (-1, 0, 1) for j in (-1, 0, 1) for k in (-1, 0, 1)], np.int32)


def jfa_steps(shape) -> list[int]:
    """Step sizes of the JFA+2 passes for a lattice of ``shape``: n/2, ..., 1, 2, 1."""
    n = max(shape)
    k = 1 << max(int(math.ceil(math.log2(n))) - 1, 0)
    steps = []
    while k >= 1:
        steps.append(k)
        k //= 2
    return steps + [2, 1] if n > 2 else steps


def _indices(shape):
    """(P, 3) int32 index of every lattice point, C order."""
    return jnp.stack(jnp.meshgrid(*(jnp.arange(n, dtype=jnp.int32) for n in shape), indexing="ij"),
                     -1).reshape(-1, 3)


def _flat(q, shape):
    """C-order flat index of lattice indices q (..., 3)."""
    return (q[..., 0] * shape[1] + q[..., 1]) * shape[2] + q[..., 2]


def _candidate(owner_flat, shape, ijk, pts, table, off):
    """The seed owning lattice point ijk + off (-1 if none or off the lattice) and its
    squared distance to pts (P, 3); ``table``: seed positions with a far row last."""
    nb = ijk + off
    ok = jnp.all((nb >= 0) & (nb < jnp.asarray(shape, jnp.int32)), axis=1)
    cid = jnp.where(ok, owner_flat[jnp.where(ok, _flat(nb, shape), 0)], -1)
    return cid, jnp.sum((table[jnp.where(cid < 0, table.shape[0] - 1, cid)] - pts) ** 2, axis=1)


def _seed_table(points):
    return jnp.concatenate([points, jnp.full((1, 3), _FAR, points.dtype)])


def _best_of(owner_flat, shape, ijk, pts, points, offsets):
    """For each lattice point (ijk (P, 3), coordinates pts (P, 3)) the nearest of the
    seeds owning the points ijk + o, o in ``offsets`` (K, 3) traced int32 (-1 = none).

    A scan over the offsets keeps the memory at one candidate array; every
    candidate is one gather from the owner array and one from the seed table.
    """
    table = _seed_table(points)

    def body(carry, off):
        best_id, best_d2 = carry
        cid, d2 = _candidate(owner_flat, shape, ijk, pts, table, off)
        better = d2 < best_d2
        return (jnp.where(better, cid, best_id), jnp.where(better, d2, best_d2)), None

    init = (jnp.full(ijk.shape[:1], -1, jnp.int32), jnp.full(ijk.shape[:1], jnp.inf, points.dtype))
    return jax.lax.scan(body, init, offsets)[0][0]


def _place_seeds(shape, idx, g):
    """Owner array (prod(shape),) with every seed in its own cell ``idx`` (G, 3) or,
    where two seeds share a cell, the loser in the first free neighbouring cell.

    The layer's rim spheres overlap the hexagonal ones (0.43 d apart in the paper's
    layer), so at a coarse spacing of d/2 some share a cell; a seed missing from
    the lattice would hand its whole cell to its neighbours (measured: +3.8 % on
    a free sphere touching the layer). JFA uses the seeds' true coordinates, so a
    seed one cell off its own is still found.
    """
    size = int(np.prod(shape))
    dims = jnp.asarray(shape, jnp.int32)
    ids = jnp.arange(g, dtype=jnp.int32)
    owner = jnp.full((size + 1,), -1, jnp.int32).at[_flat(idx, shape)].set(ids)  # slot ``size``: discard
    placed = owner[_flat(idx, shape)] == ids

    def body(carry, off):
        owner, placed = carry
        q = idx + off
        ok = jnp.all((q >= 0) & (q < dims), axis=1)
        fq = jnp.where(ok, _flat(q, shape), size)
        want = ok & ~placed & (owner[fq] < 0)
        owner = owner.at[jnp.where(want, fq, size)].set(ids)
        return (owner, placed | (want & (owner[fq] == ids))), None

    owner, placed = jax.lax.scan(body, (owner, placed), jnp.asarray(_OFFSETS))[0]
    return owner[:size]


def jump_flood(shape, origin, spacing: float, points):
    """Nearest of ``points`` (G, 3) for each point of a lattice, by jump flooding
    (:func:`jfa_steps`); ids (prod(shape),) int32, C order. Seeds sharing a lattice
    cell are spread to free neighbours first (:func:`_place_seeds`)."""
    ijk = _indices(shape)
    pts = jnp.asarray(origin, points.dtype) + (ijk.astype(points.dtype) + 0.5) * spacing
    idx = jnp.floor((points - jnp.asarray(origin, points.dtype)) / spacing).astype(jnp.int32)
    idx = jnp.clip(idx, 0, jnp.asarray(shape, jnp.int32) - 1)
    owner = _place_seeds(shape, idx, points.shape[0])
    offs = jnp.asarray(_OFFSETS)
    steps = jnp.asarray(jfa_steps(shape), jnp.int32)
    owner = jax.lax.fori_loop(0, steps.shape[0],
                              lambda k, o: _best_of(o, shape, ijk, pts, points, offs * steps[k]), owner)
    return owner


def _best_two(owner_flat, shape, ijk, pts, points, offsets):
    """As :func:`_best_of`, but the two nearest distinct seeds: (id1, d1^2, id2, d2^2)."""
    table = _seed_table(points)

    def body(carry, off):
        i1, d1, i2, d2 = carry
        cid, d = _candidate(owner_flat, shape, ijk, pts, table, off)
        new = (cid != i1) & (cid != i2) & (cid >= 0)
        first = new & (d < d1)
        second = new & ~first & (d < d2)
        i2n = jnp.where(first, i1, jnp.where(second, cid, i2))
        d2n = jnp.where(first, d1, jnp.where(second, d, d2))
        return (jnp.where(first, cid, i1), jnp.where(first, d, d1), i2n, d2n), None

    n = ijk.shape[0]
    init = (jnp.full((n,), -1, jnp.int32), jnp.full((n,), jnp.inf, points.dtype),
            jnp.full((n,), -1, jnp.int32), jnp.full((n,), jnp.inf, points.dtype))
    return jax.lax.scan(body, init, offsets)[0]


def _two_nearest(lat: Lattice, points):
    r = lat.refine
    cshape = tuple(n // r for n in lat.shape)
    coarse = jump_flood(cshape, lat.origin, lat.spacing * r, points)
    ijk = _indices(lat.shape)
    pts = jnp.asarray(lat.origin, points.dtype) + (ijk.astype(points.dtype) + 0.5) * lat.spacing
    offs = jnp.asarray(_OFFSETS)
    if r == 1:  # a last step-1 pass that also finds the second-nearest seed
        return _best_two(coarse, cshape, ijk, pts, points, offs)
    # the two nearest of the owners of the 27 coarse points around each fine
    # point's coarse point (measured against brute force on paper-bed snapshots:
    # 1 lattice point in 3e5 differs; an extra step-1 pass on the fine lattice
    # changed the largest per-cell error from 1.4 % to 1.3 % at twice the cost;
    # only the 8 coarse points bracketing the fine point: 0.4 % of the points
    # wrong and single cells off by 7 % at d/6)
    return _best_two(coarse, cshape, ijk // r, pts, points, offs)


def nearest_generator(lat: Lattice, points):
    """Index of the nearest of ``points`` (G, 3) [m] for every lattice point, shape int32.

    Jump flooding on a coarse lattice of spacing ``lat.refine * s`` (at most d/2),
    then each fine point takes the nearest among the owners of the 27 coarse
    points around its own coarse point. Tested against brute force
    (tests/test_voronoi.py).
    """
    return _two_nearest(lat, points)[0].reshape(lat.shape)


def voronoi_volumes(lat: Lattice, points, split: bool = True):
    """Container-bounded Voronoi volume of each of ``points`` (G, 3) [m] -> (G,) [m^3].

    ``split``: a lattice cell cut by the bisector plane of its two nearest seeds a
    and b is shared between them, a's part 1/2 + t/s (clipped to [0, 1]) with t
    the distance of the cell centre from the plane, which is the exact share for
    a plane parallel to a cell face (without it each cell goes whole to a; the
    per-cell error is then first order in s, docs/analysis.md).
    Pure and jittable for a fixed lattice (``jax.jit(partial(voronoi_volumes, lat))``)
    and vmappable over snapshots.
    """
    i1, d1, i2, d2 = _two_nearest(lat, points)
    w = jnp.asarray(lat.weight, points.dtype).reshape(-1) * lat.cell_volume
    g = points.shape[0]
    if not split:
        return jax.ops.segment_sum(w, i1, num_segments=g)
    sep = jnp.linalg.norm(points[i1] - points[jnp.maximum(i2, 0)], axis=1)
    t = (d2 - d1) / (2.0 * jnp.maximum(sep, 1e-30))
    share = jnp.where(i2 >= 0, jnp.clip(0.5 + t / lat.spacing, 0.0, 1.0), 1.0)
    return (jax.ops.segment_sum(w * share, i1, num_segments=g)
            + jax.ops.segment_sum(w * (1.0 - share), jnp.maximum(i2, 0), num_segments=g))


def volume_fraction(volumes, radius: float):
    """C = V_p / Vo (Eq. 19) for spheres of ``radius`` [m]."""
    return (4.0 / 3.0) * math.pi * radius**3 / volumes


def exact_voronoi_volumes(points, radius: float, y0: float, y1: float, polygon_sides: int = 2048) -> np.ndarray:
    """Reference volumes [m^3] (G,) by voro++ and exact clipping to the cylinder (host)."""
    import pyvoro
    from scipy.spatial import ConvexHull, HalfspaceIntersection

    pts = np.asarray(points, np.float64)
    limits = [[-radius, radius], [y0, y1], [-radius, radius]]
    cells = pyvoro.compute_voronoi(pts.tolist(), limits, 2.0 * radius / 10.0)
    k = polygon_sides
    apothem = radius * math.sqrt(math.pi / (k * math.tan(math.pi / k)))  # equal-area polygon
    th = 2 * math.pi * (np.arange(k) + 0.5) / k
    # half-space rows [a, b] meaning a . x + b <= 0
    cyl = np.stack([np.cos(th), np.zeros(k), np.sin(th), -apothem * np.ones(k)], axis=1)
    out = np.empty(len(pts))
    for i, cell in enumerate(cells):
        v = np.asarray(cell["vertices"])
        if np.max(np.hypot(v[:, 0], v[:, 2])) <= apothem:
            out[i] = cell["volume"]
            continue
        hull = ConvexHull(v)
        hs = np.concatenate([hull.equations, cyl], axis=0)
        inter = HalfspaceIntersection(hs, pts[i])
        out[i] = ConvexHull(inter.intersections).volume
    return out


__all__ = ["Lattice", "exact_voronoi_volumes", "jfa_steps", "make_lattice", "nearest_generator",
           "volume_fraction", "voronoi_volumes"]
