"""Where the implicit IB correction's time goes (issue 16, item 6): its PCG on the paper grid.

fluid/ib_implicit.py weighted_projection solves div(beta grad phi) = div(u)/dt by conjugate
gradients preconditioned with the constant-coefficient fast solve (fluid/pressure.py). At
120 x 160 x 120 cells (the paper scene at d/8), float32, random fields and beta in [0, 1],
this times, best of N after a warm-up, in one process:

  * the parts: one fast solve, the weighted operator -div(beta grad q), one dot product;
  * the whole weighted projection with 0, 1, 3 and 10 PCG iterations (0: the start alone);
  * the fast solve's three contractions, each alone (the middle axis is a batched product);
  * two variants of the fast solve with the same result: the middle contraction made a plain
    product by a transpose, and the even/odd folding of the 1-D operators (each is
    centro-symmetric, so its eigenvectors are even or odd and every product halves).

    python benchmarks/profile_pcg.py [--shape 120 160 120] [--repeats 7]
"""
from __future__ import annotations

import argparse
import json

from _timing import best_time, machine_meta  # benchmarks/ is on sys.path when run as a script


def transposed_solver(grid, dtype):
    """The fast solve with the middle axis contracted as a leading-axis product after a
    transpose (the spectrum kept transposed between the two halves)."""
    import jax
    import jax.numpy as jnp
    import numpy as np

    from vigs_jax.fluid.pressure import inverse_spectrum, laplacian_matrices

    lam, vec = zip(*map(np.linalg.eigh, laplacian_matrices(grid)))
    inv = inverse_spectrum(lam, grid, dtype)
    inv_t = np.ascontiguousarray(inv.transpose(1, 0, 2))
    fwd = [np.ascontiguousarray(v.T).astype(dtype) for v in vec]
    back = [v.astype(dtype) for v in vec]
    hi = jax.lax.Precision.HIGHEST

    def lead(m, x):
        return jnp.dot(m, x.reshape(x.shape[0], -1), precision=hi).reshape(x.shape)

    def trail(m, x):
        return jnp.dot(x.reshape(-1, x.shape[-1]), m.T, precision=hi).reshape(x.shape)

    def solve(rhs):
        y = trail(fwd[2], lead(fwd[0], rhs))
        y = lead(fwd[1], jnp.transpose(y, (1, 0, 2))) * inv_t
        y = jnp.transpose(lead(back[1], y), (1, 0, 2))
        return trail(back[2], lead(back[0], y))

    return solve


