"""The liquid's mean flow structure from the field snapshots of an immersed run.

The container is axisymmetric about Y, so the time-averaged liquid velocity is
averaged over the azimuth into (r, y) bins of one cell: mean radial velocity
u_r(r, y) and axial velocity u_y(r, y). Their Stokes stream function
psi(r, y) = integral_0^r u_y(r', y) r' dr' (u_y = (1/r) dpsi/dr) has closed
contours around each convection roll; the roll's centre is its extremum and the
sign gives the sense (psi > 0: up at the axis, down at the wall).
"""
from __future__ import annotations

import numpy as np


def axisymmetric_mean(velocity, alpha, dx: float, origin, radius: float, fluid_only: bool = True):
    """Azimuthal and time average of the liquid velocity.

    Args:
      velocity: (T, nx, ny, nz, 3) cell-centred velocity [m/s]; alpha: (T, nx, ny, nz)
        fluid fraction; dx [m]; origin (3,) [m]; radius R [m].
      fluid_only: weight each cell by its fluid fraction (so particle interiors,
        which move with the particles, do not count as liquid).
    Returns:
      r (nr,) bin centres [m], y (ny,) [m], u_r (nr, ny), u_y (nr, ny) [m/s].
    """
    t, nx, ny, nz, _ = velocity.shape
    x = origin[0] + (np.arange(nx) + 0.5) * dx
    z = origin[2] + (np.arange(nz) + 0.5) * dx
    y = origin[1] + (np.arange(ny) + 0.5) * dx
    xx, zz = np.meshgrid(x, z, indexing="ij")
    rr = np.hypot(xx, zz)
    nr = int(np.floor(radius / dx))
    rbin = np.minimum((rr / dx).astype(int), nr)  # nr = outside
    w = alpha if fluid_only else np.ones_like(alpha)
    w = w.sum(axis=0)  # (nx, ny, nz)
    vx = (velocity[..., 0] * (alpha if fluid_only else 1.0)).sum(axis=0)
    vy = (velocity[..., 1] * (alpha if fluid_only else 1.0)).sum(axis=0)
    vz = (velocity[..., 2] * (alpha if fluid_only else 1.0)).sum(axis=0)
    with np.errstate(invalid="ignore", divide="ignore"):
        cos, sin = np.where(rr > 0, xx / rr, 0.0), np.where(rr > 0, zz / rr, 0.0)
    vr = vx * cos[:, None, :] + vz * sin[:, None, :]
    u_r, u_y = np.zeros((nr, ny)), np.zeros((nr, ny))
    for k in range(nr):
        m = rbin == k
        ws = (w * m[:, None, :]).sum(axis=(0, 2))
        u_r[k] = (vr * m[:, None, :]).sum(axis=(0, 2)) / np.maximum(ws, 1e-30)
        u_y[k] = (vy * m[:, None, :]).sum(axis=(0, 2)) / np.maximum(ws, 1e-30)
    return (np.arange(nr) + 0.5) * dx, y, u_r, u_y


def stream_function(r, u_y, dx: float):
    """psi(r, y) = integral_0^r u_y r' dr' [m^3/s / (2 pi)], shape of u_y."""
    return np.cumsum(u_y * r[:, None], axis=0) * dx


def roll_summary(path, t_from: float = 0.0, above: float | None = None) -> dict:
    """Mean-flow rolls of an immersed run file: the stream-function extremum above
    ``above`` [m] (default 5 d above the layer's mean height) and its sense."""
    from ..outputs import open_run

    with open_run(path) as run:
        cfg = run.config
        tf = run.field_times
        sel = np.flatnonzero(tf >= t_from - 1e-12)
        if sel.size == 0:
            raise ValueError(f"{path}: no field snapshots at t >= {t_from}")
        fields = run.fields(sel[0], sel[-1] + 1)
        vel, alpha = fields["velocity"], fields["alpha"]
        g = run.static["grid"]
        dx, origin = g["dx"], g["origin"]
    sc = cfg.scene_section
    d = sc.particles.diameter
    radius = sc.container.radius
    base = sc.wall.height if sc.wall.enabled else 0.0
    above = base + 5 * d if above is None else above
    r, y, u_r, u_y = axisymmetric_mean(vel, alpha, dx, origin, radius)
    psi = stream_function(r, u_y, dx)
    hi = y > above
    sub = np.abs(psi[:, hi])
    k, j = np.unravel_index(np.argmax(sub), sub.shape)
    centre_psi = float(psi[:, hi][k, j])
    # the axial velocity on the axis above 5 d: > 0 means liquid rises at the centre
    axis_uy = float(np.mean(u_y[0, hi]))
    return {"snapshots": int(sel.size), "window_s": [float(tf[sel[0]]), float(tf[sel[-1]])],
            "roll_centre_r_over_d": float(r[k] / d), "roll_centre_height_over_d": float((y[hi][j] - base) / d),
            "psi_extremum_m3_s": centre_psi, "sense": "up at the axis" if centre_psi > 0 else "down at the axis",
            "axis_mean_uy_above_5d_m_s": axis_uy,
            "max_mean_speed_above_5d_m_s": float(np.sqrt(u_r[:, hi] ** 2 + u_y[:, hi] ** 2).max())}
