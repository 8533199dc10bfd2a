"""Container-bounded Voronoi volumes by ray casting (the default estimator of the analyses).

A Voronoi cell clipped to the (convex) cylinder is convex and contains its
generator p_i, so it is star-shaped about p_i and its volume is

    Vo_i = 1/3 \\int_{S^2} rho_i(Omega)^3 dOmega,

with rho_i(Omega) the distance from p_i to the cell boundary along the unit
direction Omega. The bisector plane of p_i and p_j meets the ray at
|r_ij|^2 / (2 Omega . r_ij) when Omega . r_ij > 0, so with q_ij = 2 r_ij / |r_ij|^2

    1 / rho_i(Omega) = max( max_j Omega . q_ij,  1 / rho_container(Omega) ),

one multiply-add per (cell, direction, plane) and no polyhedron clipping; the
container's ray length (lids y0, y1 and the side wall r = R about Y) is exact.
The sphere integral is an equal-weight sum over a spherical Fibonacci set of M
directions, the only approximation.

Which planes. Every cell's rays are first cut by its k nearest generators; it is
then *certified* when its longest ray is at most half the distance to its k-th
neighbour (no farther generator can cut any ray). Two kinds of cells are redone
with more rays: the uncertified ones (the large cells of the bed's free surface),
after a search of every generator against their first rays for the farther ones
that cut them, and the certified but elongated ones, whose shape M rays
under-resolve; both a fixed number of cells at a time, for as many as there are.
The search for farther cutters has a fixed capacity; ``overflow`` says it was too
small, and :func:`make_ray_voronoi` then recomputes with a larger one.

Per-cell error against voro++ on the paper beds: within 1 % at the defaults
(docs/analysis.md).
"""
from __future__ import annotations

import math
from functools import partial

import jax
import jax.numpy as jnp
import numpy as np


# a cell whose longest ray exceeds this many times its shortest is refined
ELONGATED = 3.0


def sphere_directions(m: int) -> np.ndarray:
    """(m, 3) unit vectors of a spherical Fibonacci set (equal-area, equal weight 4 pi / m),
    turned by a fixed rotation so that no direction lies on the Y axis or in a lid's plane."""
    if m < 16:
        raise ValueError(f"Voronoi ray directions = {m} is out of range: must be >= 16")
    i = np.arange(m) + 0.5
    z = 1.0 - 2.0 * i / m
    phi = i * math.pi * (3.0 - math.sqrt(5.0))
    r = np.sqrt(1.0 - z * z)
    p = np.stack([r * np.cos(phi), z, r * np.sin(phi)], 1)
    rot, _ = np.linalg.qr(np.random.default_rng(0).normal(size=(3, 3)))  # fixed, reproducible
    return p @ rot.T


def _container_ray(p, dirs, radius: float, y0: float, y1: float):
    """Distance (n, M) from points p (n, 3) inside the cylinder to its boundary along dirs (M, 3)."""
    oy = dirs[None, :, 1]
    py = p[:, 1:2]
    safe = jnp.where(oy == 0, 1.0, oy)
    t_lid = jnp.where(oy > 0, (y1 - py) / safe, jnp.where(oy < 0, (y0 - py) / safe, jnp.inf))
    a = dirs[None, :, 0] ** 2 + dirs[None, :, 2] ** 2
    b = p[:, 0:1] * dirs[None, :, 0] + p[:, 2:3] * dirs[None, :, 2]
    c = p[:, 0:1] ** 2 + p[:, 2:3] ** 2 - radius * radius  # <= 0 inside
    t_side = jnp.where(a > 0, (-b + jnp.sqrt(jnp.maximum(b * b - a * c, 0.0))) / jnp.where(a > 0, a, 1.0), jnp.inf)
    return jnp.maximum(jnp.minimum(t_lid, t_side), 0.0)


def _inverse_cut(q, dirs):
    """max_k dirs . q[:, k] (n, M) for q (n, K, 3), as a loop over k: one fused (n, M) pass
    per neighbour (a reduction over a minor K axis was 18x slower on CPU, measured)."""
    # the barrier keeps XLA from fusing q's producers (gathers) into the loop body,
    # which recomputed them on every iteration (135 ms against 4 ms, measured)
    qt = jax.lax.optimization_barrier(jnp.transpose(q, (1, 0, 2)))

    def body(k, s):
        qk = qt[k]
        return jnp.maximum(s, qk[:, None, 0] * dirs[None, :, 0] + qk[:, None, 1] * dirs[None, :, 1]
                           + qk[:, None, 2] * dirs[None, :, 2])

    return jax.lax.fori_loop(0, qt.shape[0], body, jnp.zeros(q.shape[:1] + dirs.shape[:1], q.dtype))


