"""Rebound off the prescribed layer under both ``scene.wall.layer_mass`` options (issue 16 item 7a).

A free sphere falls head-on (no gravity) onto the layer sphere at the container's axis;
the layer is at rest (amplitude 0). Measured: e = |v_out / v_in| after the contact opens.
Reference: the dimensionless Hertz-dashpot ODE of ``dem/rebound.py``, itself checked here
against a tight scipy solve and the closed form. With 'infinite' the reference is the
input e; with 'particle' (LIGGGHTS) it is the rebound of a dashpot sized for m/2 acting
on the true mass m (0.5 -> 0.616, 0.3 -> 0.440).
"""
import math

import numpy as np
import pytest

from helpers import setup, tiny_config, trajectory
from vigs_jax import config
from vigs_jax.dem import rebound

R = 0.005
H = 0.02     # layer centre height [m]


def _drop_on_layer(e, layer_mass, v0=1.0, dt=1e-6, n=400, every=5):
    c = tiny_config(material={"restitution": e, "friction": 0.5}, gravity=[0.0, 0.0, 0.0], time={"dt": dt},
                    scene={"wall": {"enabled": True, "height": H, "layer_mass": layer_mass}})
    _, dem, p, s = setup(c, [[0.0, H + 2 * R + 1e-6, 0.0]], vel=[[0.0, -v0, 0.0]])
    assert np.min(np.linalg.norm(dem.wall_sites - [0.0, H, 0.0], axis=1)) < 1e-12   # a site on the axis
    final, obs = trajectory(dem, s, p, n, every)
    gap = np.asarray(obs["pos"])[:, 0, 1] - H - 2 * R
    assert gap.min() < 0 and gap[-1] > 0, "the contact did not happen or did not end"
    v = np.asarray(final.vel)[0]
    assert abs(v[0]) + abs(v[2]) < 1e-9 * v0                       # head-on: no sideways motion
    return v[1] / v0


@pytest.mark.parametrize("e", [0.3, 0.5, 0.9])
@pytest.mark.parametrize("layer_mass", ["particle", "infinite"])
def test_rebound_off_the_layer(layer_mass, e):
    got = _drop_on_layer(e, layer_mass)
    want = rebound.effective_restitution(e, rebound.LAYER_MASS_RATIO[layer_mass])
    assert got == pytest.approx(want, rel=0.005)      # the discrete step (~170 per contact) vs the ODE
    if layer_mass == "infinite":
        assert got == pytest.approx(e, rel=0.005)
    else:   # the probe: 0.616 for 0.5, 0.44 for 0.3
        assert got == pytest.approx({0.3: 0.4397, 0.5: 0.6161, 0.9: 0.9282}[e], abs=0.003)


def test_rebound_at_the_paper_step():
    # dt = 1e-5 s (Table I): ~67 steps per contact at 1 m/s, still within 1 %
    for layer_mass in ("particle", "infinite"):
        got = _drop_on_layer(0.5, layer_mass, dt=1e-5, n=40, every=5)
        assert got == pytest.approx(rebound.effective_restitution(0.5, rebound.LAYER_MASS_RATIO[layer_mass]),
                                    rel=0.01)


def test_ode_against_scipy_and_closed_form():
    from scipy.integrate import solve_ivp

    def tight(e, rho, clip):
        c = math.sqrt(5 * rho) * abs(rebound.beta(e))

        def f(t, y):
            up = max(y[0], 0.0)
            a = up**1.5 + c * up**0.25 * y[1]
            return [y[1], -(max(a, 0.0) if clip else a)]
        end = lambda t, y: y[0]   # noqa: E731
        end.terminal, end.direction = True, -1
        sol = solve_ivp(f, (0, 50), [1e-14, 1.0], events=end, rtol=1e-11, atol=1e-13, method="DOP853")
        return -sol.y_events[0][0][1]

    for e in (0.01, 0.3, 0.5, 0.9, 0.99):
        for rho in (0.5, 1.0):
            ref = tight(e, rho, False)
            assert ref == pytest.approx(rebound.closed_form(e, rho), abs=1e-8)
            assert rebound.effective_restitution(e, rho) == pytest.approx(ref, abs=5e-5)
            assert rebound.effective_restitution(e, rho, True) == pytest.approx(tight(e, rho, True), abs=5e-5)
    assert rebound.closed_form(0.5, 1.0) == pytest.approx(0.5, abs=1e-12)
    # physics.md: with limitForce 0.5 -> 0.55 (the existing wall test reproduces it too)
    assert rebound.effective_restitution(0.5, 1.0, True) == pytest.approx(0.5503, abs=2e-4)


def test_config_option_and_validate_line():
    base = {"scene": {"particles": {"count": 1}, "container": {"radius": 0.05, "height": 0.1}}}
    cfg = config.from_dict(base)
    assert cfg.scene.layer_mass == "particle" and cfg.scene_section.wall.layer_mass == "particle"
    line = rebound.layer_line(cfg)
    assert "input e = 0.95" in line and "0.964" in line and "layer_mass: particle" in line
    cfg = config.from_dict(config.deep_update(base, {"scene.wall.layer_mass": "infinite",
                                                     "material.restitution": 0.5}))
    assert cfg.scene.layer_mass == "infinite" and "= 0.500 (layer_mass: infinite" in rebound.layer_line(cfg)
    with pytest.raises(config.ConfigError, match="scene.wall.layer_mass"):
        config.from_dict({"scene": {"wall": {"layer_mass": "heavy"}}})
    # Sections built in code bypass the YAML type check: validate names the key too
    import dataclasses
    s = config.Sections()
    s = dataclasses.replace(s, scene=dataclasses.replace(s.scene, wall=config.Wall(layer_mass="heavy")))
    with pytest.raises(config.ConfigError, match="scene.wall.layer_mass.*'infinite'"):
        config.validate(s)


def test_free_pairs_keep_half_mass_under_either_option():
    import jax.numpy as jnp

    from vigs_jax.dem.forces import layer_pair_mass

    to_layer, ones = jnp.array([False, True]), jnp.ones(2)
    for mode, want in (("particle", [1.0, 1.0]), ("infinite", [1.0, 2.0])):
        scene = config.from_dict({"scene.wall.layer_mass": mode}).scene
        assert np.allclose(layer_pair_mass(scene, 2.0, to_layer, ones), want)   # m = 2 kg
