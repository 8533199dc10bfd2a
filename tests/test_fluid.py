"""The resolved fluid: projection, advection, immersed boundaries, validation cases."""
from __future__ import annotations

import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from vigs_jax.fluid import cases, ib
from vigs_jax.fluid import navier_stokes as ns
from vigs_jax.fluid.grid import Grid, divergence, enforce_walls, gradient, max_abs
from vigs_jax.fluid.pressure import jax_cfd_solver, poisson_solver, project


def _random_field(grid, seed=0):
    rng = np.random.default_rng(seed)
    return enforce_walls(tuple(jnp.asarray(rng.normal(size=grid.shape)) for _ in range(3)), grid)


@pytest.mark.parametrize("periodic", [(False, False, False), (True, False, True), (True, True, True)])
def test_poisson_solver_equals_dense_least_squares(periodic):
    """The fast diagonalisation inverts div(grad) exactly (brute-force dense solve)."""
    g = Grid((5, 4, 3), 0.1, periodic=periodic)
    n = g.size
    op = np.zeros((n, n))
    for k in range(n):  # assemble the operator column by column from the stencils
        e = np.zeros(n)
        e[k] = 1.0
        op[:, k] = np.asarray(divergence(gradient(jnp.asarray(e.reshape(g.shape)), g), g)).ravel()
    rhs = np.random.default_rng(1).normal(size=n)
    rhs -= rhs.mean()
    ref = np.linalg.lstsq(op, rhs, rcond=None)[0]
    got = np.asarray(poisson_solver(g, "float64")(jnp.asarray(rhs.reshape(g.shape)))).ravel()
    assert np.allclose(got - got.mean(), ref - ref.mean(), atol=1e-10 * np.abs(ref).max())
    # and the same numbers as jax-cfd's own pseudoinverse (its tensordot order)
    cfd = np.asarray(jax_cfd_solver(g, "float64")(jnp.asarray(rhs.reshape(g.shape)))).ravel()
    np.testing.assert_allclose(got, cfd, rtol=0, atol=1e-12 * np.abs(cfd).max())


def test_projection_is_divergence_free_and_idempotent():
    g = Grid((10, 12, 8), 0.01)
    u, _ = project(_random_field(g), g, poisson_solver(g, "float64"), 1e-3)
    umax = max(float(jnp.abs(c).max()) for c in u)
    assert float(jnp.abs(divergence(u, g)).max()) * g.dx / umax < 1e-12
    u2, _ = project(u, g, poisson_solver(g, "float64"), 1e-3)
    assert max(float(jnp.abs(a - b).max()) for a, b in zip(u, u2)) < 1e-12 * umax


def test_advection_is_conservative_and_tvd():
    """A step profile carried by a uniform flow: mean kept, no new extrema (van Leer)."""
    g = Grid((4, 32, 4), 1.0 / 32, periodic=(True, True, True))
    x = g.centers(1)
    prof = np.where((x > 0.3) & (x < 0.6), 1.0, 0.0)
    w = np.broadcast_to(prof[None, :, None], g.shape)  # the z-velocity, advected along y
    v = np.full(g.shape, 1.0)
    u = (jnp.zeros(g.shape), jnp.asarray(v), jnp.asarray(w))
    dt = 0.4 * g.dx
    for _ in range(40):
        adv = ns.advection(u, g)
        u = (u[0], u[1], u[2] + dt * adv[2])
    wz = np.asarray(u[2])
    assert abs(wz.mean() - w.mean()) < 1e-13
    assert wz.min() > -1e-12 and wz.max() < 1.0 + 1e-12
    assert np.ptp(wz[0, :, 0]) > 0.9  # still a profile, not smeared flat


def _ghost_value(a, c, idx, periodic):
    """a[idx] of velocity component c with the module's ghost rules, point by point."""
    sign, idx = 1.0, list(idx)
    for ax in range(3):
        n, i = a.shape[ax], idx[ax]
        if periodic[ax]:
            idx[ax] = i % n
        elif ax == c:  # face-located: zero at faces 0 and n, odd mirror about them
            if i == n:
                return 0.0
            if i > n:
                sign, idx[ax] = -sign, 2 * n - i
            elif i < 0:
                sign, idx[ax] = -sign, -i
        elif i < 0 or i >= n:  # centre-located: odd mirror about the wall
            sign, idx[ax] = -sign, (-1 - i if i < 0 else 2 * n - 1 - i)
    return sign * a[tuple(idx)]


