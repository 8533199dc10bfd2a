"""Host-side geometry: the vibrating layer and the seeded insertion."""
import numpy as np

from vigs_jax.dem.geometry import largest_layer_gap, random_insertion, wall_layer_sites

R, D = 0.075, 0.01


def test_layer_is_closed_and_inside_the_cylinder():
    s = wall_layer_sites(R, D)
    assert len(s) == 208
    assert np.all(np.hypot(s[:, 0], s[:, 1]) <= R - D / 2 + 1e-12)
    gap = largest_layer_gap(s, R, D)
    # no point of the layer plane is d away from every site: no sphere passes;
    # the rim ring keeps the largest hole near the lattice's own hollow (d/sqrt 3)
    assert gap < 0.7 * D
    assert gap > D / np.sqrt(3) - 1e-3 * D
    # the rim ring matters: without it a hole of ~d opens at the rim
    lattice = s[np.hypot(s[:, 0], s[:, 1]) < R - D / 2 - 1e-9]
    assert largest_layer_gap(lattice, R, D) > 0.9 * D


def test_insertion_is_seeded_and_overlap_free():
    a = random_insertion(300, D / 2, 0.04, 0.026, 0.3, seed=7)
    b = random_insertion(300, D / 2, 0.04, 0.026, 0.3, seed=7)
    c = random_insertion(300, D / 2, 0.04, 0.026, 0.3, seed=8)
    np.testing.assert_array_equal(a, b)
    assert not np.allclose(a, c)
    dist = np.linalg.norm(a[:, None] - a[None], axis=-1) + np.eye(len(a))
    assert dist.min() >= D
    assert np.all(np.hypot(a[:, 0], a[:, 2]) <= 0.04 - D / 2)
    assert a[:, 1].min() >= 0.026 + D / 2
