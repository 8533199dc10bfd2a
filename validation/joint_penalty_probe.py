"""Prototype (issue 16, docs/coupling_factors.md): the IB correction and the second projection
solved together, as an implicit penalisation with a rate fixed in physical time.

Per face with solid fraction T (from the spheres and the wall) and rigid velocity v:

    (1 + lam dt) U + dt beta_0 grad(phi) ... i.e.  U = beta U* + (1 - beta) v - dt beta grad(phi),
    beta = 1 / (1 + lam dt),   div(beta grad(phi)) = div(beta U* + (1 - beta) v) / dt,

lam dt = -ln(1 - T) sigma with the consistent blend's sigma = (nu dt/dx^2 + |U* - v| dt/dx) / sigma_ref
(so lam = -ln(1 - T)(nu/dx^2 + |U* - v|/dx) / sigma_ref [1/s] does not depend on dt), beta = 0 on
fully covered faces. A steady state of this step satisfies lam (U - v) = (the fluid's forces)
whatever dt: the penalty and the pressure cannot undo each other as the split step (blend, then
an unconstrained projection) does. The variable-coefficient Poisson equation is solved by CG
preconditioned with the constant-coefficient fast solve (PCG_IT iterations). Not part of the
package: it patches fluid.ib / fluid.ib_step and runs the layer-only probe (layer_pumping.py).

    PCG_IT=10 python validation/joint_penalty_probe.py CPD POINT [POINT ...]

POINT: a layer_pumping.py point with the consistent blend (cons_c15, cons_c5, cons_c5_dt5e-6, ...).
"""
import json
import os
import sys

sys.path.insert(0, os.path.dirname(__file__))
import vigs_jax  # noqa: F401,E402  (XLA flags first)
import jax  # noqa: E402
import jax.numpy as jnp  # noqa: E402

from vigs_jax.fluid import ib, ib_step  # noqa: E402
from vigs_jax.fluid.grid import divergence, gradient  # noqa: E402

N_IT = int(os.environ.get("PCG_IT", "10"))
_stash = {}


def correct_joint(u, grid, coeffs, visc_number, dt, sigma_ref, passes=1, rate="slip"):
    """The penalised predictor beta U* + (1 - beta) v; beta per face is stashed for the projection."""
    out, betas = [], []
    for c in range(3):
        t, r = coeffs[c]
        uc = u[c]
        # coefficients cover faces 1..n-1 along a wall axis: pad the wall face (beta 1, U stays 0)
        wall = not grid.periodic[c]
        inner = jax.lax.slice_in_dim(uc, 1, uc.shape[c], axis=c) if wall else uc
        full, part = t >= 1.0, t > 0.0
        v = r / jnp.where(part, t, 1.0)
        sigma = (visc_number + jnp.abs(inner - v) * (dt / grid.dx)) / (sigma_ref * passes)
        lam_dt = sigma * -jnp.log1p(-jnp.where(full, 0.0, t))
        beta = jnp.where(full, 0.0, 1.0 / (1.0 + lam_dt))
        new = beta * inner + (1.0 - beta) * v
        if wall:
            z = jnp.zeros_like(jax.lax.slice_in_dim(uc, 0, 1, axis=c))
            new = jnp.concatenate([z, new], axis=c)
            beta = jnp.concatenate([jnp.ones_like(z), beta], axis=c)
        out.append(new)
        betas.append(beta)
    _stash["beta"] = betas
    return tuple(out)


def project(u, grid, solve, dt, source=None):
    beta = _stash["beta"]

    def a_op(q):
        return -divergence(tuple(beta[c] * g for c, g in enumerate(gradient(q, grid))), grid)

    def m_inv(r):
        return -solve(r)

    b = -divergence(u, grid) / dt
    phi = m_inv(b)
    r = b - a_op(phi)
    z = m_inv(r)
    rz = jnp.vdot(r, z)

    def body(_, c):
        phi, r, z, p, rz = c
        ap = a_op(p)
        al = rz / jnp.vdot(p, ap)
        phi = phi + al * p
        r = r - al * ap
        z = m_inv(r)
        rz2 = jnp.vdot(r, z)
        return phi, r, z, z + (rz2 / rz) * p, rz2

    phi, r, *_ = jax.lax.fori_loop(0, N_IT, body, (phi, r, z, z, rz))
    g = gradient(phi, grid)
    return tuple(u[c] - dt * beta[c] * g[c] for c in range(3)), phi


ib.correct_velocity_consistent = correct_joint
ib_step.project = project

if __name__ == "__main__":
    from layer_pumping import pumping
    for name in sys.argv[2:]:
        row = pumping(int(sys.argv[1]), name)
        row.update(pcg_it=N_IT, scheme="joint_penalty")
        print(json.dumps(row), flush=True)