def _predictor_brute_force(u, g, nu, dt, vmax):
    """u + dt (-div(u u) + nu lap u) point by point in numpy (reference)."""
    u = [np.asarray(c) for c in u]
    val = lambda c, i: _ghost_value(u[c], c, i, g.periodic)  # noqa: E731

    def vl(dm, dp):
        den = abs(dm) + abs(dp)
        return (dm * abs(dp) + abs(dm) * dp) / den if den > 0 else 0.0

    def face(q, v):  # q = values at the offsets -2..+1 around the face
        left, right = q[1] + 0.5 * vl(q[1] - q[0], q[2] - q[1]), q[2] - 0.5 * vl(q[2] - q[1], q[3] - q[2])
        return left if v >= 0 else right

    def off(i, ax, k):
        j = list(i)
        j[ax] += k
        return tuple(j)

    out = []
    for c in range(3):
        new = np.empty(g.shape)
        for i in np.ndindex(*g.shape):
            acc = nu * (sum(val(c, off(i, a, 1)) + val(c, off(i, a, -1)) for a in range(3)) - 6 * val(c, i)) / g.dx**2
            for d in range(3):
                def flux(j):
                    if d == c:  # at the centre between faces j and j+1
                        v = np.clip(0.5 * (val(c, j) + val(c, off(j, c, 1))), -vmax, vmax)
                        return v * face([val(c, off(j, c, k)) for k in (-1, 0, 1, 2)], v)
                    v = np.clip(0.5 * (val(d, j) + val(d, off(j, c, -1))), -vmax, vmax)  # lower d-face of j
                    return v * face([val(c, off(j, d, k)) for k in (-2, -1, 0, 1)], v)
                if d == c:
                    acc -= (flux(i) - flux(off(i, c, -1))) / g.dx
                else:
                    acc -= (flux(off(i, d, 1)) - flux(i)) / g.dx
            new[i] = u[c][i] + dt * acc
        out.append(new)
    return enforce_walls(tuple(jnp.asarray(a) for a in out), g)


@pytest.mark.parametrize("periodic", [(False, False, False), (True, False, True)])
def test_predictor_equals_point_by_point_reference(periodic):
    """The sliced, once-padded predictor against the stencils written out per point,
    walls and periodic seams included, with the advecting velocity capped."""
    g = Grid((6, 7, 5), 0.1, periodic=periodic)
    u = _random_field(g, 5)
    nu, dt, vmax = 0.02, 0.02, 1.2
    got = ns.predictor(u, g, nu, dt, cfl_cap=vmax * dt / g.dx)
    want = _predictor_brute_force(u, g, nu, dt, vmax)
    for a, b in zip(got, want):
        np.testing.assert_allclose(np.asarray(a), np.asarray(b), rtol=0, atol=1e-12)


def test_adaptive_advection_substeps_equal_the_fixed_count_they_choose():
    """advection_cfl > 0: ceil(CFL / advection_cfl) sub-steps (at most advection_substeps),
    the same field as that fixed count to round-off; a slow field takes one sub-step (the
    plain update), a fast one is held at the maximum."""
    g = Grid((6, 7, 5), 0.1, periodic=(True, False, True))
    u = _random_field(g, 5)
    umax = float(max(jnp.max(jnp.abs(c)) for c in u))
    nu, dt = 0.02, 0.02
    cfl = umax * dt / g.dx
    for target, fixed in ((cfl / 2.5, 3), (cfl * 2.0, 1), (cfl / 40.0, 8)):
        got = jax.jit(lambda u, t=target: ns.predictor(u, g, nu, dt, advection_substeps=8, advection_cfl=t))(u)
        want = ns.predictor(u, g, nu, dt, advection_substeps=fixed)
        for a, b in zip(got, want):
            np.testing.assert_allclose(np.asarray(a), np.asarray(b), rtol=0, atol=1e-12)
    # and it is not the one-sub-step field when it sub-cycles
    one = ns.predictor(u, g, nu, dt)
    three = ns.predictor(u, g, nu, dt, advection_substeps=8, advection_cfl=cfl / 2.5)
    assert max(float(jnp.max(jnp.abs(a - b))) for a, b in zip(one, three)) > 1e-6


