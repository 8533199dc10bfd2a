"""Neighbour lists (jax-md) with contact history carried over by partner identity.

The list holds free spheres first (0..N-1) then the vibrating-layer spheres
(N..N+Nw-1), in jax-md's OrderedSparse format (each pair once, i < j). Layer-layer
pairs are masked out before pruning: the layer is rigid, so they carry no contact
and would only waste capacity. jax-md's cell list needs positions inside a box
even in free space, so positions are shifted into [0, box) for the list only.
"""
from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
from jax_md import partition, space

from .prefix import on_shortest_prefix, used_prefix


class ListSpec(NamedTuple):
    """Static description of the list: sizes, cutoff and the box shift."""

    n_free: int
    n_total: int
    cutoff: float      # contact distance 2R [m]
    skin: float        # [m]
    box: np.ndarray    # (3,) [m]
    shift: np.ndarray  # (3,) added to positions before binning [m]


def list_spec(scene, n_wall: int) -> ListSpec:
    margin = 2.0 * scene.diameter
    lo = np.array([-scene.cyl_radius, 0.0, -scene.cyl_radius]) - margin
    hi = np.array([scene.cyl_radius, scene.cyl_height, scene.cyl_radius]) + margin
    return ListSpec(scene.n_particles, scene.n_particles + n_wall, 2.0 * scene.radius,
                    scene.skin, hi - lo, -lo)


def make_neighbor_fns(spec: ListSpec, capacity_multiplier: float) -> partition.NeighborListFns:
    """jax-md OrderedSparse neighbour-list functions for the combined sphere set."""
    displacement, _ = space.free()
    n_free, n_total = spec.n_free, spec.n_total

    def mask_layer_pairs(idx):
        # idx: (n_total, K) candidate partners of each sphere; drop layer-layer.
        row_is_wall = (jnp.arange(idx.shape[0]) >= n_free)[:, None]
        return jnp.where(row_is_wall & (idx >= n_free) & (idx < n_total), n_total, idx)

    return partition.neighbor_list(
        displacement, jnp.asarray(spec.box), r_cutoff=spec.cutoff, dr_threshold=spec.skin,
        capacity_multiplier=capacity_multiplier, format=partition.OrderedSparse,
        custom_mask_function=mask_layer_pairs if n_total > n_free else None)


def to_box(spec: ListSpec, pos):
    """Positions as the cell list sees them: shifted, clipped into the box, no gradient."""
    p = jax.lax.stop_gradient(pos) + jnp.asarray(spec.shift, pos.dtype)
    return jnp.clip(p, 0.0, jnp.asarray(spec.box, pos.dtype) * (1 - 1e-6))


def needs_rebuild(spec: ListSpec, nbr, pos) -> jnp.ndarray:
    """True when the two largest displacements since the last build add up to the skin.

    A pair missing from the list was farther apart than cutoff + skin at the build;
    it can touch only after its two spheres moved a total of more than the skin, so
    the list stays exact until d_1 + d_2 > skin. This is looser than jax-md's own
    test (d_1 > skin/2), which therefore always agrees to rebuild when asked; a bed
    whose few fastest spheres leave the rest behind rebuilds less often. Wall
    candidates (gap < skin at the build) stay exact too, since d_1 < skin.
    """
    d2 = jnp.sum((to_box(spec, pos) - nbr.reference_position) ** 2, axis=-1)
    if d2.shape[0] < 2:
        return jnp.any(d2 > (spec.skin / 2.0) ** 2)
    first, second = top_two(d2)
    return jnp.sqrt(first) + jnp.sqrt(second) > spec.skin


def top_two(x):
    """The two largest entries (counted with multiplicity) of a (N >= 2,) array with
    entries >= 0, from plain reductions (XLA vectorises those on CPU; a variadic
    reduce or argmax runs element by element: ~9 against ~2 us on 1008 entries)."""
    first = jnp.max(x)
    below = jnp.max(jnp.where(x < first, x, jnp.zeros_like(x)))
    return first, jnp.where(jnp.sum(x == first) > 1, first, below)


def _zeros(arrays, rows: int):
    """``arrays`` (a pytree of per-slot arrays) as zeros with ``rows`` leading slots."""
    return jax.tree_util.tree_map(lambda a: jnp.zeros((rows,) + a.shape[1:], a.dtype), arrays)


def pair_keys(idx, n_total: int):
    """(C,) int keys i * n_total + j of a (2, C) pair array; empty slots sort last."""
    return idx[0].astype(jnp.int32) * n_total + idx[1].astype(jnp.int32)


