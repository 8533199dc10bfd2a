"""Discrete-particle analyses of the paper's Sec. III A (Figs. 6-12), on snapshot arrays.

Every function except :func:`cube_statistics` is written with jax.numpy on
fixed-shape outputs (selections are weights, not boolean indexing), so it jits
and vmaps over a batch of runs (tested); called eagerly it returns jax arrays
(:func:`pdf`: numpy). Histogram bins are static (numpy) arguments.

Conventions (all functions take plain arrays, numpy or jax):
  * snapshots: times t (T,) [s], positions x and velocities v (T, N, 3) [m, m/s];
    Y is up, the cylinder axis is x = z = 0.
  * H_y: height above the vibrating layer's mean centre height ``y_wall`` [m]
    (the scene's ``wall.height``; 0 without a layer).
  * cycle phase of a snapshot: (t f) mod 1, so phase 0 is the layer's mean
    position moving up (y_wall(t) = a sin(2 pi f t)).
PDFs are densities (integrate to 1 over the bins), as in the paper's figures.
"""
from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np

PAPER_PHASES = (0.0, 0.125, 0.5, 0.75, 0.875)  # 0T, T/8, T/2, 3T/4, 7T/8 (Figs. 6-7)


def kinetic_energy(v, mass: float):
    """E_K = 1/2 m |v|^2 [J], shape v.shape[:-1]."""
    return 0.5 * mass * jnp.sum(jnp.asarray(v) ** 2, axis=-1)


def axis_kinetic_energy(v, mass: float):
    """(E_xK, E_yK, E_zK) = 1/2 m v_a^2 [J], shape v.shape (Fig. 9a)."""
    return 0.5 * mass * jnp.asarray(v) ** 2


def cycle_phase(t, frequency: float):
    """Phase in [0, 1) of each time [s] within the vibration cycle."""
    ph = jnp.mod(jnp.asarray(t) * frequency, 1.0)
    return jnp.where(ph > 1.0 - 1e-9, 0.0, ph)


def pdf(values, bins, weights=None):
    """(bin centres, density) of ``values`` (any shape) over static ``bins`` (edges).

    ``weights`` (same shape, e.g. a 0/1 selection) make it a weighted density; an
    empty selection gives zeros. Values outside the bins are not counted. Outside a
    jit or vmap trace it runs in numpy (same bins, same counts: tested): eager jax
    compiled every primitive per shape, 10 s of a 100 s ``vigs analyze`` (measured).
    """
    bins = np.asarray(bins, float)
    if not any(isinstance(a, jax.core.Tracer) for a in (values, weights)):
        return _pdf_numpy(np.asarray(values), bins, None if weights is None else np.asarray(weights))
    v = jnp.asarray(values).ravel()
    w = jnp.ones_like(v) if weights is None else jnp.broadcast_to(jnp.asarray(weights, v.dtype), jnp.shape(values)).ravel()
    k = jnp.searchsorted(jnp.asarray(bins, v.dtype), v, side="right") - 1
    k = jnp.where(v == bins[-1], len(bins) - 2, k)  # the last edge is closed
    ok = (k >= 0) & (k < len(bins) - 1)
    counts = jax.ops.segment_sum(jnp.where(ok, w, 0.0), jnp.where(ok, k, 0), num_segments=len(bins) - 1)
    total = jnp.sum(counts)
    dens = counts / jnp.where(total > 0, total, 1.0) / jnp.asarray(np.diff(bins), v.dtype)
    return 0.5 * (bins[1:] + bins[:-1]), dens


def _pdf_numpy(values, bins, weights):
    v = values.ravel()
    w = np.ones_like(v, dtype=float) if weights is None else np.broadcast_to(np.asarray(weights, float),
                                                                            values.shape).ravel()
    k = np.searchsorted(bins, v, side="right") - 1
    k = np.where(v == bins[-1], len(bins) - 2, k)
    ok = (k >= 0) & (k < len(bins) - 1)
    counts = np.bincount(k[ok], weights=w[ok], minlength=len(bins) - 1)
    total = counts.sum()
    return 0.5 * (bins[1:] + bins[:-1]), counts / (total if total > 0 else 1.0) / np.diff(bins)


def phase_weights(t, frequency: float, phases=PAPER_PHASES, tol: float = 1e-3):
    """(P, T) 0/1 weights of the snapshots within ``tol`` cycles of each phase."""
    ph = cycle_phase(t, frequency)
    dist = jnp.abs(ph[None, :] - jnp.asarray(phases, ph.dtype)[:, None])
    return (jnp.minimum(dist, 1.0 - dist) < tol).astype(ph.dtype)