@pytest.mark.parametrize("periodic", [(False, False, False), (True, False, True)])
def test_stress_density_equals_point_by_point_reference(periodic):
    """rho (nu lap U - grad p) at the centres from the padded fields against the
    stencils written out per point (lap U averaged from the two faces)."""
    g = Grid((6, 7, 5), 0.1, periodic=periodic)
    u = _random_field(g, 6)
    p = np.random.default_rng(7).normal(size=g.shape)
    rho, nu = 900.0, 0.03
    un = [np.asarray(c) for c in u]

    def lap(c, i):
        nb = 0.0
        for a in range(3):
            for k in (1, -1):
                j = list(i)
                j[a] += k
                nb += _ghost_value(un[c], c, j, g.periodic)
        return (nb - 6 * _ghost_value(un[c], c, i, g.periodic)) / g.dx**2

    def pv(i):  # even ghosts at walls, wrap on periodic axes
        return p[tuple(k % n if per else min(max(k, 0), n - 1) for k, n, per in zip(i, g.shape, g.periodic))]

    got = ib.stress_density(u, jnp.asarray(p), g, rho, nu)
    for c in range(3):
        want = np.empty(g.shape)
        for i in np.ndindex(*g.shape):
            hi, lo = list(i), list(i)
            hi[c] += 1
            lo[c] -= 1
            want[i] = rho * (nu * 0.5 * (lap(c, i) + lap(c, hi)) - (pv(hi) - pv(lo)) / (2 * g.dx))
        np.testing.assert_allclose(np.asarray(got[c]), want, rtol=0, atol=1e-9 * np.abs(want).max())


def test_block_force_equals_gather_force_near_and_beyond_walls():
    """The block path of hydro_force (wall-bounded grids) against the per-entry
    gather of the stress-density fields, for spheres in the bulk, touching walls,
    overlapping a wall by 0.3 d (block held inside the padded fields) and in a
    corner; and holding a block loses no in-grid cell of the sphere."""
    g = Grid((20, 22, 18), 0.1)
    r = 4.0 * g.dx  # d/dx = 8 as the paper scene, K = 9
    u = _random_field(g, 11)
    p = jnp.asarray(np.random.default_rng(12).normal(size=g.shape))
    lo, hi = np.zeros(3), np.asarray(g.shape) * g.dx
    x = np.array([
        [0.7, 0.8, 0.6],                   # bulk
        [r, 0.8, 0.6],                     # touching the x = 0 wall
        [0.7, r - 0.6 * r, 0.6],           # 0.3 d into the y = 0 wall: block held
        [hi[0] - r + 0.6 * r, 0.8, 0.6],   # 0.3 d into the upper x wall: block held
        [r - 0.6 * r, hi[1] - r + 0.6 * r, r],  # corner
    ])
    cov = ib.cover(g, jnp.asarray(x), r)
    free = np.floor((x - r) / g.dx)  # unheld block origins: 0.3 d = 2.4 dx out reaches -3 and n - 7
    assert free.min() == -3 and np.any(free > np.asarray(g.shape) - 9 + 1)
    assert int(cov.lo.min()) == -2 and np.all(np.asarray(cov.lo) <= np.asarray(g.shape) - 9 + 1)
    rho, nu = 1000.0, 0.02
    f_blk, t_blk = ib.hydro_force(g, cov, u, p, rho, nu)
    f_ref, t_ref = ib.hydro_force_gather(g, cov, ib.stress_density(u, p, g, rho, nu))
    scale = float(np.abs(np.asarray(f_ref)).max())
    assert scale > 0
    np.testing.assert_allclose(np.asarray(f_blk), np.asarray(f_ref), rtol=0, atol=1e-12 * scale)
    np.testing.assert_allclose(np.asarray(t_blk), np.asarray(t_ref), rtol=0,
                               atol=1e-12 * float(np.abs(np.asarray(t_ref)).max()))
    # the held blocks keep every in-grid cell the sphere touches: the in-grid solid
    # volume equals a sampled volume of the sphere clipped to the box
    rng = np.random.default_rng(13)
    for i in (2, 3, 4):
        pts = x[i] + rng.uniform(-r, r, (200000, 3))
        pts = pts[np.linalg.norm(pts - x[i], axis=1) < r]
        inbox = np.all((pts >= lo) & (pts < hi), axis=1).mean() * 4 / 3 * math.pi * r**3
        s = np.asarray(cov.s[i]) * (np.asarray(cov.flat[i]) < g.size)
        assert abs(s.sum() * g.cell_volume / inbox - 1.0) < 0.03, i