def remap_history(old_idx, new_idx, n_total: int, arrays):
    """Carry per-pair arrays from slots of ``old_idx`` to the same pairs in ``new_idx``.

    Args:
      old_idx, new_idx: (2, C_old), (2, C_new) int pair arrays (empty = n_total).
      arrays: pytree of (C_old, ...) per-slot arrays (history, contact flags).
    Returns:
      the same pytree with leading size C_new; pairs new to the list get zeros.
    """
    return _carry(pair_keys(old_idx, n_total), None, new_idx, n_total, arrays)


def _carry(k_old, slot, new_idx, n_total: int, arrays):
    """The rows ``slot[m]`` (m itself when ``slot`` is None) of ``arrays`` moved to the
    slots of ``new_idx`` whose pair key is ``k_old[m]``; zeros where no key matches."""
    if k_old.shape[0] == 0:  # nothing to carry from an empty list (spheres out of range)
        return _zeros(arrays, new_idx.shape[1])
    order = jnp.argsort(k_old)
    k_sorted = k_old[order]
    k_new = pair_keys(new_idx, n_total)
    pos = jnp.clip(jnp.searchsorted(k_sorted, k_new), 0, k_old.shape[0] - 1)
    found = (k_sorted[pos] == k_new) & (new_idx[0] < n_total)
    src = order[pos] if slot is None else slot[order[pos]]

    def take(a):
        got = a[src]
        mask = found.reshape(found.shape + (1,) * (a.ndim - 1))
        return jnp.where(mask, got, jnp.zeros_like(got))

    return jax.tree_util.tree_map(take, arrays)


def remap_rows(old_rows, new_rows, n_rows: int, arrays):
    """:func:`remap_history` for candidate rows that are their own keys and ascending
    (the wall candidates: ``nonzero`` rows, empty = ``n_rows``): a binary search, no
    sort (XLA's CPU sort is ~150 ns per key) and no pair key (i * n + j overflows int32
    past ~15k spheres)."""
    if old_rows.shape[0] == 0:
        return _zeros(arrays, new_rows.shape[0])
    pos = jnp.clip(jnp.searchsorted(old_rows, new_rows), 0, old_rows.shape[0] - 1)
    found = (old_rows[pos] == new_rows) & (new_rows < n_rows)

    def take(a):
        got = a[pos]
        return jnp.where(found.reshape(found.shape + (1,) * (a.ndim - 1)), got, jnp.zeros_like(got))

    return jax.tree_util.tree_map(take, arrays)


def remap_active(old_idx, active, new_idx, n_total: int, arrays, prefixes=()):
    """:func:`remap_history` for lists whose per-slot arrays are zero outside the
    ``active`` slots ((K,) int32 slot indices, fill = C_old): only those K pairs are
    looked up, so the sort is over K keys instead of C_old (60 against 440 us per
    rebuild on the paper bed: XLA's CPU sort is ~150 ns per key). The contact law
    leaves the history of non-touching slots zero (forces.pair_forces), so the
    result equals :func:`remap_history`'s (tested). ``prefixes`` (static sizes below K,
    prefix.py): only the shortest prefix of ``active`` that holds its used slots is sorted
    (a settled bed's K is ~10x a fluidised bed's touching pairs); the result is the same."""
    cap = old_idx.shape[1]
    if cap == 0:  # an empty list (a lone sphere): nothing to carry
        return _zeros(arrays, new_idx.shape[1])

    def upto(size):
        def run(act):
            act = act[:size]
            on = act < cap
            slot = jnp.where(on, act, 0)
            k_old = jnp.where(on, pair_keys(old_idx[:, slot], n_total), jnp.iinfo(jnp.int32).max)
            return _carry(k_old, slot, new_idx, n_total, arrays)
        return run

    return on_shortest_prefix(upto, prefixes, active.shape[0], lambda: used_prefix(active < cap), active)


def force_rebuild(spec: ListSpec, nbr_fns, nbr, pos, history):
    """Unconditional rebuild (tests, restarts): jax-md is asked with a stale reference."""
    stale = nbr.set(reference_position=jnp.full_like(nbr.reference_position, -1e3))
    new = nbr_fns.update(to_box(spec, pos), stale)
    return new, remap_history(nbr.idx, new.idx, spec.n_total, history)


def brute_force_pairs(pos: np.ndarray, n_free: int, cutoff: float) -> set:
    """Oracle: all pairs (i < j) closer than ``cutoff`` except layer-layer, O(N^2) in numpy."""
    d = np.linalg.norm(pos[:, None, :] - pos[None, :, :], axis=-1)
    i, j = np.nonzero(np.triu(d < cutoff, k=1))
    return {(int(a), int(b)) for a, b in zip(i, j) if a < n_free}

