"""Pressure Poisson solves and the projection onto divergence-free fields.

The discrete operator is exactly ``divergence(gradient(p))`` of grid.py: per
axis the 1-D three-point Laplacian with zero normal gradient at walls (even
ghosts) or wrapped around (periodic). It is inverted exactly by fast
diagonalisation as in jax-cfd (``fast_diagonalization.pseudoinverse``,
eigenvectors of the 1-D matrices applied as dense matrix products, here without
jax-cfd's transposes), which drops the null space (the mean of p). At
120x160x120 in float32 on 2 cores an FFT-based DCT-II inverse of the same
operator (jax.scipy.fft.dct) took 184 ms against 42 ms for jax-cfd's products,
so the matrix products stay (20 ms per solve now, see poisson_solver).
"""
from __future__ import annotations

import functools

import jax
import jax.numpy as jnp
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


def inverse_spectrum(lams, grid: Grid, dtype) -> np.ndarray:
    """1 / (lam_0 + lam_1 + lam_2) over the grid from the three axes' 1-D eigenvalues
    [m^2], 0 on the null space (|sum| below the cutoff)."""
    # Cutoff relative to the spectrum: jax-cfd's default (10 eps, absolute) keeps
    # the round-off "zero" eigenvalue of the closed box (~1e-16 |lambda_max|) and
    # inverts it, amplifying the rhs's round-off mean into a divergence residual
    # of ~1e-5 (measured on a 20x40x20 box). The smallest true eigenvalue is
    # ~(pi/2n)^2/3 of the largest, 3e-5 at n = 160, far above this cutoff.
    cutoff = 1e-10 * 12.0 / grid.dx**2
    total = lams[0][:, None, None] + lams[1][None, :, None] + lams[2][None, None, :]
    with np.errstate(divide="ignore"):
        return np.where(np.abs(total) > cutoff, 1.0 / total, 0.0).astype(dtype)


@functools.lru_cache(maxsize=32)
def poisson_solver(grid: Grid, dtype: str):
    """A function ``rhs (shape) -> p (shape)`` solving lap(p) = rhs (mean-free p).

    The compatible part of ``rhs`` is inverted; its mean (the null space of the
    closed-box operator) is discarded.

    Fast diagonalisation as jax-cfd's ``fast_diagonalization.pseudoinverse``
    (matmul implementation): the eigenvectors of each axis's 1-D matrix (from
    ``numpy.linalg.eigh``, as jax-cfd) applied along that axis, the summed
    eigenvalues inverted, and back. jax-cfd contracts each axis with a tensordot
    that moves it last, so XLA transposes the whole grid before each of the six
    matrix products; here every product contracts its axis in place (leading axis:
    one GEMM; middle axis: a batched one; last axis: one GEMM), which took 20-21 ms
    per solve against 26.5-27 ms at 120x160x120 in float32 on 2 cores (side by
    side), with identical results. tests/test_fluid.py checks it against jax-cfd's
    function and a dense least-squares solve.
    """
    dtype = np.dtype(dtype)
    lam, vec = zip(*map(np.linalg.eigh, laplacian_matrices(grid)))
    inv = inverse_spectrum(lam, grid, dtype)
    # numpy constants: embedded in whatever program first calls the solver
    fwd = [np.ascontiguousarray(v.T).astype(dtype) for v in vec]
    back = [v.astype(dtype) for v in vec]
    hi = jax.lax.Precision.HIGHEST

    def along_axes(x, mats):
        n0, n1, n2 = x.shape
        x = jnp.dot(mats[0], x.reshape(n0, n1 * n2), precision=hi).reshape(n0, n1, n2)
        x = jnp.einsum("jb,abc->ajc", mats[1], x, precision=hi)
        return jnp.dot(x.reshape(n0 * n1, n2), mats[2].T, precision=hi).reshape(n0, n1, n2)

    def solve(rhs):
        return along_axes(along_axes(rhs, fwd) * inv, back)

    return solve


def jax_cfd_solver(grid: Grid, dtype: str):
    """jax-cfd's own ``fast_diagonalization.pseudoinverse`` of the same operator and
    cutoff (the reference for :func:`poisson_solver`)."""
    from ._jaxcfd import fast_diagonalization

    with jax.ensure_compile_time_eval():
        return fast_diagonalization.pseudoinverse(laplacian_matrices(grid), np.dtype(dtype), hermitian=True,
                                                  implementation="matmul", cutoff=1e-10 * 12.0 / grid.dx**2)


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