@pytest.mark.parametrize("dtype", ["float32", "float64"])
def test_max_abs_matches_numpy_and_propagates_nan_and_inf(dtype):
    """The bit-pattern max |a| against numpy; NaN wins over inf, inf over finite."""
    rng = np.random.default_rng(14)
    a, b = (rng.normal(size=(5, 6, 7)).astype(dtype) * 3 for _ in range(2))
    b[2, 3, 4] = -9.5  # the largest magnitude, negative
    assert float(max_abs(jnp.asarray(a), jnp.asarray(b))) == 9.5
    assert float(max_abs(jnp.asarray(a))) == float(np.abs(a).max())
    b[0, 0, 0] = -np.inf
    assert float(max_abs(jnp.asarray(a), jnp.asarray(b))) == np.inf
    a[1, 1, 1] = np.nan
    assert np.isnan(float(max_abs(jnp.asarray(a), jnp.asarray(b))))


def test_closed_box_energy_decays_and_stays_solenoidal():
    g = Grid((12, 12, 12), 1.0 / 12)
    solve = poisson_solver(g, "float64")
    u, _ = project(_random_field(g, 3), g, solve, 1.0)
    step = jax.jit(lambda u: ns.step(u, g, solve, 2e-3, 0.2 * g.dx / 3.0)[0])
    e = []
    for _ in range(60):
        u = step(u)
        e.append(float(sum(jnp.sum(c * c) for c in u)))
    assert np.all(np.diff(e) < 0)
    umax = max(float(jnp.abs(c).max()) for c in u)
    assert float(jnp.abs(divergence(u, g)).max()) * g.dx / umax < 1e-12


def _segment_fraction_sampled(rel, h, r, m=4000):
    t = (np.arange(m) + 0.5) / m
    pts = rel[None, :] + t[:, None] * h[None, :]
    return np.mean(np.linalg.norm(pts, axis=-1) < r)


def test_solid_fraction_against_sampling_and_volume():
    g = Grid((20, 20, 20), 1.0 / 20)
    r = 4 * g.dx  # d/dx = 8
    rng = np.random.default_rng(5)
    for _ in range(3):
        c = np.array([0.5, 0.5, 0.5]) + rng.uniform(-0.5, 0.5, 3) * g.dx
        cov = ib.cover(g, jnp.asarray(c[None]), r)
        s = np.asarray(cov.s[0])
        vol = s.sum() * g.cell_volume
        assert abs(vol / (4 / 3 * math.pi * r**3) - 1.0) < 0.02
        rel = np.asarray(cov.rel[0])
        for k in rng.choice(np.flatnonzero((s > 0) & (s < 1)), 5):
            ref = np.mean([_segment_fraction_sampled(rel[k], np.asarray(v) * g.dx, r) for v in ib._VERTS])
            assert abs(s[k] - ref) < 1e-3
        assert np.all(s[np.linalg.norm(rel, axis=1) + math.sqrt(3) / 2 * g.dx < r] == 1.0)


