"""VWGI (Eq. 14-16) against brute force, analytic limits, and the convection analyses."""
import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from vigs_jax.analysis import convection, kinematics, vwgi
from test_voronoi import D, H, R, random_bed
from vigs_jax.analysis import voronoi as vo

HS = vwgi.h_candidates(D, 1.0, 3.0)  # d .. 3 d: the small container is 6 d wide


@pytest.fixture(scope="module")
def scene():
    pts = random_bed()
    vol = vo.exact_voronoi_volumes(pts, R, 0.0, H)
    mesh = vwgi.cylinder_mesh(R, 0.0, H, 0.8 * D)
    return pts, vol, mesh


def test_candidates_and_mesh_follow_the_paper():
    np.testing.assert_allclose(vwgi.h_candidates(0.01), 0.01 * np.arange(1.0, 6.01, 0.5))
    m = vwgi.cylinder_mesh(0.075, 0.0, 0.2, 0.008)
    assert np.all(np.hypot(m[:, 0], m[:, 2]) <= 0.075)
    assert np.any(np.abs(m[:, 2]) < 1e-12) and np.any(np.abs(m[:, 0]) < 1e-12)  # Z = 0 and X = 0 planes
    assert abs(np.diff(np.unique(m[:, 1]))[0] - 0.008) < 1e-12


def test_interpolation_equals_brute_force(scene):
    pts, vol, mesh = scene
    rng = np.random.default_rng(1)
    vals = rng.normal(size=(len(pts), 4))
    fn = jax.jit(lambda m, x, v, y: vwgi.interpolate(m, x, v, y, HS, 40000))
    out = fn(jnp.asarray(mesh), jnp.asarray(pts), jnp.asarray(vol), jnp.asarray(vals))
    f, wt, h = vwgi.interpolate_bruteforce(mesh, pts, vol, vals, HS)
    assert not bool(out.overflow)
    np.testing.assert_allclose(np.asarray(out.values), f, atol=1e-12 * np.abs(f).max())
    np.testing.assert_allclose(np.asarray(out.wt), wt, atol=1e-12)
    np.testing.assert_array_equal(np.asarray(out.h), h)


def test_pair_list_overflow_is_flagged(scene):
    pts, vol, mesh = scene
    p = vwgi.pair_list(jnp.asarray(mesh), jnp.asarray(pts), float(HS.max()), 100)
    assert bool(p.overflow) and int(p.count) > 100


def test_constant_field_reproduced_where_wt_is_one(scene):
    pts, vol, mesh = scene
    c = 3.7
    out = vwgi.interpolate(jnp.asarray(mesh), jnp.asarray(pts), jnp.asarray(vol), jnp.full((len(pts), 1), c),
                           HS, 40000)
    f, wt = np.asarray(out.values)[:, 0], np.asarray(out.wt)
    np.testing.assert_allclose(f, c * wt, rtol=1e-12)  # Eq. 14: f = c W_t, exact where W_t = 1
    near_one = np.abs(1 - wt) < 0.02
    assert near_one.sum() > 10
    np.testing.assert_allclose(f[near_one], c, rtol=0.021)
    norm = vwgi.interpolate(jnp.asarray(mesh), jnp.asarray(pts), jnp.asarray(vol), jnp.full((len(pts), 1), c),
                            HS, 40000, normalise=True)
    ok = np.asarray(norm.wt) > 0
    np.testing.assert_allclose(np.asarray(norm.values)[ok, 0], c, rtol=1e-12)


def test_linear_field_error_is_bounded_by_the_support(scene):
    pts, vol, mesh = scene
    grad = np.array([2.0, -1.0, 0.5])
    lin = pts @ grad
    out = vwgi.interpolate(jnp.asarray(mesh), jnp.asarray(pts), jnp.asarray(vol), jnp.asarray(lin[:, None]),
                           HS, 40000, normalise=True)
    ok = np.asarray(out.wt) > 0
    err = np.abs(np.asarray(out.values)[ok, 0] - mesh[ok] @ grad)
    # a convex combination of values within h of the point: |error| <= |grad| h
    assert np.all(err <= np.linalg.norm(grad) * np.asarray(out.h)[ok] + 1e-12)
    assert np.median(err) < 0.5 * np.linalg.norm(grad) * D