def _rays(p, q, dirs, radius, y0, y1):
    """Ray lengths rho (n, M) of the cells of p (n, 3) cut by the q (n, K, 3) and the container."""
    return 1.0 / jnp.maximum(_inverse_cut(q, dirs), 1.0 / _container_ray(p, dirs, radius, y0, y1))


def _volume(rho):
    return (4.0 * math.pi / rho.shape[1] / 3.0) * jnp.sum(rho**3, axis=1)


def _q(r):
    """2 r / |r|^2 (the inverse-distance vector of the bisector plane); 0 for r = 0 (self)."""
    r2 = jnp.sum(r * r, axis=-1, keepdims=True)
    return jnp.where(r2 > 0, 2.0 * r / jnp.where(r2 > 0, r2, 1.0), 0.0)


def _cutting_score(rho, q_all, dirs):
    """max_m rho_m Omega_m . q_j (F, G): > 1 where generator j cuts one of the rays rho (F, M)."""
    qx, qy, qz = (jax.lax.optimization_barrier(q_all[..., c]) for c in range(3))  # planes: no minor-3 sums

    def body(m, s):
        o = dirs[m]
        return jnp.maximum(s, rho[:, m, None] * (qx * o[0] + qy * o[1] + qz * o[2]))

    return jax.lax.fori_loop(0, dirs.shape[0], body, jnp.zeros(q_all.shape[:2], q_all.dtype))


def _prune(p, cand, dirs, keep: int, radius, y0, y1):
    """The ``keep`` of the cut set cand (F, C, 3) that cut the rays of its cell (F, M) at
    ``dirs``, or come closest to: the refined pass then costs keep/C as much. A plane
    that cuts no first ray but a refined one between them scores just below 1 and is
    kept (48 of 160: the volumes of 24 paper-bed snapshots equal the unpruned ones to
    1.2e-5, measured)."""
    if cand.shape[1] <= keep:
        return cand
    rho = _rays(p, cand, dirs, radius, y0, y1)
    score = _cutting_score(rho, cand, dirs)  # exactly 1 for the planes that bound a ray
    top = jax.lax.top_k(score, keep)[1]
    return jnp.take_along_axis(cand, top[..., None], axis=1)


def _first_pass(points, n_cells, radius, y0, y1, directions, k):
    """Rays of every cell cut by its k nearest generators: (p (n, 3), q (n, k, 3),
    rho (n, M), certified (n,) bool)."""
    dirs = jnp.asarray(sphere_directions(int(directions)), points.dtype)
    p = points[:n_cells]
    d2 = jnp.sum((p[:, None, :] - points[None, :, :]) ** 2, axis=-1)
    d2 = d2.at[jnp.arange(n_cells), jnp.arange(n_cells)].set(jnp.inf)
    if k == 0:  # a lone generator: the container alone bounds it
        r = jnp.zeros((n_cells, 1, 3), points.dtype)
        q = r
        rho = _rays(p, q, dirs, radius, y0, y1)
        return p, q, rho, jnp.ones((n_cells,), bool)
    idx = jax.lax.top_k(-d2, k)[1]
    r = points[idx] - p[:, None, :]
    q = _q(r)
    rho = _rays(p, q, dirs, radius, y0, y1)
    # certified: no generator beyond the k-th can cut a ray shorter than half its distance
    # (the k-th distance from r, not from top_k's values: using those made XLA's CPU
    # top_k 6x slower, measured)
    ok = jnp.max(rho, axis=1) <= 0.5 * jnp.sqrt(jnp.sum(r[:, -1] ** 2, axis=-1))
    return p, q, rho, ok


