"""The implicit immersed-boundary correction (fluid.ib_forcing: implicit, fluid/ib_implicit.py):
its weighted projection against the plain projection and a dense solve, rigid solids and a
divergence-free field after it, a penalty rate that does not depend on dt_f, and its errors."""
import jax.numpy as jnp
import numpy as np
import pytest

from vigs_jax import config
from vigs_jax.fluid import ib, ib_implicit, ib_step
from vigs_jax.fluid.grid import Grid, divergence, gradient
from vigs_jax.fluid.pressure import poisson_solver, project
from vigs_jax.fluid.cases import _hydro


def _field(grid, seed):
    rng = np.random.default_rng(seed)
    u = []
    for c in range(3):
        a = rng.normal(size=grid.shape)
        if not grid.periodic[c]:
            a[(slice(None),) * c + (0,)] = 0.0  # the wall face
        u.append(jnp.asarray(a))
    return tuple(u)


def test_unit_weights_give_the_plain_projection():
    grid = Grid((6, 8, 5), 0.1)
    solve = poisson_solver(grid, "float64")
    u = _field(grid, 0)
    beta = tuple(jnp.ones_like(c) for c in u)
    want, phi_want = project(u, grid, solve, 0.01)
    got, phi, _, rel, _ = ib_implicit.weighted_projection(u, beta, grid, solve, 0.01, 3)
    for a, b in zip(got, want):
        np.testing.assert_allclose(np.asarray(a), np.asarray(b), atol=1e-10)
    np.testing.assert_allclose(np.asarray(phi), np.asarray(phi_want), atol=1e-10)
    assert float(rel) < 1e-10


def _random_problem():
    """A 4 x 5 x 4 closed box, a random field and beta in [0.02, 1]: (grid, solve, u, beta, dt)."""
    grid = Grid((4, 5, 4), 0.1)
    rng = np.random.default_rng(2)
    beta = tuple(jnp.asarray(rng.uniform(0.02, 1.0, grid.shape)) for _ in range(3))
    return grid, poisson_solver(grid, "float64"), _field(grid, 1), beta, 0.01


def test_weighted_projection_equals_a_dense_solve():
    """div(beta grad phi) = div(u)/dt with beta in [0.02, 1] on a 4 x 5 x 4 closed box:
    PCG (40 iterations) against the dense least-squares solution, and div U = 0 after it."""
    grid, solve, u, beta, dt = _random_problem()
    n = int(np.prod(grid.shape))

    def a_op(q):
        return -divergence(tuple(beta[c] * g for c, g in enumerate(gradient(q, grid))), grid)

    mat = np.stack([np.asarray(a_op(jnp.asarray(e.reshape(grid.shape)))).ravel() for e in np.eye(n)], 1)
    b = -np.asarray(divergence(u, grid)).ravel() / dt
    phi_dense = np.linalg.lstsq(mat, b, rcond=None)[0]
    got, phi, _, rel, _ = ib_implicit.weighted_projection(u, beta, grid, solve, dt, 40)
    dphi = np.asarray(phi).ravel() - phi_dense
    np.testing.assert_allclose(dphi - dphi.mean(), 0.0, atol=1e-8 * np.abs(phi_dense).max())
    assert float(rel) < 1e-9
    assert float(jnp.max(jnp.abs(divergence(got, grid)))) < 1e-8 * float(jnp.max(jnp.abs(divergence(u, grid))))


def test_sphere_faces_are_rigid_and_the_field_divergence_free():
    """A sphere (d = 6 dx) translating and spinning in a closed box of liquid at rest: after
    one implicit correction its fully covered faces carry its rigid velocity exactly and the
    field is divergence-free to the PCG's residual (100 iterations: 4e-2 after 10, 1e-3 after
    30, 2e-9 after 100; measured)."""
    grid = Grid((14, 16, 14), 0.01, origin=(-0.07, 0.0, -0.07))
    solve = poisson_solver(grid, "float64")
    x = jnp.asarray([[0.003, 0.081, -0.002]])
    v, w = jnp.asarray([[0.1, -0.2, 0.05]]), jnp.asarray([[3.0, -1.0, 2.0]])
    geom = ib_step.geometry(grid, x, v, w, 0.03, jnp.zeros(grid.shape))
    u = tuple(jnp.zeros(grid.shape) for _ in range(3))
    u_c, beta = ib_implicit.penalised_velocity(u, grid, geom.coeffs, 1e-6 * 0.01 / 0.01**2, 0.01, ib.SIGMA_REF)
    out, _, _, rel, _ = ib_implicit.weighted_projection(u_c, beta, grid, solve, 0.01, 120)
    div0 = float(jnp.max(jnp.abs(divergence(u_c, grid))))
    assert float(jnp.max(jnp.abs(divergence(out, grid)))) < 1e-6 * div0 and float(rel) < 1e-6
    rigid = ib.correct_velocity(u, grid, geom.coeffs)  # T = 1 faces: the rigid velocity
    for c in range(3):
        full = np.asarray(beta[c]) == 0.0
        assert full.sum() >= 30
        np.testing.assert_allclose(np.asarray(out[c])[full], np.asarray(rigid[c])[full], atol=1e-14)