def test_rigid_moments_equal_per_field_scatters():
    """The one 7-channel scatter against seven single-field scatters, with two
    overlapping spheres and one partly outside the grid (dropped entries)."""
    g = Grid((16, 18, 14), 0.1)
    r = 3.0 * g.dx
    x = jnp.asarray([[0.8, 0.9, 0.7], [1.0, 0.9, 0.7], [0.1, 1.7, 0.2]])
    rng = np.random.default_rng(15)
    v, w = (jnp.asarray(rng.normal(size=(3, 3))) for _ in range(2))
    cov = ib.cover(g, x, r)
    assert int((np.asarray(cov.flat) == g.size).sum()) > 0
    s, a, b = ib.rigid_moments(g, cov, x, v, w)
    a_p = v - jnp.cross(w, x)
    np.testing.assert_allclose(np.asarray(s), np.asarray(ib.scatter(g, cov, cov.s)), rtol=0, atol=1e-14)
    for k in range(3):
        np.testing.assert_allclose(np.asarray(a[k]), np.asarray(ib.scatter(g, cov, cov.s * a_p[:, None, k])),
                                   rtol=0, atol=1e-13)
        np.testing.assert_allclose(np.asarray(b[k]), np.asarray(ib.scatter(g, cov, cov.s * w[:, None, k])),
                                   rtol=0, atol=1e-13)
    assert abs(float(s.sum()) - float(jnp.sum(jnp.where(cov.flat < g.size, cov.s, 0.0)))) < 1e-10


def test_correction_imposes_rigid_motion_inside():
    g = Grid((16, 16, 16), 1.0 / 16)
    r = 5 * g.dx
    x = jnp.asarray([[0.5, 0.5, 0.5]])
    v, w = jnp.asarray([[0.1, -0.2, 0.3]]), jnp.asarray([[1.0, 2.0, -0.5]])
    cov = ib.cover(g, x, r)
    s, a, b = ib.rigid_moments(g, cov, x, v, w)
    coeffs = ib.correction_coefficients(g, s, a, b)
    u = ib.correct_velocity(_random_field(g), g, coeffs)
    for c in range(3):
        pts = g.mesh(c)
        rel = pts - np.asarray(x[0])
        deep = np.linalg.norm(rel, axis=-1) < r - 1.5 * g.dx
        rigid = np.asarray(v[0])[c] + np.cross(np.asarray(w[0]), rel)[..., c]
        assert np.abs(np.asarray(u[c])[deep] - rigid[deep]).max() < 1e-12


def test_hagen_poiseuille_through_cylinder_mask():
    """Flow rate and profile within 2 % at R/dx = 20 (docs/fluid_validation.md: R/dx = 60)."""
    out = cases.poiseuille(radius_cells=20)
    assert abs(out["flow_rate_error"]) < 0.02, out
    assert abs(out["centre_error"]) < 0.02, out
    assert out["profile_rms_error"] < 0.01, out


def test_zick_homsy_drag_and_momentum_balance():
    """Simple cubic array, phi = 0.064, d/dx = 7.9 (Zick & Homsy 1982: K = 2.81)."""
    out = cases.periodic_array(0.064, 16)
    # 3 IB passes (default): force on the sphere -4.7 %, flow rate +0.9 % (docs/fluid_validation.md)
    assert abs(out["K_stress"] / out["K_reference"] - 1.0) < 0.05, out
    assert abs(out["K_balance"] / out["K_reference"] - 1.0) < 0.05, out
    # steady state: the immersed-boundary forcing removes what the driving force adds
    assert abs(out["ib_momentum_rate"] / out["force_balance"] - 1.0) < 0.01, out