def phase_pdfs(t, values, frequency: float, bins, phases=PAPER_PHASES, tol: float = 1e-3):
    """PDF of per-particle ``values`` (T, N) over the snapshots at each cycle phase (Fig. 6).

    Returns (bin centres, densities (P, bins - 1), snapshots per phase (P,)); the
    paper's 400 Hz snapshots of a 50 Hz drive fall exactly on the eighths of the cycle.
    """
    w = phase_weights(t, frequency, phases, tol)
    values = jnp.asarray(values)
    dens = jnp.stack([pdf(values, bins, jnp.broadcast_to(w[p][:, None], values.shape))[1]
                      for p in range(len(phases))])
    return 0.5 * (np.asarray(bins)[1:] + np.asarray(bins)[:-1]), dens, jnp.sum(w, axis=1)


def height_binned_pdfs(values, heights, height_edges, bins):
    """PDF of ``values`` within each height interval [h_0, h_1], (h_1, h_2], ... (Fig. 7).

    values, heights: same shape (e.g. (T, N)); returns (bin centres, densities
    (len(height_edges) - 1, bins - 1), counts per interval).
    """
    h = jnp.asarray(heights)
    e = np.asarray(height_edges, float)
    sel = [((h >= lo) if k == 0 else (h > lo)) & (h <= hi) for k, (lo, hi) in enumerate(zip(e[:-1], e[1:]))]
    dens = jnp.stack([pdf(values, bins, m)[1] for m in sel])
    return 0.5 * (np.asarray(bins)[1:] + np.asarray(bins)[:-1]), dens, jnp.stack([jnp.sum(m) for m in sel])


def phase_folded(t, counts, frequency: float, n_bins: int):
    """Mean of ``counts`` (S, k) per phase bin of the cycle: (bin centres (n_bins,), (n_bins, k)).

    Used for the collision counts against phase (Fig. 8): the series' new contacts
    per interval, folded onto one cycle.
    """
    ph = cycle_phase(t, frequency)
    # samples on a bin edge (t f = k / n_bins in exact arithmetic) go to the bin they start
    k = jnp.minimum(jnp.floor(ph * n_bins + 1e-9).astype(jnp.int32), n_bins - 1)
    c = jnp.asarray(counts, ph.dtype).reshape(ph.shape[0], -1)
    sums = jax.ops.segment_sum(c, k, num_segments=n_bins)
    n = jax.ops.segment_sum(jnp.ones_like(ph), k, num_segments=n_bins)[:, None]
    return (np.arange(n_bins) + 0.5) / n_bins, sums / jnp.maximum(n, 1)


def polar_kinematics(x, v):
    """theta, R_xz, alpha_y, alpha_xz of each particle (Fig. 9b), each of shape x.shape[:-1].

    theta in [0, 2 pi): polar angle of (x, z) counter-clockwise from +X;
    R_xz = sqrt(x^2 + z^2) [m]; alpha_y in [0, pi]: angle between v and +Y
    (< pi/2 moving up); alpha_xz in [0, 2 pi): angle of (v_x, v_z) from +X.
    """
    x, v = jnp.asarray(x), jnp.asarray(v)
    theta = jnp.mod(jnp.arctan2(x[..., 2], x[..., 0]), 2 * jnp.pi)
    r = jnp.hypot(x[..., 0], x[..., 2])
    speed = jnp.linalg.norm(v, axis=-1)
    alpha_y = jnp.arccos(jnp.clip(v[..., 1] / jnp.maximum(speed, 1e-30), -1.0, 1.0))
    alpha_xz = jnp.mod(jnp.arctan2(v[..., 2], v[..., 0]), 2 * jnp.pi)
    return theta, r, alpha_y, alpha_xz


def conditional_pdfs(x, y, x_edges, y_bins, weights=None):
    """PDF of ``y`` in each interval (x_k, x_k+1] of ``x`` (Figs. 10-11):
    (len(x_edges) - 1, len(y_bins) - 1); ``weights`` as in :func:`pdf`."""
    x = jnp.asarray(x)
    w = jnp.ones_like(x) if weights is None else jnp.asarray(weights, x.dtype)
    e = np.asarray(x_edges, float)
    return jnp.stack([pdf(y, y_bins, w * (((x >= lo) if k == 0 else (x > lo)) & (x <= hi)))[1]
                      for k, (lo, hi) in enumerate(zip(e[:-1], e[1:]))])


