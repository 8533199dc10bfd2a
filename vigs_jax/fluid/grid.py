"""The staggered (MAC) grid and its stencils.

Layout. Cell (i, j, k) has its centre at ``origin + (i + 1/2, j + 1/2, k + 1/2) dx``.
Every velocity component is stored as an array of the grid's shape: component
``c`` at index (i, j, k) lives on the lower face of that cell along axis ``c``
(x = origin + i dx for c = 0; this is jax-cfd's staggering shifted by one face).
Along a wall axis face 0 is the wall itself (held at zero) and the upper wall face
(index n) is implicit and zero; along a periodic axis face 0 is the periodic seam.
Pressure and the other scalars are cell-centred.

Boundary values come from ghost layers built by :func:`shift`:
  * a face-located array along a wall axis: zero at the wall faces, odd mirror beyond;
  * a centre-located velocity along a wall axis: odd mirror (no slip at the wall);
  * a centre-located scalar along a wall axis: even mirror (zero normal gradient);
  * any location along a periodic axis: wrap around.
"""
from __future__ import annotations

import dataclasses
from typing import Tuple

import jax
import jax.numpy as jnp
import numpy as np


@dataclasses.dataclass(frozen=True)
class Grid:
    """A uniform box grid (hashable, static).

    Attributes:
      shape: cells (nx, ny, nz).
      dx: cell size [m] (cubic cells).
      origin: lower corner of the box [m], (3,).
      periodic: per axis, periodic (True) or bounded by no-slip walls (False).
    """

    shape: Tuple[int, int, int]
    dx: float
    origin: Tuple[float, float, float] = (0.0, 0.0, 0.0)
    periodic: Tuple[bool, bool, bool] = (False, False, False)

    @property
    def size(self) -> int:
        return int(np.prod(self.shape))

    @property
    def cell_volume(self) -> float:
        return self.dx**3

    @property
    def extent(self) -> np.ndarray:
        return np.asarray(self.shape) * self.dx

    def centers(self, axis: int) -> np.ndarray:
        """Cell-centre coordinates along ``axis`` [m], (n,)."""
        return self.origin[axis] + (np.arange(self.shape[axis]) + 0.5) * self.dx

    def faces(self, axis: int) -> np.ndarray:
        """Lower-face coordinates along ``axis`` [m], (n,)."""
        return self.origin[axis] + np.arange(self.shape[axis]) * self.dx

    def location(self, staggered_axis: int | None) -> list[np.ndarray]:
        """1-D coordinates of a field: cell centres, or faces along ``staggered_axis``."""
        return [self.faces(a) if a == staggered_axis else self.centers(a) for a in range(3)]

    def mesh(self, staggered_axis: int | None = None, dtype=np.float64) -> np.ndarray:
        """Coordinates of every point of a field [m], shape + (3,)."""
        xs = self.location(staggered_axis)
        return np.stack(np.meshgrid(*xs, indexing="ij"), axis=-1).astype(dtype)

    def jax_cfd(self):
        """The same grid as a ``jax_cfd.base.grids.Grid`` (for jax-cfd interop)."""
        from ._jaxcfd import grids

        lo = np.asarray(self.origin)
        hi = lo + self.extent
        return grids.Grid(self.shape, domain=tuple(zip(lo.tolist(), hi.tolist())))


# Ghost-layer kinds along one axis (see module docstring).
FACE, ODD, EVEN = "face", "odd", "even"


def ghost_sources(n: int, w: int, periodic: bool, kind: str):
    """The rule of each ghost index along one axis of size ``n``: a list of
    ``(dst, src, sign)`` with a[dst] = sign a[src] for dst in -w..-1 and n..n+w-1
    (``src`` None: the ghost is zero). Module docstring rules."""
    out = []
    for dst in list(range(-w, 0)) + list(range(n, n + w)):
        if periodic:
            out.append((dst, dst % n, 1.0))
        elif kind == FACE:  # walls at faces 0 and n, odd mirror about them
            out.append((dst, None, 0.0) if dst == n else (dst, -dst if dst < 0 else 2 * n - dst, -1.0))
        else:
            out.append((dst, -1 - dst if dst < 0 else 2 * n - 1 - dst, -1.0 if kind == ODD else 1.0))
    return out


def pad(a: jnp.ndarray, axis: int, periodic: bool, kind: str, w: int = 2) -> jnp.ndarray:
    """``a`` with ``w`` ghost layers on both sides of ``axis`` (module docstring rules)."""
    take = lambda i: jax.lax.slice_in_dim(a, i, i + 1, axis=axis)  # noqa: E731
    parts = [(sign * take(src) if src is not None else jnp.zeros_like(take(0)))
             for _, src, sign in ghost_sources(a.shape[axis], w, periodic, kind)]
    return jnp.concatenate(parts[:w] + [a] + parts[w:], axis=axis)


def view(ap: jnp.ndarray, k: int, axis: int, n: int, w: int = 2) -> jnp.ndarray:
    """``a[i + k]`` along ``axis`` from a padded array (``pad`` with the same ``w``)."""
    return jax.lax.slice_in_dim(ap, w + k, w + k + n, axis=axis)


def shift(a: jnp.ndarray, k: int, axis: int, periodic: bool, kind: str) -> jnp.ndarray:
    """``a[i + k]`` along ``axis`` for |k| <= 2, with the boundary's ghost values."""
    if k == 0:
        return a
    w = abs(k)
    return view(pad(a, axis, periodic, kind, w), k, axis, a.shape[axis], w)