def folded_solver(grid, dtype):
    """The fast solve with each axis's 1-D operator split into its even and odd halves
    (even n only): half the multiply-adds, one fold and one unfold pass per axis."""
    import jax
    import jax.numpy as jnp
    import numpy as np

    from vigs_jax.fluid.pressure import inverse_spectrum, laplacian_matrices

    lams, ws = [], []
    for m in laplacian_matrices(grid):
        h = m.shape[0] // 2
        j = np.eye(h)[::-1]
        ls, vs = np.linalg.eigh(m[:h, :h] + m[:h, h:] @ j)
        ld, vd = np.linalg.eigh(m[:h, :h] - m[:h, h:] @ j)
        lams.append(np.concatenate([ls, ld]))
        ws.append(np.stack([vs, vd]) / np.sqrt(2.0))
    inv = inverse_spectrum(lams, grid, dtype)
    fwd = [np.ascontiguousarray(np.swapaxes(w, 1, 2)).astype(dtype) for w in ws]
    back = [w.astype(dtype) for w in ws]
    hi = jax.lax.Precision.HIGHEST
    eqs = ("kij,kjbc->kibc", "kij,akjc->akic", "kij,abkj->abki")

    def fold(x, a):
        n = x.shape[a]
        top = jax.lax.slice_in_dim(x, 0, n // 2, axis=a)
        bot = jnp.flip(jax.lax.slice_in_dim(x, n // 2, n, axis=a), axis=a)
        return jnp.stack([top + bot, top - bot], axis=a)

    def unfold(z, a):
        s, d = jax.lax.index_in_dim(z, 0, a, False), jax.lax.index_in_dim(z, 1, a, False)
        return jnp.concatenate([s + d, jnp.flip(s - d, axis=a)], axis=a)

    def split(x, a):
        sh = list(x.shape)
        return x.reshape(sh[:a] + [2, sh[a] // 2] + sh[a + 1:])

    def solve(rhs):
        y = rhs
        for a in range(3):
            y = jnp.einsum(eqs[a], fwd[a], fold(y, a), precision=hi).reshape(rhs.shape)
        y = y * inv
        for a in range(3):
            y = unfold(jnp.einsum(eqs[a], back[a], split(y, a), precision=hi), a)
        return y

    return solve


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--shape", type=int, nargs=3, default=[120, 160, 120])
    ap.add_argument("--repeats", type=int, default=7)
    ap.add_argument("--json", default=None)
    args = ap.parse_args()

    import vigs_jax  # noqa: F401  (XLA flags)
    import jax
    import jax.numpy as jnp
    import numpy as np

    from vigs_jax.fluid.grid import Grid, divergence, gradient
    from vigs_jax.fluid.ib_implicit import weighted_projection
    from vigs_jax.fluid.pressure import poisson_solver

    shape = tuple(args.shape)
    grid = Grid(shape, 1.25e-3)
    solve = poisson_solver(grid, "float32")
    rng = np.random.default_rng(0)
    u = tuple(jnp.asarray(rng.standard_normal(shape), jnp.float32).at[(slice(None),) * c + (0,)].set(0.0)
              for c in range(3))
    beta = tuple(jnp.asarray(np.clip(rng.uniform(-0.5, 1.5, shape), 0, 1), jnp.float32) for _ in range(3))
    p = jnp.asarray(rng.standard_normal(shape), jnp.float32)
    n = args.repeats

    def ms(fn, *a):
        return round(1e3 * best_time(fn, *a, repeats=n), 2)

    row = {"shape": shape, **machine_meta()}
    row["fast_solve_ms"] = ms(jax.jit(solve), p)
    row["weighted_operator_ms"] = ms(jax.jit(
        lambda q, b: -divergence(tuple(b[c] * g for c, g in enumerate(gradient(q, grid))), grid)), p, beta)
    row["dot_ms"] = ms(jax.jit(jnp.vdot), p, p)
    for it in (0, 1, 3, 10):
        f = jax.jit(lambda u, b, it=it: weighted_projection(u, b, grid, solve, 1e-4, it)[0])
        row[f"weighted_projection_{it}_ms"] = ms(f, u, beta)
    n0, n1, n2 = shape
    mats = [jnp.asarray(rng.standard_normal((k, k)), jnp.float32) for k in shape]
    hi = jax.lax.Precision.HIGHEST
    row["contract_axis0_ms"] = ms(jax.jit(lambda x: jnp.dot(mats[0], x.reshape(n0, -1), precision=hi)), p)
    row["contract_axis1_ms"] = ms(jax.jit(lambda x: jnp.einsum("jb,abc->ajc", mats[1], x, precision=hi)), p)
    row["contract_axis2_ms"] = ms(jax.jit(lambda x: jnp.dot(x.reshape(-1, n2), mats[2].T, precision=hi)), p)
    row["copy_pass_ms"] = ms(jax.jit(lambda x: 2.0 * x), p)
    q = p - jnp.mean(p)
    ref = jax.jit(solve)(q)
    for name, make in (("transposed", transposed_solver), ("folded", folded_solver)):
        if name == "folded" and any(k % 2 for k in shape):
            continue
        alt = jax.jit(make(grid, "float32"))
        row[f"{name}_solve_ms"] = ms(alt, p)
        row[f"{name}_max_rel_diff"] = float(jnp.max(jnp.abs(alt(q) - ref)) / jnp.max(jnp.abs(ref)))
        row["fast_solve_again_ms"] = ms(jax.jit(solve), p)  # side by side: the machine drifts
    print(json.dumps(row, indent=1))
    if args.json:
        with open(args.json, "w") as f:
            json.dump(row, f, indent=1)


if __name__ == "__main__":
    main()