def angle_correlation(a, b, weights=None):
    """Circular correlation |<exp(i (a - b))>| of two angle samples [rad] (1: alpha_xz
    follows theta exactly, 0: unrelated)."""
    d = jnp.asarray(a) - jnp.asarray(b)
    w = jnp.ones_like(d) if weights is None else jnp.asarray(weights, d.dtype)
    n = jnp.maximum(jnp.sum(w), 1e-30)
    return jnp.hypot(jnp.sum(w * jnp.cos(d)), jnp.sum(w * jnp.sin(d))) / n


def cube_statistics(x, values, side: float, origin):
    """Mean, standard deviation and count of ``values`` (T, N) per cube of side ``side``
    and snapshot (Fig. 12, local heterogeneity of C in cubes of 2 d). Host (numpy):
    the set of occupied cubes is data dependent.

    Cubes tile space from ``origin`` (3,) [m]. Returns (cube index (K, 3), mean (T, K),
    std (T, K), count (T, K)) for the cubes occupied in any snapshot.
    """
    x, vals = np.asarray(x), np.asarray(values, float)
    ijk = np.floor((x - np.asarray(origin)) / side).astype(int)  # (T, N, 3)
    keys, inv = np.unique(ijk.reshape(-1, 3), axis=0, return_inverse=True)
    inv = inv.reshape(ijk.shape[:2])
    t, k = vals.shape[0], len(keys)
    flat = (np.arange(t)[:, None] * k + inv).ravel()
    n = np.bincount(flat, minlength=t * k).reshape(t, k)
    s1 = np.bincount(flat, vals.ravel(), t * k).reshape(t, k)
    s2 = np.bincount(flat, vals.ravel() ** 2, t * k).reshape(t, k)
    mean = np.where(n > 0, s1 / np.maximum(n, 1), np.nan)
    var = np.where(n > 1, (s2 - s1 * s1 / np.maximum(n, 1)) / np.maximum(n - 1, 1), np.nan)
    return keys, mean, np.sqrt(np.maximum(var, 0.0)), n


def fluid_power(v, fluid_force, buoyancy):
    """Power of the fluid force on each particle [W] (Fig. 17): total, drag, buoyancy.

    v, fluid_force: (..., 3) [m/s, N] (fluid_force is the stress part, the run's
    /particles/spheres/fluid_force); buoyancy: (3,) [N].
    """
    v, f, b = jnp.asarray(v), jnp.asarray(fluid_force), jnp.asarray(buoyancy)
    p_d = jnp.sum(f * v, axis=-1)
    p_b = jnp.sum(v * b, axis=-1)
    return p_d + p_b, p_d, p_b


__all__ = ["PAPER_PHASES", "angle_correlation", "axis_kinetic_energy", "conditional_pdfs", "cube_statistics",
           "cycle_phase", "fluid_power", "height_binned_pdfs", "kinetic_energy", "pdf", "phase_folded",
           "phase_pdfs", "phase_weights", "polar_kinematics"]


def meridional_rotation(x, v):
    """Best-fit rigid rotation rate of the bed in the meridional (r, Y) plane [rad/s].

    A toroidal convection roll (the paper's mirror rolls on Z = 0, revolved about
    the axis) is one roll in the (r, Y) half-plane. With r = sqrt(X^2 + Z^2),
    u_r the radial velocity and centred coordinates r' = r - <r>, y' = y - <y>,

        Omega_m = <r' v_y - y' u_r> / <r'^2 + y'^2>,

    the least-squares angular velocity of a rigid rotation about the bed's
    centroid. The vibration's common v_y cancels exactly (<r'> = 0), so the
    cycle average of Omega_m measures the roll alone. Negative: rising at the
    axis and sinking at the wall (the paper's dry rolls).

    Args:
      x, v: (..., N, 3) positions [m] and velocities [m/s].
    Returns:
      (...,) Omega_m [rad/s].
    """
    r = jnp.sqrt(x[..., 0] ** 2 + x[..., 2] ** 2)
    safe = jnp.where(r > 0, r, 1.0)
    u_r = jnp.where(r > 0, (x[..., 0] * v[..., 0] + x[..., 2] * v[..., 2]) / safe, 0.0)
    rp = r - jnp.mean(r, axis=-1, keepdims=True)
    yp = x[..., 1] - jnp.mean(x[..., 1], axis=-1, keepdims=True)
    return jnp.mean(rp * v[..., 1] - yp * u_r, axis=-1) / jnp.mean(rp**2 + yp**2, axis=-1)