def _with_cutters(points, pb, qb, rb, k, dirs1, candidates, radius, y0, y1):
    """The cut set of the cells at pb (F, 3): their k nearest qb (F, k, 3) plus farther
    generators found against their first rays rb (F, M1); and (F,) whether one was left out.

    Round 1 scores every generator against the first rays and adds the ``candidates``
    best: those that cut a ray, and those that come closest (just below 1: they cut a
    refined ray between the first ones; leaving them out left cells 2-3 % too large in
    the immersed bed, measured). Round 2 rescores only the next 2 ``candidates``
    against the rays of round 1's cell and adds the ``candidates // 2`` best. A generator
    that cuts round 1's cell cuts the (longer) first rays too, so it is among those
    rescored unless more than 3 ``candidates`` cut a first ray (flagged); if it scores
    > 1 in round 2 and does not fit, that is flagged too. So an unflagged cell has every
    generator that cuts it in its set.
    """
    g = points.shape[0]
    nf = pb.shape[0]
    q_all = _q(points[None, :, :] - pb[:, None, :])  # (F, G, 3), self -> 0
    rows = jnp.arange(nf)[:, None]
    # the k nearest are in already (scored ~1, they would take the slots); their indices
    # from a top_k of their own: a second use of the first pass's top_k output made XLA's
    # CPU top_k slow again (150 ms against 50, measured)
    near = jax.lax.top_k(jnp.sum(q_all * q_all, axis=-1), k)[1]  # largest |q| = nearest
    score1 = _cutting_score(rb, q_all, dirs1).at[rows, near].set(-jnp.inf)
    n1 = max(min(int(candidates), g - 1 - k), 1)
    n_rest = max(min(2 * int(candidates), g - 1 - k - n1), 1)
    n2 = max(min(int(candidates) // 2, n_rest), 1)
    top1, far = jax.lax.top_k(score1, n1 + n_rest)
    q_far = jnp.take_along_axis(q_all, far[..., None], axis=1) * (top1 > -jnp.inf)[..., None]
    cand = jnp.concatenate([qb, q_far[:, :n1]], axis=1)
    rest = q_far[:, n1:]
    score2 = _cutting_score(_rays(pb, cand, dirs1, radius, y0, y1), rest, dirs1)
    far2 = jax.lax.top_k(score2, n2)[1]
    cand = jnp.concatenate([cand, jnp.take_along_axis(rest, far2[..., None], axis=1)], axis=1)
    tol = 1.0 + 1e-4  # round-off
    missed = (jnp.sum(score1 > tol, axis=1) > n1 + n_rest) | (jnp.sum(score2 > tol, axis=1) > n2)
    return cand, missed


def _over_chunks(mask, chunk: int, body, carry):
    """Run ``body(indices (chunk,), carry) -> carry`` over the True entries of ``mask`` (n,),
    ``chunk`` at a time, as many times as there are entries (a while loop: the cost
    follows the count, and no capacity can overflow); padding indices are n."""
    n = mask.shape[0]
    sel_all = jnp.nonzero(mask, size=n + chunk, fill_value=n)[0]
    count = jnp.sum(mask)

    def step(state):
        c, carry = state
        return c + 1, body(jax.lax.dynamic_slice(sel_all, (c * chunk,), (chunk,)), carry)

    return jax.lax.while_loop(lambda s: s[0] * chunk < count, step, (jnp.int32(0), carry))[1]


def ray_voronoi_volumes(points, n_cells: int, radius: float, y0: float, y1: float, directions: int = 512,
                        neighbours: int = 64, refine_directions: int = 16384, chunk: int = 32,
                        candidates: int = 64, refine_planes: int = 48):
    """Voronoi volumes [m^3] of the first ``n_cells`` of ``points`` (G, 3) [m] in the cylinder
    r <= radius about Y, y0 <= y <= y1; all G points are generators (free spheres first,
    then e.g. the vibrating layer's spheres at the snapshot's displacement).

    Every cell: ``directions`` rays cut by its ``neighbours`` nearest generators. Two
    kinds of cells are then redone with ``refine_directions`` rays, ``chunk`` cells at a
    time for as many as there are:
      * certified but elongated cells (longest ray > :data:`ELONGATED` x shortest, where
        M rays under-resolve the shape: up to 4 % at M = 512, measured), with a quarter
        of the refined rays, cut by their neighbours; one whose refined rays reach past
        half its k-th neighbour's distance joins the next kind;
      * uncertified cells (the large cells of the free surface, whose rays reach past
        half the k-th neighbour's distance), cut by their neighbours plus the farther
        generators found by :func:`_with_cutters` (every generator tested against every
        first ray).
    Before the refined pass each cut set is pruned to the ``refine_planes`` planes that
    bound (or nearly bound) a first ray (:func:`_prune`).
    Returns (volumes (n_cells,), overflow () int32: 0, or 2 where a cell had more cutters
    than ``candidates`` allow, and its volume may be too large). Pure, static shapes;
    jit with the integer arguments static, vmap over snapshots.
    """
    if int(chunk) < 1:
        raise ValueError(f"Voronoi refine chunk = {chunk} is out of range: must be >= 1")
    dt = points.dtype
    g = points.shape[0]
    k = min(int(neighbours), g - 1)
    p, q, rho, ok = _first_pass(points, n_cells, radius, y0, y1, directions, k)
    if k == g - 1:  # every generator is a neighbour: nothing can be missing
        ok = jnp.ones_like(ok)
    vol = _volume(rho)
    elongated = ok & (jnp.max(rho, axis=1) > ELONGATED * jnp.min(rho, axis=1))
    b = min(int(chunk), n_cells)
    dirs1 = jnp.asarray(sphere_directions(int(directions)), dt)
    dirs2 = jnp.asarray(sphere_directions(int(refine_directions)), dt)
    # elongated but certified cells are bounded by their neighbours: a quarter of the rays
    dirs_e = jnp.asarray(sphere_directions(max(int(refine_directions) // 4, int(directions))), dt)
    keep = int(refine_planes)
    pad = lambda a: jnp.concatenate([a, a[:1]])  # noqa: E731  (row n_cells: padding, dropped)
    pp, qp, rp = pad(p), pad(q), pad(rho)

    def elongated_body(sel, carry):
        vol, unc = carry
        pb, qb = pp[sel], qp[sel]
        rb = _rays(pb, _prune(pb, qb, dirs1, keep, radius, y0, y1), dirs_e, radius, y0, y1)
        if k < g - 1:  # still certified at the refined rays? (one between the first may be longer)
            half_kth = 1.0 / jnp.sqrt(jnp.sum(qb[:, -1] ** 2, axis=-1))  # |q| = 2 / |r|
            unc = unc.at[sel].max(jnp.max(rb, axis=1) > half_kth)
        return vol.at[sel].set(_volume(rb)), unc

    vol, unc = _over_chunks(elongated, b, elongated_body, (pad(vol), pad(~ok)))
    if k == g - 1:
        return vol[:n_cells], jnp.int32(0)

    def uncertified_body(sel, carry):
        vol, missed = carry
        pb, qb = pp[sel], qp[sel]
        cand, miss = _with_cutters(points, pb, qb, rp[sel], k, dirs1, candidates, radius, y0, y1)
        cand = _prune(pb, cand, dirs1, keep, radius, y0, y1)
        return vol.at[sel].set(_volume(_rays(pb, cand, dirs2, radius, y0, y1))), missed | jnp.any(miss & (sel < n_cells))

    vol, missed = _over_chunks(unc[:n_cells], b, uncertified_body, (vol, jnp.zeros((), bool)))
    return vol[:n_cells], 2 * missed.astype(jnp.int32)


def make_ray_voronoi(n_cells: int, radius: float, y0: float, y1: float, directions: int = 512,
                     neighbours: int = 64, refine_directions: int = 16384, chunk: int = 32,
                     candidates: int = 64, refine_planes: int = 48, batched: bool = False):
    """A ``points -> volumes`` ((G, 3) or, ``batched``, (B, G, 3)) on the jitted
    :func:`ray_voronoi_volumes` that, when a cell had more cutters than ``candidates``
    allow (checked on the host), recomputes with twice as many and keeps that for the
    later calls (a run's snapshots are alike), so the result never depends on the
    capacity. ``volumes.retries`` counts the recomputations, ``volumes.capacity`` holds
    the candidates now used."""
    kw = dict(n_cells=n_cells, radius=radius, y0=y0, y1=y1, directions=directions, neighbours=neighbours,
              refine_directions=refine_directions, chunk=chunk, refine_planes=refine_planes)
    compiled = {}

    def fn(ext):
        if ext not in compiled:
            f = partial(ray_voronoi_volumes, candidates=ext, **kw)
            compiled[ext] = jax.jit(jax.vmap(f) if batched else f)
        return compiled[ext]

    def volumes(points):
        g = points.shape[-2]
        while True:
            ext = volumes.capacity
            vol, over = fn(ext)(points)
            if not np.any(np.asarray(over)) or ext >= g - 1:
                return vol
            volumes.capacity = min(2 * ext, g - 1)
            volumes.retries += 1

    volumes.retries = 0
    volumes.capacity = candidates
    return volumes


__all__ = ["make_ray_voronoi", "ray_voronoi_volumes", "sphere_directions"]
