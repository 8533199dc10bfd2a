"""Pressure Poisson solves and the projection onto divergence-free fields.

The discrete operator is exactly ``divergence(gradient(p))`` of grid.py: per
axis the 1-D three-point Laplacian with zero normal gradient at walls (even
ghosts) or wrapped around (periodic). It is inverted exactly by jax-cfd's fast
diagonalisation (``fast_diagonalization.pseudoinverse``, eigenvectors of the 1-D
matrices applied as dense matrix products), which drops the null space (the mean
of p). Measured at 120x160x120 in float32 on 2 cores: 42 ms per solve; an
FFT-based DCT-II inverse of the same operator (jax.scipy.fft.dct) took 184 ms,
so the matrix products stay.
"""
from __future__ import annotations

import functools

import jax
import numpy as np

from .grid import Grid, divergence, gradient


def laplacian_matrices(grid: Grid) -> list[np.ndarray]:
    """The 1-D Laplacian of each axis as a dense (n, n) matrix [1/m^2]."""
    from ._jaxcfd import array_utils

    mats = []
    for a, n in enumerate(grid.shape):
        if n == 1 and grid.periodic[a]:   # one periodic cell: a 2-D slab, no variation along a
            mats.append(np.zeros((1, 1)))
            continue
        m = array_utils.laplacian_matrix(n, grid.dx)
        if not grid.periodic[a]:  # even ghost: drop the wrap, the diagonal gains +1/dx^2
            m[0, -1] = m[-1, 0] = 0.0
            m[0, 0] += 1.0 / grid.dx**2
            m[-1, -1] += 1.0 / grid.dx**2
        mats.append(m)
    return mats


@functools.lru_cache(maxsize=32)
def poisson_solver(grid: Grid, dtype: str):
    """A function ``rhs (shape) -> p (shape)`` solving lap(p) = rhs (mean-free p).

    The compatible part of ``rhs`` is inverted; its mean (the null space of the
    closed-box operator) is discarded.
    """
    dtype = np.dtype(dtype)
    from ._jaxcfd import fast_diagonalization

    # jax-cfd builds its eigenvector arrays eagerly; keep them concrete (this
    # function is cached and may first be called inside a trace).
    # Cutoff relative to the spectrum: jax-cfd's default (10 eps, absolute) keeps
    # the round-off "zero" eigenvalue of the closed box (~1e-16 |lambda_max|) and
    # inverts it, amplifying the rhs's round-off mean into a divergence residual
    # of ~1e-5 (measured on a 20x40x20 box). The smallest true eigenvalue is
    # ~(pi/2n)^2/3 of the largest, 3e-5 at n = 160, far above this cutoff.
    lam_max = 12.0 / grid.dx**2
    with jax.ensure_compile_time_eval():
        return fast_diagonalization.pseudoinverse(laplacian_matrices(grid), dtype, hermitian=True,
                                                  implementation="matmul", cutoff=1e-10 * lam_max)


def project(u, grid: Grid, solve, dt, source=None):
    """Helmholtz projection: returns (u - dt grad(phi), phi), lap(phi) = (div(u) + source)/dt.

    ``u``: face field (3 arrays, shape) [m/s]; ``dt`` [s]; ``source``: optional
    cell field [1/s] (CFDEM's d(alpha)/dt), so that div(u_new) = -source;
    ``phi`` is the kinematic pressure increment [m^2/s^2] (multiply by rho for Pa).
    """
    rhs = divergence(u, grid) if source is None else divergence(u, grid) + source
    phi = solve(rhs / dt)
    g = gradient(phi, grid)
    return tuple(u[c] - dt * g[c] for c in range(3)), phi
