"""Container-bounded Voronoi volumes: the jittable lattice estimator against voro++."""
import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from vigs_jax.analysis import voronoi as vo

R, H, D = 0.03, 0.08, 0.01  # a small container: radius 3 d, height 8 d


def random_bed(n=60, seed=0):
    """Non-overlapping sphere centres inside the container (random sequential insertion)."""
    rng = np.random.default_rng(seed)
    pts = []
    while len(pts) < n:
        r = (R - D / 2) * math.sqrt(rng.uniform())
        th = rng.uniform(0, 2 * math.pi)
        p = np.array([r * math.cos(th), rng.uniform(D / 2, 0.6 * H), r * math.sin(th)])
        if all(np.linalg.norm(p - q) >= D for q in pts):
            pts.append(p)
    return np.array(pts)


@pytest.fixture(scope="module")
def bed():
    pts = random_bed()
    return pts, vo.exact_voronoi_volumes(pts, R, 0.0, H)


def test_exact_reference_on_known_cells():
    # one generator owns the whole cylinder; two on the axis split it at the mid-plane
    cyl = math.pi * R * R * H
    one = vo.exact_voronoi_volumes(np.array([[0.0, H / 2, 0.0]]), R, 0.0, H)
    assert one[0] == pytest.approx(cyl, rel=1e-5)
    two = vo.exact_voronoi_volumes(np.array([[0.0, H / 4, 0.0], [0.0, 0.75 * H, 0.0]]), R, 0.0, H)
    np.testing.assert_allclose(two, cyl / 2, rtol=1e-5)


def test_exact_volumes_tile_the_container(bed):
    _, ex = bed
    assert ex.sum() == pytest.approx(math.pi * R * R * H, rel=1e-5)


def test_nearest_generator_matches_brute_force(bed):
    pts, _ = bed
    lat = vo.make_lattice(R, 0.0, H, D / 4, D)
    own = np.asarray(jax.jit(lambda p: vo.nearest_generator(lat, p))(jnp.asarray(pts))).reshape(-1)
    grid = lat.points().reshape(-1, 3)
    bf = np.argmin(((grid[:, None] - pts[None]) ** 2).sum(-1), axis=1)
    inside = lat.weight.reshape(-1) > 0
    assert np.mean(own[inside] != bf[inside]) <= 1e-3  # measured 0 here


# measured (mean, max): d/4 0.42 %, 1.4 %; d/6 0.16 %, 0.65 %
@pytest.mark.parametrize("n, mean_tol, max_tol", [(4, 0.008, 0.025), (6, 0.003, 0.012)])
def test_lattice_volumes_against_exact(bed, n, mean_tol, max_tol):
    pts, ex = bed
    lat = vo.make_lattice(R, 0.0, H, D / n, D)
    v = np.asarray(jax.jit(lambda p: vo.voronoi_volumes(lat, p))(jnp.asarray(pts)))
    rel = np.abs(v - ex) / ex
    assert v.sum() == pytest.approx(ex.sum(), rel=2e-3)
    assert rel.mean() < mean_tol and rel.max() < max_tol, (rel.mean(), rel.max())


def test_split_cells_beat_whole_cells(bed):
    pts, ex = bed
    lat = vo.make_lattice(R, 0.0, H, D / 4, D)
    whole = np.asarray(vo.voronoi_volumes(lat, jnp.asarray(pts), split=False))
    split = np.asarray(vo.voronoi_volumes(lat, jnp.asarray(pts)))
    assert np.abs(split - ex).mean() < 0.4 * np.abs(whole - ex).mean()  # measured 1/4


def test_vmap_over_snapshots(bed):
    pts, _ = bed
    lat = vo.make_lattice(R, 0.0, H, D / 4, D)
    batch = jnp.stack([jnp.asarray(pts), jnp.asarray(pts[::-1])])
    v = jax.vmap(lambda p: vo.voronoi_volumes(lat, p))(batch)
    np.testing.assert_allclose(np.asarray(v[1]), np.asarray(v[0])[::-1], rtol=1e-12)


def test_volume_fraction_of_a_dense_cell():
    assert vo.volume_fraction(np.array([D**3]), D / 2)[0] == pytest.approx(math.pi / 6)


def test_lattice_spacing_is_validated():
    with pytest.raises(ValueError, match=r"spacing = 0.006 m is out of range: must be in \(0, d/2 = 0.005\]"):
        vo.make_lattice(R, 0.0, H, 0.006, D)


def test_overlapping_layer_seeds_are_not_lost(bed):
    # a ring of fixed spheres 0.43 d apart (as the paper layer's rim ring against its
    # hexagonal spheres): several share a coarse lattice cell of d/2
    pts, _ = bed
    th = np.arange(0, 2 * math.pi, 0.43 * D / (R - D))
    ring = np.stack([(R - D) * np.cos(th), np.full_like(th, 0.3 * D), (R - D) * np.sin(th)], 1)
    free = pts[pts[:, 1] > 1.2 * D]
    gen = np.concatenate([free, ring])
    ex = vo.exact_voronoi_volumes(gen, R, 0.0, H)
    lat = vo.make_lattice(R, 0.0, H, D / 4, D)
    v = np.asarray(vo.voronoi_volumes(lat, jnp.asarray(gen)))
    assert np.all(v > 0)  # every seed owns lattice cells
    rel = np.abs(v[: len(free)] - ex[: len(free)]) / ex[: len(free)]
    assert rel.max() < 0.03, rel.max()
