"""Discrete-particle analyses of the paper's Sec. III A (Figs. 6-12), on snapshot arrays.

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

import numpy as np

PAPER_PHASES = (0.0, 0.125, 0.5, 0.75, 0.875)  # 0T, T/8, T/2, 3T/4, 7T/8 (Figs. 6-7)


def kinetic_energy(v, mass: float):
    """E_K = 1/2 m |v|^2 [J], shape v.shape[:-1]."""
    return 0.5 * mass * np.sum(np.asarray(v) ** 2, axis=-1)


def axis_kinetic_energy(v, mass: float):
    """(E_xK, E_yK, E_zK) = 1/2 m v_a^2 [J], shape v.shape (Fig. 9a)."""
    return 0.5 * mass * np.asarray(v) ** 2


def cycle_phase(t, frequency: float):
    """Phase in [0, 1) of each time [s] within the vibration cycle."""
    ph = np.mod(np.asarray(t) * frequency, 1.0)
    return np.where(ph > 1.0 - 1e-9, 0.0, ph)


def pdf(values, bins):
    """(bin centres, density) of ``values`` (any shape) over ``bins`` (edges)."""
    dens, edges = np.histogram(np.asarray(values).ravel(), bins=bins, density=True)
    return 0.5 * (edges[1:] + edges[:-1]), dens


def phase_pdfs(t, values, frequency: float, bins, phases=PAPER_PHASES, tol: float = 1e-3):
    """PDF of per-particle ``values`` (T, N) over the snapshots at each cycle phase.

    Returns {phase: (centres, density, n_snapshots)}; snapshots within ``tol`` of the
    phase (in cycles) count. The paper's 400 Hz snapshots of a 50 Hz drive fall
    exactly on the eighths of the cycle.
    """
    ph = cycle_phase(t, frequency)
    out = {}
    for p in phases:
        dist = np.abs(ph - p)
        sel = np.minimum(dist, 1.0 - dist) < tol
        if sel.any():
            c, d = pdf(np.asarray(values)[sel], bins)
            out[float(p)] = (c, d, int(sel.sum()))
    return out


def height_binned_pdfs(values, heights, height_edges, bins):
    """PDF of ``values`` within each height interval (h_k, h_k+1] (Fig. 7).

    values, heights: same shape (e.g. (T, N)); returns [(lo, hi, centres, density, count)].
    """
    v, h = np.asarray(values).ravel(), np.asarray(heights).ravel()
    out = []
    for lo, hi in zip(height_edges[:-1], height_edges[1:]):
        m = (h > lo) & (h <= hi) if lo > height_edges[0] else (h >= lo) & (h <= hi)
        if m.sum() > 1:
            c, d = pdf(v[m], bins)
            out.append((float(lo), float(hi), c, d, int(m.sum())))
    return out


def phase_folded(t, counts, frequency: float, n_bins: int):
    """Mean of ``counts`` (S, k) per phase bin of the cycle: (bin centres (n_bins,), (n_bins, k)).

    Used for the collision counts against phase (Fig. 8): the series' new contacts
    per interval, folded onto one cycle.
    """
    ph = cycle_phase(np.asarray(t), frequency)
    # samples on a bin edge (t f = k / n_bins in exact arithmetic) go to the bin they start
    k = np.minimum(np.floor(ph * n_bins + 1e-9).astype(int), n_bins - 1)
    c = np.asarray(counts, float).reshape(len(ph), -1)
    sums = np.zeros((n_bins, c.shape[1]))
    np.add.at(sums, k, c)
    n = np.bincount(k, minlength=n_bins)[:, None]
    return (np.arange(n_bins) + 0.5) / n_bins, sums / np.maximum(n, 1)


def polar_kinematics(x, v):
    """theta, R_xz, alpha_y, alpha_xz of each particle (Fig. 9b), each of shape x.shape[:-1].

    theta in [0, 2 pi): polar angle of (x, z) counter-clockwise from +X;
    R_xz = sqrt(x^2 + z^2) [m]; alpha_y in [0, pi]: angle between v and +Y
    (< pi/2 moving up); alpha_xz in [0, 2 pi): angle of (v_x, v_z) from +X.
    """
    x, v = np.asarray(x), np.asarray(v)
    theta = np.mod(np.arctan2(x[..., 2], x[..., 0]), 2 * np.pi)
    r = np.hypot(x[..., 0], x[..., 2])
    speed = np.linalg.norm(v, axis=-1)
    alpha_y = np.arccos(np.clip(v[..., 1] / np.maximum(speed, 1e-30), -1.0, 1.0))
    alpha_xz = np.mod(np.arctan2(v[..., 2], v[..., 0]), 2 * np.pi)
    return theta, r, alpha_y, alpha_xz


def conditional_pdfs(x, y, x_edges, y_bins):
    """PDF of ``y`` in each interval of ``x`` (Figs. 10-11): (len(x_edges) - 1, len(y_bins) - 1)."""
    x, y = np.asarray(x).ravel(), np.asarray(y).ravel()
    h, _, _ = np.histogram2d(x, y, bins=[x_edges, y_bins])
    width = np.diff(y_bins)[None, :]
    return h / np.maximum(h.sum(axis=1, keepdims=True), 1) / width


def angle_correlation(a, b):
    """Circular correlation of two angle samples [rad] (1: alpha_xz follows theta exactly)."""
    a, b = np.asarray(a).ravel(), np.asarray(b).ravel()
    return float(np.abs(np.mean(np.exp(1j * (a - b)))))


def cube_statistics(x, values, side: float, origin):
    """Mean, standard deviation and count of ``values`` (T, N) per cube of side ``side``
    and snapshot (Fig. 12, local heterogeneity of C in cubes of 2 d).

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
    /particles/fluid_force); buoyancy: (3,) [N].
    """
    v, f, b = np.asarray(v), np.asarray(fluid_force), np.asarray(buoyancy)
    p_d = np.sum(f * v, axis=-1)
    p_b = v @ b
    return p_d + p_b, p_d, p_b


__all__ = ["PAPER_PHASES", "angle_correlation", "axis_kinetic_energy", "conditional_pdfs", "cube_statistics",
           "cycle_phase", "fluid_power", "height_binned_pdfs", "kinetic_energy", "pdf", "phase_folded",
           "phase_pdfs", "polar_kinematics"]