def test_bulk_cumulative_weight_tends_to_the_analytic_value():
    # spheres on a cubic lattice of spacing a, each with its exact cell a^3
    a = 1.0
    k = np.arange(-12, 13)
    pts = np.stack(np.meshgrid(k, k, k, indexing="ij"), -1).reshape(-1, 3) * a
    mesh = np.array([[0.3, 0.1, -0.2], [0.5, 0.5, 0.5]])
    for h in (6.0, 9.0):
        out = vwgi.interpolate(jnp.asarray(mesh), jnp.asarray(pts), jnp.full(len(pts), a**3),
                               jnp.ones((len(pts), 1)), np.array([h]), 20000)
        np.testing.assert_allclose(np.asarray(out.wt), vwgi.BULK_WT, rtol=0.02)
    assert vwgi.BULK_WT == pytest.approx(3 * (math.sqrt(math.pi / 2) * math.erf(2**-0.5) - math.exp(-0.5)))


def test_baselines_average_inside_their_cells(scene):
    pts, _, mesh = scene
    vals = pts[:, 1:2] * 0 + 2.0
    g = np.asarray(vwgi.gaussian_interpolate(jnp.asarray(mesh), jnp.asarray(pts), jnp.asarray(vals), D))
    c = np.asarray(vwgi.cell_average(jnp.asarray(mesh), jnp.asarray(pts), jnp.asarray(vals), 0.8 * D))
    for f in (g, c):
        ok = np.isfinite(f[:, 0])
        assert ok.sum() > 10
        np.testing.assert_allclose(f[ok, 0], 2.0, rtol=1e-12)


def test_convection_centre_and_angular_velocity_of_a_solid_rotation():
    xs = np.arange(-9, 10) * 0.008
    ys = np.arange(1, 25) * 0.008
    omega = 4.0
    ux, uy = np.zeros((len(xs), len(ys))), np.zeros((len(xs), len(ys)))
    for side, x0, sense in (("left", -0.04, 1.0), ("right", 0.04, -1.0)):  # mirror-image rolls
        half = (xs < 0) if side == "left" else (xs > 0)
        lx, ly = xs[:, None] - x0, ys[None, :] - 0.1
        ux = np.where(half[:, None], -sense * omega * ly, ux)
        uy = np.where(half[:, None], sense * omega * lx, uy)
    c = convection.convection_centres(xs, ys, ux, uy, y_min=0.02)
    assert c["left"] == pytest.approx((-0.04, 0.1), abs=0.0081)
    assert c["right"] == pytest.approx((0.04, 0.1), abs=0.0081)
    mask = (xs < 0)[:, None] & (ys > 0.02)[None, :]
    assert convection.angular_velocity(xs, ys, ux, uy, (-0.04, 0.1), mask) == pytest.approx(omega, rel=1e-12)
    mask_r = (xs > 0)[:, None] & (ys > 0.02)[None, :]
    assert convection.angular_velocity(xs, ys, ux, uy, (0.04, 0.1), mask_r) == pytest.approx(-omega, rel=1e-12)


def test_momentum_transfer_and_diffusion_limits():
    k, m, rho, cc = 40, 5, 2500.0, 0.5
    steady = np.tile(np.array([0.1, -0.3, 0.0]), (k, m, 1))
    pc, pd, _, _ = convection.momentum_transfer(steady, np.full((k, m), cc), rho)
    np.testing.assert_allclose(pc, rho * cc * np.array([0.1, 0.3, 0.0]))
    np.testing.assert_allclose(pd, 0.0, atol=1e-12)
    sign = np.where(np.arange(k) % 2 == 0, 1.0, -1.0)[:, None, None]
    pc, pd, _, _ = convection.momentum_transfer(steady * sign, np.full((k, m), cc), rho)
    np.testing.assert_allclose(pc, 0.0, atol=1e-12)
    np.testing.assert_allclose(pd, rho * cc * np.array([0.1, 0.3, 0.0]))


