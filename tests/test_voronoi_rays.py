"""Ray-cast Voronoi volumes (the analyses' default estimator) against voro++ and themselves."""
import math
from functools import partial

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from test_voronoi import D, H, R, random_bed
from vigs_jax.analysis import voronoi as vo
from vigs_jax.analysis import voronoi_rays as vr


@pytest.fixture(scope="module")
def bed():
    pts = random_bed(n=60, seed=1)  # bed in the lower 0.6 H: large empty cells above it
    return pts, vo.exact_voronoi_volumes(pts, R, 0.0, H)


def _vol(pts, **kw):
    fn = jax.jit(partial(vr.ray_voronoi_volumes, n_cells=kw.pop("n_cells", len(pts)), radius=R, y0=0.0, y1=H, **kw))
    v, over = fn(jnp.asarray(pts))
    return np.asarray(v), bool(over)


def test_directions_are_an_equal_area_unit_set():
    u = vr.sphere_directions(512)
    np.testing.assert_allclose(np.linalg.norm(u, axis=1), 1.0, rtol=1e-12)
    assert np.abs(u.mean(axis=0)).max() < 1e-3  # first moments vanish
    np.testing.assert_allclose(u.T @ u / len(u), np.eye(3) / 3, atol=2e-3)  # second moments isotropic
    with pytest.raises(ValueError, match="directions = 8 is out of range"):
        vr.sphere_directions(8)


def test_one_generator_owns_the_cylinder():
    # only the container ray (exact) and the quadrature: error from the lid/wall edge
    for m, tol in ((512, 0.01), (8192, 0.002)):
        v, _ = _vol(np.array([[0.3 * R, 0.4 * H, -0.2 * R]]), directions=m)
        assert v[0] == pytest.approx(math.pi * R * R * H, rel=tol)


def test_all_neighbours_against_voro(bed):
    # every generator cuts the rays: the only error is the angular quadrature
    pts, ex = bed
    errs = {}
    for m in (512, 2048, 8192):
        v, over = _vol(pts, neighbours=len(pts), directions=m)
        assert not over
        errs[m] = np.abs(v / ex - 1).max()
    assert errs[8192] < errs[2048] < errs[512]  # converges
    assert errs[8192] < 0.01, errs


def test_certified_cells_are_exact_for_their_rays(bed):
    # a cell certified with its k nearest has the rays it would have with all generators
    pts, _ = bed
    p, q, rho, ok = jax.jit(partial(vr._first_pass, n_cells=len(pts), radius=R, y0=0.0, y1=H, directions=512,
                                    k=20))(jnp.asarray(pts))
    _, _, rho_all, _ = jax.jit(partial(vr._first_pass, n_cells=len(pts), radius=R, y0=0.0, y1=H, directions=512,
                                       k=len(pts) - 1))(jnp.asarray(pts))
    ok = np.asarray(ok)
    assert 0 < ok.sum() < len(pts)  # both kinds present
    np.testing.assert_allclose(np.asarray(rho)[ok], np.asarray(rho_all)[ok], rtol=1e-12)
    assert np.all(np.asarray(rho)[~ok] >= np.asarray(rho_all)[~ok] * (1 - 1e-12))  # fewer cuts, longer rays


def test_refined_cells_equal_the_all_generator_answer(bed):
    # few neighbours: most cells go through the refinement (more rays, found cutters);
    # the result must equal refining with every generator as a candidate
    pts, ex = bed
    v, over = _vol(pts, neighbours=12, candidates=16, refine_directions=2048)
    v_all, _ = _vol(pts, neighbours=12, candidates=len(pts), refine_directions=2048)
    assert not over
    np.testing.assert_allclose(v, v_all, rtol=1e-12)
    assert np.abs(v / ex - 1).max() < 0.02


def test_default_estimator_within_one_percent(bed):
    pts, ex = bed
    v, over = _vol(pts)
    assert not over
    rel = np.abs(v / ex - 1)
    assert rel.max() < 0.01, rel.max()  # measured 0.5-0.8 % on the paper beds (docs/analysis.md)
    assert v.sum() == pytest.approx(math.pi * R * R * H, rel=2e-3)


def test_overflow_is_flagged_and_recomputed(bed):
    pts, _ = bed
    _, over = _vol(pts, neighbours=6, candidates=2, refine_directions=1024)
    assert over
    fn = vr.make_ray_voronoi(len(pts), R, 0.0, H, neighbours=6, candidates=2, refine_directions=1024)
    got = np.asarray(fn(jnp.asarray(pts)))
    assert fn.retries >= 1 and fn.capacity > 2  # grown, and kept for the next calls
    want, over = _vol(pts, neighbours=6, candidates=len(pts), refine_directions=1024)
    assert not over
    # the capacity only changes which near-cutting planes are also tried
    np.testing.assert_allclose(got, want, rtol=2e-4)
    retries = fn.retries
    np.testing.assert_array_equal(np.asarray(fn(jnp.asarray(pts))), got)
    assert fn.retries == retries  # the grown capacity sticks


@pytest.mark.parametrize("chunk", [1, 7, 1000])
def test_chunk_size_does_not_change_the_volumes(bed, chunk):
    # the refined cells are done a chunk at a time, as many chunks as needed
    pts, _ = bed
    ref, _ = _vol(pts, neighbours=12, refine_directions=1024, chunk=32)
    v, _ = _vol(pts, neighbours=12, refine_directions=1024, chunk=chunk)
    np.testing.assert_allclose(v, ref, rtol=1e-12)
    with pytest.raises(ValueError, match="chunk = 0 is out of range: must be >= 1"):
        _vol(pts, chunk=0)


def test_layer_generators_bound_the_free_cells(bed):
    # cells of the free spheres only (n_cells), a fixed layer as further generators
    pts, _ = bed
    free = pts[pts[:, 1] > 1.5 * D]
    th = np.linspace(0, 2 * np.pi, 24, endpoint=False)
    ring = np.stack([0.6 * R * np.cos(th), np.full_like(th, 0.5 * D), 0.6 * R * np.sin(th)], 1)
    gen = np.concatenate([free, ring])
    ex = vo.exact_voronoi_volumes(gen, R, 0.0, H)[: len(free)]
    v, _ = _vol(gen, n_cells=len(free))
    assert np.abs(v / ex - 1).max() < 0.01


def test_vmap_and_float32(bed):
    pts, _ = bed
    fn = jax.jit(jax.vmap(partial(vr.ray_voronoi_volumes, n_cells=len(pts), radius=R, y0=0.0, y1=H)))
    batch = jnp.stack([jnp.asarray(pts), jnp.asarray(pts[::-1])])
    v, _ = fn(batch)
    np.testing.assert_allclose(np.asarray(v[1]), np.asarray(v[0])[::-1], rtol=1e-9)
    v32, _ = _vol(pts.astype(np.float32))
    v64, _ = _vol(pts)
    np.testing.assert_allclose(v32, v64, rtol=1e-4)
