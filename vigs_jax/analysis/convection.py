"""Continuous-field analyses on the VWGI mesh (paper Sec. IV, Figs. 13, 14, 16).

Fields come from :mod:`vigs_jax.analysis.vwgi` on the cubic mesh of spacing
0.8 d, which has points on the planes Z = 0 and X = 0. On a plane the field is
regrouped into a 2-D array (:func:`plane_grid`), NaN outside the cylinder or the
bed mask.

Convection centre (Fig. 14). On the Z = 0 plane, with alpha_y the angle of the
velocity from +Y and alpha_x its angle from +X, vertical motion reverses along
X and horizontal motion along Y at a roll's centre, so both |d alpha_y / dX|
and |d alpha_x / dY| peak there. The paper locates the centres by eye on the
two maps; here the centre of each roll (X < 0 and X > 0 halves, Y above
``y_min``) is the point maximising the product of the two gradient magnitudes,
each normalised by its maximum over the half-plane, after a 3 x 3 mean filter.
Angular velocity (Eq. 20): A = mean over the roll's points of |U| sin(a) / |lambda|,
lambda from the centre to the point and a the counter-clockwise angle from
lambda to U (A > 0: counter-clockwise).
"""
from __future__ import annotations

import numpy as np


def plane_grid(mesh, values, axis: int, value: float = 0.0, tol: float | None = None):
    """The mesh points on the plane x_axis = value as a 2-D grid.

    mesh: (M, 3) [m]; values: (M, ...) (e.g. velocity (M, 3));
    returns (u coords (nu,), y coords (ny,), grid (nu, ny, ...)) with u the remaining
    horizontal axis (X for axis 2, Z for axis 0) and NaN where no mesh point is.
    """
    mesh, values = np.asarray(mesh), np.asarray(values, float)
    if tol is None:
        tol = 1e-6 * max(np.ptp(mesh[:, 1]), 1e-12)
    on = np.abs(mesh[:, axis] - value) <= tol
    other = 0 if axis == 2 else 2
    us, ys = np.unique(np.round(mesh[on, other], 12)), np.unique(np.round(mesh[on, 1], 12))
    out = np.full((len(us), len(ys)) + values.shape[1:], np.nan)
    iu = np.searchsorted(us, np.round(mesh[on, other], 12))
    iy = np.searchsorted(ys, np.round(mesh[on, 1], 12))
    out[iu, iy] = values[on]
    return us, ys, out


def _smooth(a):
    """3 x 3 mean ignoring NaN."""
    p = np.pad(a, 1, constant_values=np.nan)
    stack = np.stack([p[i:i + a.shape[0], j:j + a.shape[1]] for i in range(3) for j in range(3)])
    import warnings

    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)  # all-NaN windows stay NaN
        return np.nanmean(stack, axis=0)


def direction_gradients(xs, ys, ux, uy):
    """|d alpha_y/dX| and |d alpha_x/dY| [rad/m] on a plane grid (nx, ny) (Fig. 14 maps)."""
    speed = np.hypot(ux, uy)
    with np.errstate(invalid="ignore", divide="ignore"):
        alpha_y = np.arccos(np.clip(uy / speed, -1, 1))
        alpha_x = np.arccos(np.clip(ux / speed, -1, 1))
    gy = np.abs(np.gradient(alpha_y, xs, axis=0)) if len(xs) > 1 else np.zeros_like(alpha_y)
    gx = np.abs(np.gradient(alpha_x, ys, axis=1)) if len(ys) > 1 else np.zeros_like(alpha_x)
    return gy, gx


def convection_centres(xs, ys, ux, uy, y_min: float):
    """Centres of the left (X < 0) and right (X > 0) rolls on the Z = 0 plane.

    xs (nx,), ys (ny,) [m]; ux, uy (nx, ny) [m/s] (NaN outside the bed).
    Returns {"left": (X, Y), "right": (X, Y)} [m] (None where the half is empty).
    """
    gy, gx = direction_gradients(xs, ys, ux, uy)
    out = {}
    for name, half in (("left", xs < 0), ("right", xs > 0)):
        sel = half[:, None] & (ys > y_min)[None, :] & np.isfinite(gy) & np.isfinite(gx)
        if not sel.any():
            out[name] = None
            continue
        a, b = _smooth(np.where(sel, gy, np.nan)), _smooth(np.where(sel, gx, np.nan))
        with np.errstate(invalid="ignore"):
            score = np.where(sel, a / np.nanmax(a) * b / np.nanmax(b), -np.inf)
        score = np.where(np.isfinite(score), score, -np.inf)
        i, j = np.unravel_index(np.argmax(score), score.shape)
        out[name] = (float(xs[i]), float(ys[j]))
    return out


def angular_velocity(xs, ys, ux, uy, centre, mask):
    """A of Eq. 20 [1/s] over the plane points in ``mask`` (nx, ny), about ``centre`` (X, Y)."""
    lx = xs[:, None] - centre[0]
    ly = ys[None, :] - centre[1]
    lam = np.hypot(lx, ly)
    cross = lx * uy - ly * ux  # |lambda| |U| sin(a), counter-clockwise positive
    ok = mask & (lam > 0) & np.isfinite(ux) & np.isfinite(uy)
    if not ok.any():
        return float("nan")
    return float(np.mean(cross[ok] / lam[ok] ** 2))


def momentum_transfer(u, c, rho_p: float, mask=None):
    """Momentum transfer p_c and diffusion p_d per axis (Eq. 21-24) [kg/(m^2 s)].

    u: (K, M, 3) interpolated velocity at K snapshots and M mesh points [m/s];
    c: (K, M) interpolated volume fraction; mask: (M,) points inside the bed.
    Returns (p_c (3,), p_d (3,), p_c^i (M, 3), p_d^i (M, 3)). jax.numpy: jits and
    vmaps over a batch of runs.
    """
    import jax.numpy as jnp

    q = jnp.asarray(u) * jnp.asarray(c)[..., None] * rho_p  # (K, M, 3)
    mean = q.mean(axis=0)
    pci = jnp.abs(mean)  # |sum_k q| / K
    pdi = jnp.abs(q - mean[None]).mean(axis=0)
    w = jnp.ones(q.shape[1], q.dtype) if mask is None else jnp.asarray(mask, q.dtype)
    n = jnp.sum(w)  # no point inside the bed: NaN (undefined, not an error)
    avg = lambda a: jnp.where(n > 0, jnp.sum(w[:, None] * a, axis=0) / jnp.where(n > 0, n, 1.0), jnp.nan)  # noqa: E731
    return avg(pci), avg(pdi), pci, pdi


__all__ = ["angular_velocity", "convection_centres", "direction_gradients", "momentum_transfer", "plane_grid"]