def test_settling_sphere_terminal_velocity_ten_cate_e3():
    """ten Cate et al. (2002) E3 (Re 11.6) at d/dx = 8, one IB pass as the coupled scenes:
    the largest settling speed against the measured maximum u_max = 0.087269 m/s.
    docs/fluid_validation.md: +7.0 % (it was +2.6 % against u_inf = 0.091 m/s, the earlier
    reference); issue 16 item 2 asks for 5 %, not met yet by one pass, so this guards 8 %."""
    out = cases.settling_sphere("E3", 8.0, 1.1, iterations=1)
    info = {k: out[k] for k in ("u_terminal", "u_reference", "error", "u_inf", "error_inf")}
    assert out["u_reference"] == 0.087269 and out["u_inf"] == 0.091, info
    assert 0.0 < out["error"] < 0.08, info
    v = -out["v"]
    assert np.all(np.diff(v[: len(v) // 3]) > 0)  # accelerates monotonically from rest


@pytest.fixture(scope="module")
def implicit_steady():
    """The implicit correction's steady states (cases.steady_state) at phi = 0.343, d/dx = 7.8
    (9^3 cells), nu dt_f / dx^2 = 0.15 and 1e-4 (the paper scene's; ~10^5 marching steps)."""
    return {vn: cases.periodic_array(0.343, 9, visc_number=vn, iterations=1, forcing="implicit", steady=True)
            for vn in (0.15, 1e-4)}


def test_steady_state_solver_equals_long_time_marching(implicit_steady):
    """cases.steady_state (Newton-GMRES on the step map) finds the state the time marching
    converges to: the implicit correction at nu dt_f / dx^2 = 0.15 against 100 relaxation
    times of marching (428 steps; 12 of them, 51 steps, were still 0.6 % off in K,
    docs/ib_time_consistency.md)."""
    tau = 1.0 / (6.0 * math.pi * (3.0 * 0.343 / (4.0 * math.pi)) ** (1.0 / 3.0) * 15.4)
    s = implicit_steady[0.15]
    m = cases.periodic_array(0.343, 9, visc_number=0.15, time_visc=100.0 * tau, iterations=1, forcing="implicit")
    assert s["steady_residual"] < 1e-12 and s["newton"] <= 4, s
    assert s["K_stress"] == pytest.approx(m["K_stress"], rel=1e-5), (s["K_stress"], m["K_stress"])
    assert s["K_balance"] == pytest.approx(m["K_balance"], rel=1e-5), (s["K_balance"], m["K_balance"])


@pytest.fixture(scope="module")
def dense_array_k():
    """K(stress) of Zick & Homsy's simple cubic array at phi = 0.343, d/dx = 7.8 (9^3
    cells), one IB pass, at steady state (12 momentum relaxation times), for each
    blend and viscous number nu dt_f / dx^2."""
    tau = 1.0 / (6.0 * math.pi * (3.0 * 0.343 / (4.0 * math.pi)) ** (1.0 / 3.0) * 15.4)
    out = {}
    for forcing, vns in (("cfdem", (0.15, 0.01)), ("consistent", (0.15, 0.01, 1e-3))):
        for vn in vns:
            r = cases.periodic_array(0.343, 9, visc_number=vn, time_visc=12.0 * tau, iterations=1, forcing=forcing)
            out[forcing, vn] = r["K_stress"] / r["K_reference"]
    return out


def test_consistent_ib_drag_does_not_depend_on_the_time_step(dense_array_k):
    """The consistent blend (fluid.ib_forcing: consistent): K within 5 % of Zick & Homsy's
    15.4 at nu dt_f / dx^2 = 0.15, 0.01 and 1e-3, and within 5 % of itself across them
    (docs/ib_time_consistency.md: -4.2 / -0.2 / 0.0 %)."""
    from vigs_jax import config

    # the config's default is the calibrated constant the blend uses
    assert config.load("demo_vigs").scene.fluid.ib_sigma_ref == ib.SIGMA_REF
    ks = [dense_array_k["consistent", vn] for vn in (0.15, 0.01, 1e-3)]
    assert all(abs(k - 1.0) < 0.05 for k in ks), ks
    assert max(ks) - min(ks) < 0.05, ks


def test_implicit_ib_drag_does_not_depend_on_the_time_step(implicit_steady):
    """fluid.ib_forcing: implicit on a prescribed sphere (penalty solved with the pressure): at
    steady state K within 2 % of Zick & Homsy's 15.4 at nu dt_f / dx^2 = 0.15 and 1e-4 and within
    0.1 % of itself (measured -0.678 / -0.675 %, docs/ib_time_consistency.md)."""
    ks = [implicit_steady[vn]["K_stress"] / implicit_steady[vn]["K_reference"] for vn in (0.15, 1e-4)]
    assert all(abs(k - 1.0) < 0.02 for k in ks), ks
    assert max(ks) - min(ks) < 0.001, ks
    assert all(r["steady_residual"] < 1e-12 for r in implicit_steady.values())


def test_cfdem_blend_drifts_with_the_time_step(dense_array_k):
    """The probe is sensitive: cfdemSolverIB's once-per-step blend makes every touched
    cell rigid as dt_f -> 0 (measured: K -38 % at 0.15, +46 % at 0.01, +155 % at 1e-3)."""
    k = {vn: dense_array_k["cfdem", vn] for vn in (0.15, 0.01)}
    assert k[0.15] < 0.7 and k[0.01] > 1.3, k