def test_penalty_rate_is_fixed_in_physical_time():
    """lam = (1/beta - 1)/dt on the partial faces is the same at dt and dt/7 (same field)."""
    grid = Grid((10, 12, 10), 0.01, origin=(-0.05, 0.0, -0.05))
    x = jnp.asarray([[0.001, 0.06, 0.002]])
    geom = ib_step.geometry(grid, x, jnp.asarray([[0.0, 0.3, 0.0]]), jnp.zeros((1, 3)), 0.02, jnp.zeros(grid.shape))
    u = _field(grid, 3)
    lam = []
    for dt in (7e-4, 1e-4):
        _, beta = ib_implicit.penalised_velocity(u, grid, geom.coeffs, 1e-6 * dt / 0.01**2, dt, ib.SIGMA_REF)
        b = np.asarray(beta[1])
        part = (b > 0.0) & (b < 1.0)
        lam.append(np.where(part, (1.0 / np.where(part, b, 1.0) - 1.0) / dt, 0.0))
    assert part.sum() > 20
    np.testing.assert_allclose(lam[0], lam[1], rtol=1e-9)


def test_bad_combinations_name_the_key():
    for over, key in [({"ib_forcing": "implicit", "ib_iterations": 3}, "fluid.ib_iterations"),
                      ({"ib_forcing": "implicit", "ddt_voidfraction": True}, "fluid.ddt_voidfraction"),
                      ({"ib_solver_iterations": 0}, "fluid.ib_solver_iterations")]:
        with pytest.raises(config.ConfigError) as e:
            config.load("demo_vigs", {"fluid": over})
        assert key in str(e.value) and "must be" in str(e.value), str(e.value)
    grid = Grid((6, 8, 6), 0.01, origin=(-0.03, 0.0, -0.03))
    h = _hydro(grid, jnp.zeros((1, 3)), 0.01, None, jnp.float64)
    with pytest.raises(ValueError, match="iterations = 2"):
        ib_step.ib_fluid_step(grid, h, jnp.zeros((1, 3)), jnp.zeros((1, 3)), jnp.zeros((1, 3)), 0.01, 1000.0,
                              1e-6, 1e-4, forcing="implicit", iterations=2)


def test_split_coefficients_add_up_to_the_whole():
    """forcing "implicit" splits the correction into the free spheres' (blended) and the
    prescribed spheres' + wall's (penalised): for spheres apart from each other and the
    wall the two sets of T and R add up to the whole set's."""
    grid = Grid((12, 14, 12), 0.01, origin=(-0.06, 0.0, -0.06))
    x = jnp.asarray([[0.0, 0.03, 0.0], [0.0, 0.09, 0.005]])
    v, w = jnp.asarray([[0.1, 0.2, 0.0], [0.0, -0.3, 0.1]]), jnp.asarray([[0.0, 1.0, 0.0], [2.0, 0.0, 0.0]])
    whole = ib_step.geometry(grid, x, v, w, 0.02, jnp.zeros(grid.shape)).coeffs
    geom = ib_step.geometry(grid, x, v, w, 0.02, jnp.zeros(grid.shape), n_free=1)
    (cf, cl) = geom.split
    for c in range(3):
        for k in range(2):
            np.testing.assert_allclose(np.asarray(cf[c][k] + cl[c][k]), np.asarray(whole[c][k]), atol=1e-14)
        assert float(jnp.max(cf[c][0])) == 1.0 and float(jnp.max(cl[c][0])) > 0.9  # both hold solid faces


def test_warm_start_carries_the_solve_over_steps():
    """The weighted projection started from the last solve's departure (fluid.ib_solver_warm_start):
    the same problem solved again and again with one PCG iteration each converges to the dense
    answer (restarted CG), the error falling every time, by ~0.7 per repeat. Measured (float64,
    4 x 5 x 4, beta in [0.02, 1]): max phi error 0.28 of max |phi| after one cold iteration,
    1.5e-5 after 25 warm repeats, 8.6e-8 after 40."""
    grid, solve, u, beta, dt = _random_problem()
    _, ref, _, _, _ = ib_implicit.weighted_projection(u, beta, grid, solve, dt, 60)
    ref = np.asarray(ref)

    def err(phi):
        d = np.asarray(phi) - ref
        return float(np.abs(d - d.mean()).max() / np.abs(ref).max())

    _, cold, _, _, dep = ib_implicit.weighted_projection(u, beta, grid, solve, dt, 1)
    errs = [err(cold)]
    for _ in range(40):
        _, phi, _, _, dep = ib_implicit.weighted_projection(u, beta, grid, solve, dt, 1, dep)
        errs.append(err(phi))
    assert errs[0] > 0.1  # one cold iteration is far off: the test has teeth
    assert all(b < a for a, b in zip(errs, errs[1:]) if a > 1e-12)
    assert errs[-1] < 1e-6
    # the departure is phi minus the plain projection's answer
    np.testing.assert_allclose(np.asarray(phi) - np.asarray(dep), np.asarray(-solve(-divergence(u, grid) / dt)),
                               atol=1e-12 * np.abs(ref).max())