def test_plane_grid_regroups_the_mesh():
    mesh = vwgi.cylinder_mesh(0.03, 0.0, 0.05, 0.008)
    xs, ys, g = convection.plane_grid(mesh, mesh, axis=2)
    ok = np.isfinite(g[..., 0])
    np.testing.assert_allclose(g[ok][:, 2], 0.0, atol=1e-15)
    np.testing.assert_allclose(g[..., 0][ok], np.broadcast_to(xs[:, None], ok.shape)[ok])


def test_polar_kinematics_and_phase_folding():
    x = np.array([[0.0, 0.1, 0.02], [-0.03, 0.1, 0.0]])
    v = np.array([[0.0, 1.0, 0.0], [1.0, -1.0, 0.0]])
    th, r, ay, axz = kinematics.polar_kinematics(x, v)
    np.testing.assert_allclose(th, [math.pi / 2, math.pi])
    np.testing.assert_allclose(r, [0.02, 0.03])
    np.testing.assert_allclose(ay, [0.0, 0.75 * math.pi])
    np.testing.assert_allclose(axz[1], 0.0)
    t = np.arange(800) / 4000.0  # 10 cycles of 50 Hz, 80 samples each
    centres, folded = kinematics.phase_folded(t, np.sin(2 * np.pi * 50 * t)[:, None], 50.0, 8)
    np.testing.assert_allclose(folded[:, 0], [np.mean(np.sin(2 * np.pi * (10 * b + np.arange(10)) / 80))
                                              for b in range(8)], atol=1e-9)
    centres, dens, n = kinematics.phase_pdfs(t, np.ones((len(t), 3)), 50.0, np.linspace(0, 2, 5))
    np.testing.assert_array_equal(np.asarray(n), 10)  # each paper phase once per cycle
    np.testing.assert_allclose(np.asarray(dens)[:, 2], 2.0)  # all mass in the bin [1, 1.5)


def test_pdf_matches_numpy_histogram():
    rng = np.random.default_rng(5)
    v = rng.normal(size=(40, 30))
    bins = np.linspace(-2, 2, 17)
    inside = v[(v >= -2) & (v <= 2)]
    ref, _ = np.histogram(inside, bins=bins, density=True)
    np.testing.assert_allclose(np.asarray(kinematics.pdf(v, bins)[1]), ref, rtol=1e-12)
    w = v > 0
    ref_w, _ = np.histogram(v[w & (v <= 2)], bins=bins, density=True)
    np.testing.assert_allclose(np.asarray(kinematics.pdf(v, bins, w)[1]), ref_w, rtol=1e-12)
    # the traced (jax) path and the eager (numpy) path count alike, edges included
    v[0, :3] = [-2.0, 2.0, 0.25]
    traced = jax.jit(lambda a, b: kinematics.pdf(a, bins, b)[1])(v, w)
    np.testing.assert_allclose(np.asarray(traced), kinematics.pdf(v, bins, w)[1], rtol=1e-12)


