"""Sensitivities: reverse mode, forward mode and central finite differences agree
within 1 % over short horizons (float64), dry and immersed; the ensemble estimator
is the mean of single-member gradients; bad input is named."""
import jax
import jax.numpy as jnp
import numpy as np
import pytest

from helpers import setup, tiny_config
from vigs_jax import config
from vigs_jax.dem.geometry import random_insertion
from vigs_jax import build
from vigs_jax.sensitivity import _compiled, _default_chunk, ensemble_sensitivity, sensitivity

DRY_WRT = ("amplitude", "frequency", "restitution", "friction")
REL_H = 1e-7   # finite-difference step relative to the parameter: small enough to cross no contact onset


def _fd(dem, s, p, wrt, observable, n):
    val = _compiled(dem, observable, n, _default_chunk(n), tuple(wrt), "value")
    th = {k: jnp.asarray(getattr(p, k)) for k in wrt}
    out = {}
    for k in wrt:
        h = REL_H * float(th[k])
        up, dn = dict(th), dict(th)
        up[k], dn[k] = th[k] + h, th[k] - h
        out[k] = (float(val(up, s, p)[0]) - float(val(dn, s, p)[0])) / (2 * h)
    return out


@pytest.fixture(scope="module")
def dry_bed():
    n = 24
    c = tiny_config(scene={"particles": {"count": n}, "container": {"radius": 0.025, "height": 0.1},
                           "wall": {"enabled": True, "height": 0.02}},
                    material={"rolling_friction": 0.03}, gravity=9.81, time={"dt": 1e-5},
                    vibration={"amplitude": 0.004, "frequency": 50.0})
    pos = random_insertion(n, 0.005, 0.025, 0.026, 0.3, 5)
    return setup(c, pos, capacity_factor=3.0)


@pytest.mark.parametrize("observable", ["etk", pytest.param("com_height", marks=pytest.mark.slow)])  # CI time: 65 s
def test_dry_reverse_forward_and_fd_agree(dry_bed, observable):
    cfg, dem, p, s = dry_bed
    n = 1500                               # 15 ms: spheres fall onto the moving layer and collide
    rev = sensitivity(dem, s, p, DRY_WRT, observable, n, mode="reverse")
    fwd = sensitivity(dem, s, p, DRY_WRT, observable, n, mode="forward")
    fd = _fd(dem, s, p, DRY_WRT, observable, n)
    assert rev.error == 0 and fwd.error == 0
    for k in DRY_WRT:
        assert rev.grad[k] == pytest.approx(fwd.grad[k], rel=1e-8), k
        assert rev.grad[k] == pytest.approx(fd[k], rel=0.01), (k, rev.grad[k], fd[k])
    if observable == "etk":                # every parameter really acts on the bed
        assert all(abs(rev.grad[k]) > 0 for k in DRY_WRT)


@pytest.mark.slow  # 120 s; the immersed step's gradient path
def test_immersed_fluid_density_and_amplitude(tmp_path):
    d = {"scene": {"particles": {"count": 30}, "container": {"radius": 0.025, "height": 0.1},
                   "wall": {"enabled": True, "height": 0.02}},
         "vibration": {"amplitude": 0.004, "frequency": 50.0}, "time": {"dt": 1e-5, "duration": 0.0},
         "fluid": {"enabled": True, "cells_per_diameter": 4, "coupling_interval": 15}, "precision": "float64"}
    cfg = config.from_dict(d)
    dem = build(cfg.scene)
    p = jax.tree_util.tree_map(jnp.asarray, cfg.params)
    s = dem.reallocate(dem.init_state(random_insertion(30, 0.005, 0.025, 0.0265, 0.3, 1), p), p, factor=3.0)
    wrt, n = ("fluid_density", "amplitude"), 300          # 20 fluid steps
    rev = sensitivity(dem, s, p, wrt, "hydro_force", n, mode="reverse")
    fwd = sensitivity(dem, s, p, wrt, "hydro_force", n, mode="forward")
    fd = _fd(dem, s, p, wrt, "hydro_force", n)
    for k in wrt:
        assert np.isfinite(rev.grad[k]) and abs(rev.grad[k]) > 0
        assert rev.grad[k] == pytest.approx(fwd.grad[k], rel=1e-8), k
        assert rev.grad[k] == pytest.approx(fd[k], rel=0.01), (k, rev.grad[k], fd[k])


@pytest.mark.slow  # 60 s
def test_ensemble_is_the_mean_of_members(dry_bed):
    cfg, dem, p, s = dry_bed
    rng = np.random.default_rng(0)
    s2 = s.set(pos=s.pos + jnp.asarray(rng.normal(scale=1e-5, size=s.pos.shape)))
    ens = ensemble_sensitivity(dem, dem.stack([s, s2]), p, ("amplitude",), "etk", 400)
    singles = [sensitivity(dem, x, p, ("amplitude",), "etk", 400).grad["amplitude"] for x in (s, s2)]
    np.testing.assert_allclose(ens["samples"]["amplitude"], singles, rtol=1e-10)
    assert ens["mean"]["amplitude"] == pytest.approx(np.mean(singles), rel=1e-10)
    assert ens["stderr"]["amplitude"] == pytest.approx(np.std(singles, ddof=1) / np.sqrt(2), rel=1e-8)


def test_bad_input_is_named(dry_bed):
    cfg, dem, p, s = dry_bed
    with pytest.raises(ValueError, match="'amplitud' is not a parameter key .*vibration.amplitude"):
        sensitivity(dem, s, p, ("amplitud",))
    with pytest.raises(ValueError, match="observable = 'energy'"):
        sensitivity(dem, s, p, observable="energy")
    with pytest.raises(ValueError, match="divide n_steps = 100"):
        sensitivity(dem, s, p, n_steps=100, checkpoint_every=30)
    with pytest.raises(ValueError, match="immersed"):
        sensitivity(dem, s, p, observable="hydro_force")
