"""Validation cases of the Boussinesq solver with published or analytic answers.

Both run the production step (:func:`boussinesq.make_step`) in dimensionless
units (L = kappa = dT = 1, so times are in L^2/kappa) on a one-cell periodic slab
along Z (a 2-D problem on the 3-D grid). tests/test_natconv.py runs them small,
validation/natural_convection.py converged and writes docs/natural_convection.md.
"""
from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np

from . import boussinesq as bq
from .grid import Grid
from .pressure import poisson_solver

# de Vahl Davis (1983), Int. J. Numer. Meth. Fluids 3, 249, Table: benchmark solution
# of the differentially heated square cavity at Pr = 0.71: mean Nusselt number and the
# maxima of u on the vertical and of v on the horizontal mid-line (units kappa / L).
DE_VAHL_DAVIS = {1e3: {"Nu": 1.118, "u_max": 3.649, "v_max": 3.697},
                 1e4: {"Nu": 2.243, "u_max": 16.178, "v_max": 19.617},
                 1e5: {"Nu": 4.519, "u_max": 34.73, "v_max": 68.59}}

# Rayleigh-Benard between rigid plates: Ra_c = 1707.76 at k_c = 3.117 (Reid & Harris 1958);
# at the k = pi of a box two layers wide the neutral Ra is 1707.9 (rb_marginal_ra).
RA_C = 1707.76


def _coefficients(ra: float, pr: float, gamma: float = 1.0, dtype=jnp.float64):
    return bq.Coefficients(nu=jnp.asarray(pr, dtype), kappa=jnp.asarray(1.0, dtype),
                           beta=jnp.asarray(ra * pr, dtype), g=jnp.asarray([0.0, -1.0, 0.0], dtype),
                           t_ref=jnp.asarray(0.5, dtype), gamma=jnp.asarray(gamma, dtype))


def _scan(step, co, dt, chunk):
    @jax.jit
    def run(f):
        def body(f, _):
            f = step(f, co, dt)
            return f, jnp.max(jnp.abs(f.u[1]))
        return jax.lax.scan(body, f, None, length=chunk)
    return run


