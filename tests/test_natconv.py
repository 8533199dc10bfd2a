"""Boussinesq natural convection: heat conservation, de Vahl Davis' cavity, Rayleigh-Benard
onset, the Table II cylinder run (steady, mirror-symmetric rolls, valid file), bad input."""
import h5py
import jax
import jax.numpy as jnp
import numpy as np
import pytest

from vigs_jax import natconv
from vigs_jax.config import ConfigError
from vigs_jax.fluid import boussinesq as bq
from vigs_jax.fluid import thermal_cases as tc
from vigs_jax.fluid.grid import Grid, divergence
from vigs_jax.fluid.pressure import poisson_solver


def test_closed_adiabatic_box_conserves_heat_and_keeps_divergence_free():
    """All walls adiabatic, a random temperature, full Boussinesq: the heat content is
    constant to round-off (flux-form advection, no flux through walls) and the velocity
    stays divergence-free; a uniform temperature stays uniform and at rest."""
    grid = Grid((12, 10, 8), 0.1)
    th = bq.Thermal(walls=((None, None),) * 3, inertia=True)
    co = tc._coefficients(2e4, 1.0)
    step = jax.jit(bq.make_step(grid, th, poisson_solver(grid, "float64")))
    rng = np.random.default_rng(0)
    z = jnp.zeros(grid.shape)
    f = bq.Flow(u=(z, z, z), p=z, T=jnp.asarray(rng.random(grid.shape)))
    heat0 = float(jnp.sum(f.T))
    for _ in range(200):
        f = step(f, co, 1e-4)
    assert max(float(jnp.max(jnp.abs(c))) for c in f.u) > 1e-3        # it convects
    assert abs(float(jnp.sum(f.T)) - heat0) < 1e-11 * heat0
    assert float(jnp.max(jnp.abs(divergence(f.u, grid)))) < 1e-9
    g = bq.Flow(u=(z, z, z), p=z, T=jnp.full(grid.shape, 0.3))
    for _ in range(5):
        g = step(g, co, 1e-4)
    assert float(jnp.ptp(g.T)) < 1e-14 and max(float(jnp.max(jnp.abs(c))) for c in g.u) < 1e-12


def test_de_vahl_davis_nusselt_ra1e3():
    """de Vahl Davis (1983), Ra = 1e3, Pr = 0.71: Nu = 1.118 within 2 % on 24 x 24 cells
    (the converged runs at 1e3-1e5 are in docs/natural_convection.md); the cold wall's
    Nu equals the hot wall's (the solution is centro-symmetric)."""
    r = tc.cavity(1e3, 24, t_end=0.3)
    assert r["residual"] < 1e-2
    assert abs(r["Nu_error"]) < 0.02, r
    assert abs(r["Nu_cold"] / r["Nu_hot"] - 1) < 1e-6
    assert abs(r["v_max"] / tc.DE_VAHL_DAVIS[1e3]["v_max"] - 1) < 0.05


def test_rayleigh_benard_onset():
    """Rigid plates, infinite Pr: decays at Ra = 1500, grows at 1900; the neutral Ra of a
    20-cell layer is within 2 % of 1708 (second order: -1.4 % measured, docs)."""
    assert tc.rb_growth_rate(1500.0, 12, t_end=1.0)["sigma"] < -0.5
    assert tc.rb_growth_rate(1900.0, 12, t_end=1.0)["sigma"] > 0.5
    r = tc.rb_onset(20, ras=(1650.0, 1750.0), t_end=1.0)
    assert abs(r["error"]) < 0.02, r


def test_marginal_curve_reference():
    assert tc.rb_marginal_ra(3.117, 400) == pytest.approx(tc.RA_C, rel=2e-4)
    assert tc.rb_marginal_ra(2.5, 400) > tc.rb_marginal_ra(3.117, 400) < tc.rb_marginal_ra(3.8, 400)


@pytest.fixture(scope="module")
def cylinder(tmp_path_factory):
    cfg = natconv.load("natconv_ra4.8e3", {"grid": {"dx": 0.0125}, "steady": {"check_steps": 200}})
    out = tmp_path_factory.mktemp("nc") / "nc.h5"
    return cfg, out, natconv.run(cfg, out, progress=False)


def test_cylinder_reaches_steady_mirror_symmetric_rolls(cylinder):
    cfg, out, res = cylinder
    assert res["steady"] and res["residual_T"] < 1e-4 and res["residual_u"] < 1e-4
    assert res["Ra"] == pytest.approx(4.84e3, rel=2e-3) and res["Pr"] > 1e5
    c = natconv.convection(res)
    lft, rgt = c["left"], c["right"]
    # one toroidal roll: mirror-image centres, opposite senses, rising on the axis
    assert lft["X"] == pytest.approx(-rgt["X"]) and lft["Y"] == pytest.approx(rgt["Y"])
    assert lft["A"] > 0 > rgt["A"] and lft["A"] == pytest.approx(-rgt["A"], rel=1e-9)
    uc = res["velocity_centres"]
    k = res["grid"].shape[2] // 2
    assert uc[k, 2:10, k, 1] .min() > 0                    # up along the axis
    assert 0 < lft["Y"] < cfg["container"]["height"] and 0 < lft["R_xz"] < cfg["container"]["radius"]
    # the heated lid gives heat to the fluid, the cold lid takes some back
    assert res["heat_bottom"] > res["heat_top"] > 0


def test_cylinder_file_reads_back(cylinder):
    cfg, out, res = cylinder
    with h5py.File(out, "r") as f:
        assert f["vigs_jax"].attrs["format"] == natconv.FORMAT and f["vigs_jax"].attrs["status"] == "steady"
        assert f["observables/residual_T/value"][-1] < 1e-4
        assert f["fields/temperature/value"].shape == res["grid"].shape
    back = natconv.read(out)
    c0, c1 = natconv.convection(res), natconv.convection(back)
    assert c1["left"]["X"] == c0["left"]["X"] and c1["left"]["A"] == pytest.approx(c0["left"]["A"], rel=1e-12)
    T = back["temperature"]
    assert T.min() >= 303.15 - 1e-9 and T.max() <= 305.15 + 1e-9     # maximum principle


@pytest.mark.parametrize("over, words", [
    ({"fluid": {"viscosity": -1.0}}, ["fluid.viscosity", "-1.0", "> 0"]),
    ({"grid": {"dx": 0.003}}, ["grid.dx", "0.003", "whole fraction"]),
    ({"grid": {"dx": 0.05}}, ["grid.dx", "radius / 4"]),
    ({"solver": {"cfl": 0.9}}, ["solver.cfl", "0.9", "0.5"]),
    ({"fluid": {"colour": 1}}, ["fluid.colour", "unknown"]),
    ({"temperature": {"bottom": 303.15}}, ["temperature.bottom", "no driving"]),
    ({"steady": {"check_steps": 2.5}}, ["steady.check_steps", "integer"]),
    ({"precision": "float32"}, ["steady.tolerance", "0.0001", "float32 round-off floor"]),
])
def test_bad_config_names_key_value_and_limit(over, words):
    with pytest.raises(ConfigError) as e:
        natconv.load("natconv_ra2.9e4", over)
    for w in words:
        assert w in str(e.value), (w, str(e.value))