def velocity_kind(component: int, axis: int) -> str:
    """Ghost kind of velocity component ``component`` along ``axis``."""
    return FACE if component == axis else ODD


GHOST = 3  # ghost layers of a padded field: the limited flux at a face reads i-2..i+1,
#           and at a centre j (faces j, j+1) j-1..j+2


def padded(a: jnp.ndarray, grid: Grid, kinds, w: int = GHOST) -> jnp.ndarray:
    """``a`` with ``w`` ghost layers on both sides of every axis, ``kinds[axis]``
    giving each axis's ghost rule; corners follow by applying the rules in turn.

    The result is materialised once (an optimization barrier). Without it XLA
    pushes every stencil's slices back through the concatenates and fuses whole
    flux computations into them, evaluating them per output with branches: the
    d/8 predictor took 180-230 ms that way against 28-37 ms with the barrier
    (120x160x120, float32, 2 cores, measured side by side).
    """
    for axis in range(3):
        a = pad(a, axis, grid.periodic[axis], kinds[axis], w)
    # (a chain of concatenates: 2.6-3.7 ms per component at d/8, against 11-12 ms for a
    # zero pad or a zero array updated in place slab by slab)
    return jax.lax.optimization_barrier(a)


def padded_velocity(u, grid: Grid, w: int = GHOST) -> tuple:
    """The three face components, each :func:`padded` with its velocity ghost kinds."""
    return tuple(padded(u[c], grid, [velocity_kind(c, a) for a in range(3)], w) for c in range(3))


def window(ap: jnp.ndarray, base, extra=(0, 0, 0), w: int = GHOST) -> jnp.ndarray:
    """``a[i + base]`` for i over the interior (plus ``extra[axis]`` more points at
    the upper end of each axis) from ``ap``, ``a`` padded by ``w`` on every axis."""
    n = [m - 2 * w for m in ap.shape]
    start = [w + b for b in base]
    return jax.lax.slice(ap, start, [s0 + k + e for s0, k, e in zip(start, n, extra)])


def divergence(u, grid: Grid) -> jnp.ndarray:
    """Cell-centred divergence of a face field u = (u0, u1, u2) [1/s]."""
    out = 0.0
    for c in range(3):
        out = out + (shift(u[c], 1, c, grid.periodic[c], FACE) - u[c])
    return out / grid.dx


def gradient(p: jnp.ndarray, grid: Grid) -> tuple:
    """Face gradient of a cell-centred scalar (zero on wall faces) [p/m]."""
    out = []
    for c in range(3):
        g = (p - shift(p, -1, c, grid.periodic[c], EVEN)) / grid.dx
        out.append(g if grid.periodic[c] else g.at[_index(c, 0)].set(0.0))
    return tuple(out)


def laplacian_velocity(u, grid: Grid, pu=None) -> tuple:
    """Seven-point Laplacian of each velocity component with no-slip ghosts [1/(m s)].

    ``pu``: :func:`padded_velocity` of ``u`` if already built."""
    pu = padded_velocity(u, grid) if pu is None else pu
    return tuple(laplacian_window(pu[c]) / grid.dx**2 for c in range(3))


def laplacian_window(ap, base=(0, 0, 0), extra=(0, 0, 0), w: int = GHOST):
    """Seven-point sum sum_a (a[i+e_a] + a[i-e_a]) - 6 a[i] (no 1/dx^2) at ``i + base``,
    from an array padded on every axis by ``w`` (see :func:`window`)."""
    acc = -6.0 * window(ap, base, extra, w)
    for a in range(3):
        for k in (1, -1):
            off = list(base)
            off[a] += k
            acc = acc + window(ap, off, extra, w)
    return acc


def enforce_walls(u, grid: Grid) -> tuple:
    """Zero the normal velocity on the wall faces (face 0 of each wall axis)."""
    return tuple(u[c] if grid.periodic[c] else u[c].at[_index(c, 0)].set(0.0) for c in range(3))


def to_centers(u, grid: Grid) -> jnp.ndarray:
    """Face field interpolated to cell centres, shape + (3,)."""
    return jnp.stack([0.5 * (u[c] + shift(u[c], 1, c, grid.periodic[c], FACE)) for c in range(3)], axis=-1)


def _index(axis: int, i: int):
    idx = [slice(None)] * 3
    idx[axis] = i
    return tuple(idx)


def max_abs(*arrays) -> jnp.ndarray:
    """max |a| over all entries of the given arrays (a diagnostic: no gradient).

    NaN anywhere gives NaN (and an inf gives inf), so one finiteness test of the
    result checks every entry. Computed as an integer max of the bit patterns with
    the sign bit cleared (monotonic in |a| for IEEE floats, NaN above inf): XLA's
    float max, which must propagate NaN, took 3.4 ms per 120x160x120 float32 array
    on 2 cores against 0.9 ms this way.
    """
    from .._platform import choices

    if not choices().max_abs_bits:  # accelerators: the float max is as fast (one pass)
        out = [jnp.max(jnp.abs(jax.lax.stop_gradient(a))) for a in arrays]
        return jnp.max(jnp.stack(out)) if len(out) > 1 else out[0]
    out = []
    for a in arrays:
        a = jax.lax.stop_gradient(a)
        itype = jnp.int64 if a.dtype == jnp.float64 else jnp.int32
        mask = np.array(np.iinfo(itype).max, itype)
        bits = jax.lax.bitcast_convert_type(a, itype) & mask
        out.append(jax.lax.bitcast_convert_type(jnp.max(bits), a.dtype))
    return jnp.max(jnp.stack(out)) if len(out) > 1 else out[0]
