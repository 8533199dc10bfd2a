"""The step is pure: vmap over (amplitude, frequency) equals single runs; grad matches
central finite differences over a few collisions (float64)."""
import jax
import jax.numpy as jnp
import numpy as np
import pytest

from helpers import dem_for, setup, tiny_config
from vigs_jax import config
from vigs_jax.dem.geometry import random_insertion
from vigs_jax.run import chunk_fn

D = 0.01
PAIRS = [(0.004, 40.0), (0.006, 50.0), (0.008, 60.0), (0.01, 45.0)]


def _bed(n=24):
    c = tiny_config(scene={"particles": {"count": n}, "container": {"radius": 0.025, "height": 0.1},
                           "wall": {"enabled": True, "height": 0.02}},
                    material={"rolling_friction": 0.03}, gravity=9.81, time={"dt": 1e-5})
    pos = random_insertion(n, D / 2, 0.025, 0.026, 0.3, 5)
    return setup(c, pos, capacity_factor=3.0)


@pytest.mark.slow  # CI time: 37 s; test_sweep's vmapped cases against single runs stay in CI
def test_vmap_batch_equals_single_runs():
    cfg, dem, p, s = _bed()
    fn = chunk_fn(dem, 10, 5, 6)                      # 300 steps, 6 snapshots
    singles = []
    for a, f in PAIRS:
        pi = p.replace(amplitude=jnp.asarray(a), frequency=jnp.asarray(f))
        singles.append(fn(s, pi)[0])
    pb = jax.tree_util.tree_map(lambda *x: jnp.stack(x), *[p.replace(amplitude=jnp.asarray(a),
                                frequency=jnp.asarray(f)) for a, f in PAIRS])
    sb = dem.stack([s] * len(PAIRS))
    hoisted = chunk_fn(dem, 10, 5, 6, True)(sb, pb)[0]       # the driver's batched path
    plain = jax.jit(jax.vmap(fn))(sb, pb)[0]                 # plain jax.vmap of the chunk
    for k in range(len(PAIRS)):
        for got in (hoisted, plain):
            np.testing.assert_allclose(np.asarray(got.pos[k]), np.asarray(singles[k].pos), rtol=0, atol=1e-12)
            np.testing.assert_allclose(np.asarray(got.vel[k]), np.asarray(singles[k].vel), rtol=0, atol=1e-9)
    # the four conditions really differ
    assert np.ptp([float(jnp.sum(x.vel**2)) for x in singles]) > 0


def _bouncer():
    c = tiny_config(scene={"particles": {"count": 1}, "container": {"radius": 0.02, "height": 0.1},
                           "wall": {"enabled": True, "height": 0.02}},
                    material={"restitution": 0.8, "friction": 0.4, "rolling_friction": 0.0},
                    vibration={"amplitude": 0.001, "frequency": 40.0}, gravity=9.81, time={"dt": 1e-5})
    cfg = config.from_dict(c)
    sites = dem_for(cfg.scene).wall_sites
    k = np.argsort(np.hypot(sites[:, 0] - 0.002, sites[:, 2] - 0.002))[:3]   # a lattice hollow
    xz = sites[k][:, [0, 2]].mean(0)
    h = np.sqrt(D**2 - np.sum((sites[k[0]][[0, 2]] - xz) ** 2))
    return setup(c, [[xz[0], 0.02 + h + 0.002, xz[1]]], capacity_factor=2.0)


@pytest.mark.slow  # 49 s; test_sensitivity's dry FD agreement stays
def test_grad_matches_finite_differences():
    cfg, dem, p, s = _bouncer()
    n_steps = 6000           # 0.06 s: the sphere falls into a hollow and bounces off 3 layer spheres

    def height(a, e):
        q = p.replace(amplitude=a, restitution=e)
        final = jax.lax.fori_loop(0, n_steps, lambda _, x: dem.step(x, q), s)
        return final.pos[0, 1], final.counts

    def obs(a, e):
        return height(a, e)[0]

    a0, e0 = jnp.asarray(0.001), jnp.asarray(0.8)
    _, counts = jax.jit(height)(a0, e0)
    assert int(counts[0]) >= 3                              # collisions with the layer
    ga, ge = jax.jit(jax.grad(obs, argnums=(0, 1)))(a0, e0)
    f = jax.jit(obs)
    ha, he = 1e-8, 1e-7      # smaller steps cross no contact onset
    fda = (f(a0 + ha, e0) - f(a0 - ha, e0)) / (2 * ha)
    fde = (f(a0, e0 + he) - f(a0, e0 - he)) / (2 * he)
    assert np.isfinite(ga) and np.isfinite(ge)
    assert float(ga) == pytest.approx(float(fda), rel=0.01)
    assert float(ge) == pytest.approx(float(fde), rel=0.01)
    assert abs(float(ga)) > 1e-3 and abs(float(ge)) > 1e-6  # non-trivial sensitivities