def cavity(ra: float, n: int, pr: float = 0.71, t_end: float = 0.35, chunk: int = 500, dtype=jnp.float64) -> dict:
    """Differentially heated square cavity (de Vahl Davis 1983): hot left wall (T = 1),
    cold right wall (T = 0), adiabatic top and bottom, full Boussinesq equations.

    Returns the mean Nusselt numbers of the hot and cold walls (second-order one-sided
    wall gradients), the mid-line velocity maxima, the steady residual max|dT/dt|
    (units dT kappa / L^2) and the benchmark values.
    """
    grid = Grid((n, n, 1), 1.0 / n, periodic=(False, False, True))
    th = bq.Thermal(walls=((1.0, 0.0), (None, None), (None, None)), inertia=True)
    co = _coefficients(ra, pr, dtype=dtype)
    step = bq.make_step(grid, th, poisson_solver(grid, np.dtype(dtype).name))
    dt = float(bq.stable_dt(grid, pr, 1.0, 0.5 * np.sqrt(ra)))   # |v|max ~ 0.22 sqrt(Ra) in the benchmark
    z = jnp.zeros(grid.shape, dtype)
    f = bq.Flow(u=(z, z, z), p=z, T=jnp.asarray(bq.conduction_profile(grid, 0, 1.0, 0.0), dtype))
    run = _scan(step, co, dt, chunk)
    steps = 0
    while steps * dt < t_end:
        f, _ = run(f)
        steps += chunk
    res = float(jnp.max(jnp.abs(step(f, co, dt).T - f.T))) / dt
    nu_hot = -float(jnp.mean(bq.wall_gradient(f.T, grid, 0, 0, 1.0)))
    nu_cold = float(jnp.mean(bq.wall_gradient(f.T, grid, 0, 1, 0.0)))
    ux, uy = np.asarray(f.u[0])[..., 0], np.asarray(f.u[1])[..., 0]
    # u on the vertical mid-line x = 1/2 (a face line for even n), v on y = 1/2
    u_mid = ux[n // 2, :] if n % 2 == 0 else 0.5 * (ux[n // 2, :] + ux[n // 2 + 1, :])
    v_mid = uy[:, n // 2] if n % 2 == 0 else 0.5 * (uy[:, n // 2] + uy[:, n // 2 + 1])
    ref = DE_VAHL_DAVIS.get(float(ra))
    return {"Ra": ra, "n": n, "Nu_hot": nu_hot, "Nu_cold": nu_cold, "u_max": float(np.max(u_mid)),
            "v_max": float(np.max(v_mid)), "residual": res, "t": steps * dt, "steps": steps,
            "reference": ref, "Nu_error": None if ref is None else nu_hot / ref["Nu"] - 1.0}


def rb_growth_rate(ra: float, ny: int, t_end: float = 1.5, amplitude: float = 1e-4, chunk: int = 250,
                   dtype=jnp.float64) -> dict:
    """Growth rate [kappa / L^2] of the k = pi roll between rigid plates (hot bottom
    T = 1, cold top T = 0) at infinite Prandtl number (inertia off).

    Box: 2 x 1 (one wavelength at k = pi), periodic in X, ny cells in height. The
    conduction profile plus amplitude cos(pi x) sin(pi y) is integrated to t_end;
    sigma is the slope of log max|v| over the second half. sigma changes sign at
    the discrete neutral Ra (exchange of stabilities: the marginal state is steady,
    the same for every Prandtl number).
    """
    dx = 1.0 / ny
    grid = Grid((2 * ny, ny, 1), dx, periodic=(True, False, True))
    th = bq.Thermal(walls=((None, None), (1.0, 0.0), (None, None)), inertia=False)
    co = _coefficients(ra, 1.0, dtype=dtype)
    step = bq.make_step(grid, th, poisson_solver(grid, np.dtype(dtype).name))
    dt = float(bq.stable_dt(grid, 1.0, 1.0))
    x = (np.arange(2 * ny) + 0.5) * dx
    y = (np.arange(ny) + 0.5) * dx
    T0 = bq.conduction_profile(grid, 1, 1.0, 0.0) + amplitude * (np.cos(np.pi * x)[:, None]
                                                                 * np.sin(np.pi * y)[None, :])[..., None]
    z = jnp.zeros(grid.shape, dtype)
    f = bq.Flow(u=(z, z, z), p=z, T=jnp.asarray(T0, dtype))
    run = _scan(step, co, dt, chunk)
    amps = []
    for _ in range(max(1, int(round(t_end / (chunk * dt))))):
        f, a = run(f)
        amps.append(np.asarray(a))
    a = np.concatenate(amps)
    t = dt * (np.arange(len(a)) + 1)
    late = t > t[-1] / 2
    sigma = float(np.polyfit(t[late], np.log(a[late]), 1)[0])
    return {"Ra": ra, "ny": ny, "sigma": sigma, "v_max_end": float(a[-1]), "steps": len(a)}


def rb_onset(ny: int, ras=(1650.0, 1700.0, 1750.0), **kw) -> dict:
    """Discrete neutral Ra: the root of a fit of sigma(Ra) through the growth rates at ``ras``."""
    s = [rb_growth_rate(r, ny, **kw)["sigma"] for r in ras]
    c = np.polyfit(ras, s, min(2, len(ras) - 1))
    roots = np.roots(c).real
    near = roots[np.argmin(np.abs(roots - RA_C))]
    return {"ny": ny, "Ra": list(ras), "sigma": s, "Ra_c": float(near), "error": float(near) / RA_C - 1.0}


def rb_marginal_ra(k: float, n: int = 800) -> float:
    """Neutral Ra of rigid-rigid Rayleigh-Benard at wavenumber k: the linear-stability
    eigenproblem (D^2 - k^2)^2 W = Ra k^2 theta, (D^2 - k^2) theta = -W with
    W = DW = theta = 0 at both plates, by second-order differences on n nodes
    (1707.74 at k = 3.117 for n = 800; host, numpy/scipy)."""
    import scipy.linalg as sl

    h = 1.0 / (n + 1)
    eye = np.eye(n)
    d2 = (np.diag(-2.0 * np.ones(n)) + np.diag(np.ones(n - 1), 1) + np.diag(np.ones(n - 1), -1)) / h**2
    d4 = (np.diag(6.0 * np.ones(n)) + np.diag(-4.0 * np.ones(n - 1), 1) + np.diag(-4.0 * np.ones(n - 1), -1)
          + np.diag(np.ones(n - 2), 2) + np.diag(np.ones(n - 2), -2))
    d4[0, 0] += 1.0      # clamped: W = 0 on the plate, ghost W_-1 = W_1 (DW = 0)
    d4[-1, -1] += 1.0
    d4 /= h**4
    l4 = d4 - 2 * k**2 * d2 + k**4 * eye
    m = -k**2 * np.linalg.solve(d2 - k**2 * eye, eye)
    ev = sl.eigvals(l4, m)
    ev = ev[np.isfinite(ev)].real
    return float(ev[ev > 0].min())


__all__ = ["DE_VAHL_DAVIS", "RA_C", "cavity", "rb_growth_rate", "rb_marginal_ra", "rb_onset"]