def test_statistics_jit_and_vmap_over_a_batch_of_runs():
    rng = np.random.default_rng(6)
    b, t, n = 2, 16, 20
    x = rng.uniform(-0.05, 0.05, size=(b, t, n, 3))
    v = rng.normal(size=(b, t, n, 3))
    f = rng.normal(size=(b, t, n, 3))
    times = np.arange(t) / 400.0
    bins = np.linspace(0, 3, 13)

    def stats(x, v, f):
        ek = kinematics.kinetic_energy(v, 1.0)
        th, r, ay, axz = kinematics.polar_kinematics(x, v)
        return (kinematics.phase_pdfs(times, ek, 50.0, bins)[1],
                kinematics.height_binned_pdfs(ek, x[..., 1] / 0.01, np.array([-5.0, 0.0, 5.0]), bins)[1],
                kinematics.phase_folded(times, ek.sum(-1), 50.0, 8)[1],
                kinematics.conditional_pdfs(r, ay, np.array([0, 0.02, 0.05]), np.linspace(0, np.pi, 7)),
                kinematics.angle_correlation(axz, th),
                kinematics.fluid_power(v, f, np.array([0.0, 1e-3, 0.0]))[0],
                convection.momentum_transfer(v, jnp.ones(v.shape[:-1]), 2500.0)[0])

    batched = jax.jit(jax.vmap(stats))(x, v, f)
    for k in range(b):
        single = stats(x[k], v[k], f[k])
        for got, want in zip(batched, single):
            np.testing.assert_allclose(np.asarray(got[k]), np.asarray(want), rtol=1e-10, atol=1e-14)


def test_cube_statistics_against_a_loop():
    rng = np.random.default_rng(3)
    x = rng.uniform(0, 0.04, size=(3, 50, 3))
    c = rng.uniform(0.3, 0.6, size=(3, 50))
    keys, mean, std, n = kinematics.cube_statistics(x, c, 0.02, (0.0, 0.0, 0.0))
    for kk, key in enumerate(keys[:4]):
        for t in range(3):
            sel = np.all(np.floor(x[t] / 0.02).astype(int) == key, axis=1)
            assert n[t, kk] == sel.sum()
            if sel.sum() > 1:
                assert mean[t, kk] == pytest.approx(c[t, sel].mean())
                assert std[t, kk] == pytest.approx(c[t, sel].std(ddof=1))


@pytest.mark.parametrize("dense_limit", [vwgi.DENSE_LIMIT, 0])  # dense final sum, and through the slots
def test_lattice_pairs_equal_the_dense_pair_list(scene, dense_limit, monkeypatch):
    monkeypatch.setattr(vwgi, "DENSE_LIMIT", dense_limit)
    pts, vol, mesh = scene
    lat = vwgi.MeshLattice(mesh, 0.8 * D, float(HS.max()))
    fast = lat.pairs(jnp.asarray(pts))
    dense = vwgi.pair_list(jnp.asarray(mesh), jnp.asarray(pts), float(HS.max()), 40000)
    assert int(fast.count) == int(dense.count)
    as_set = lambda p: {(int(i), int(j)) for i, j in zip(p.point, p.particle) if i < len(mesh)}  # noqa: E731
    assert as_set(fast) == as_set(dense)
    rng = np.random.default_rng(2)
    vals = rng.normal(size=(len(pts), 3))
    a = jax.jit(lambda x, v, y: vwgi.interpolate_on_lattice(lat, x, v, y, HS))(
        jnp.asarray(pts), jnp.asarray(vol), jnp.asarray(vals))
    f, wt, h = vwgi.interpolate_bruteforce(mesh, pts, vol, vals, HS)
    np.testing.assert_allclose(np.asarray(a.values), f, atol=1e-12 * np.abs(f).max())
    np.testing.assert_array_equal(np.asarray(a.h), h)
    # the same as two programs (slots, then the sums), as vigs analyze calls it
    pt, r2 = jax.jit(lat.slots)(jnp.asarray(pts))
    b = jax.jit(lambda p, r, x, v, y: vwgi.interpolate_on_slots(lat, p, r, x, v, y, HS))(
        pt, r2, jnp.asarray(pts), jnp.asarray(vol), jnp.asarray(vals))
    np.testing.assert_array_equal(np.asarray(b.values), np.asarray(a.values))
    with pytest.raises(ValueError, match="cutoff"):
        vwgi.interpolate_on_lattice(vwgi.MeshLattice(mesh, 0.8 * D, D), jnp.asarray(pts), jnp.asarray(vol),
                                    jnp.asarray(vals), HS)
