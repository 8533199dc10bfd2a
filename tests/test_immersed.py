"""The coupled immersed scene: dry scenes stay fluid-free, divergence, restart,
fields + XDMF, guards, and a vmapped batch against single runs."""
import xml.etree.ElementTree as ET

import h5py
import jax
import jax.numpy as jnp
import numpy as np
import pytest

from vigs_jax import build, config, io
from vigs_jax.dem.model import DEMModel
from vigs_jax.errors import Error, SimulationError
from vigs_jax.models.coupled import CoupledModel, CoupledState
from vigs_jax.run import chunk_fn, restart, simulate
from helpers import TINY_BED

TINY = config.deep_update(TINY_BED, {"time": {"duration": 0.02}, "fluid": {
    "enabled": True, "cells_per_diameter": 4, "coupling_interval": 15, "field_rate": 100.0}})


@pytest.fixture(scope="module")
def immersed(tmp_path_factory):
    cfg = config.from_dict(TINY)
    path = tmp_path_factory.mktemp("imm") / "ref.h5"
    res = simulate(cfg, path, progress=False)
    return cfg, path, res


def test_dry_scene_traces_no_fluid():
    cfg = config.from_dict({k: v for k, v in TINY.items() if k != "fluid"})
    assert cfg.scene.fluid is None and cfg.params.fluid_density == 0.0
    dem = build(cfg.scene)
    assert type(dem) is DEMModel
    params = jax.tree_util.tree_map(jnp.asarray, cfg.params)
    state = dem.init_state(
                           np.stack([np.linspace(-0.015, 0.015, 30), np.full(30, 0.05), np.zeros(30)], 1), params)
    assert not hasattr(state, "fluid") and not hasattr(state, "hydro")
    text = str(jax.make_jaxpr(lambda s: dem.step(s, params))(state))
    assert "dot_general" not in text  # the pressure solve's matrix products are absent


def test_layout_fields_and_xdmf(immersed):
    cfg, path, res = immersed
    nx, ny, nz = cfg.scene.fluid.shape
    with h5py.File(path, "r") as f:
        run = io.RunFile(f)
        assert run.dataset("fluid_force").shape == run.dataset("position").shape
        assert run.dataset("fluid_force").attrs["unit"] == "N"
        np.testing.assert_allclose(run.static["buoyancy"], [0, 1000 * np.pi / 6 * 1e-6 * 9.81, 0], rtol=1e-12)
        assert f["fields/velocity/value"].shape == (3, nz, ny, nx, 3)  # t = 0, 0.01, 0.02; stored z, y, x
        # read back in (x, y, z) order it equals the state's cell-centred field
        dem = build(cfg.scene)
        want = np.asarray(dem.fields(res.state, jax.tree_util.tree_map(jnp.asarray, cfg.params))["velocity"])
        np.testing.assert_allclose(run.fields(2, 3)["velocity"][0], want, atol=1e-12)
        np.testing.assert_allclose(run.field_times, [0.0, 0.01, 0.02], atol=1e-12)
        a = run.fields(-1)["alpha"][0]
        assert 0.0 <= a.min() and a.max() == 1.0
        assert run.series("cfl")[1].shape == run.series("kinetic_energy")[1].shape
        names = {f"{n}/value" for n in f["fields"]}
    root = ET.parse(str(path).replace(".h5", ".xdmf")).getroot()
    items = [d for d in root.iter("DataItem") if d.get("Format") == "HDF"]
    assert len(items) == 3 * 3
    for d in items:
        assert d.text.split(":/fields/")[1] in names


def test_divergence_free_in_the_fluid_every_fluid_step(immersed):
    cfg, path, res = immersed
    dem = build(cfg.scene)
    params = jax.tree_util.tree_map(jnp.asarray, cfg.params)
    state = res.state
    n_c = cfg.scene.fluid.coupling_interval

    def one(s, _):
        s = jax.lax.fori_loop(0, n_c, lambda _, x: dem.step(x, params), s)
        return s, (dem.max_divergence(s), s.fluid.cfl)

    state, (div, cfl) = jax.jit(lambda s: jax.lax.scan(one, s, None, length=20))(state)
    assert float(jnp.max(div)) < 1e-6, div
    assert float(jnp.max(cfl)) > 0


def test_restart_continues_the_same_immersed_trajectory(immersed, tmp_path):
    cfg, path, res = immersed
    c = config.from_dict(config.deep_update(TINY, {"initial": {"packing": str(path)}}))
    straight = simulate(c, tmp_path / "a.h5", progress=False)
    simulate(c, tmp_path / "b.h5", progress=False, duration=0.01)
    cont = restart(tmp_path / "b.h5", duration=0.02, progress=False)
    np.testing.assert_allclose(np.asarray(cont.state.dem.pos), np.asarray(straight.state.dem.pos), atol=1e-12)
    for a, b in zip(cont.state.fluid.u, straight.state.fluid.u):
        np.testing.assert_allclose(np.asarray(a), np.asarray(b), atol=1e-10)
    with io.open_run(tmp_path / "a.h5") as fa, io.open_run(tmp_path / "b.h5") as fb:
        assert fb.field_times.shape == fa.field_times.shape
        np.testing.assert_allclose(fb.fields(-1)["velocity"], fa.fields(-1)["velocity"], atol=1e-10)


def test_cfl_guard_stops_with_time_cause_and_setting(immersed, tmp_path):
    cfg, path, res = immersed
    c = config.from_dict(config.deep_update(TINY, {"initial": {"packing": str(path)},
                                                   "fluid": {"max_cfl": 1e-4}}))
    out = tmp_path / "g.h5"
    with pytest.raises(SimulationError) as e:
        simulate(c, out, progress=False)
    msg = str(e.value)
    assert "fluid CFL above fluid.max_cfl" in msg and "t = " in msg and "fluid.coupling_interval" in msg
    # the step that tripped: a fluid step (every 15th DEM step), found by the runner's
    # locator through the coupled model's own advance (issue 17, item 6)
    k = e.value.time / (15 * 1e-5)
    assert k >= 1 and k == pytest.approx(round(k), abs=1e-6), msg
    with io.open_run(out, min_snapshots=1, checkpoint=True) as run:  # still a valid file with the initial snapshot
        assert run.checkpoint_time == 0.0


@pytest.mark.parametrize("adaptive", [0.0, 0.5])
def test_cfl_guard_bounds_one_advective_substep(immersed, tmp_path, adaptive):
    """max_cfl bounds the CFL of one advective update: with the advection sub-cycled
    4x (a fixed count, or adaptive at CFL 0.5 per sub-step) a run whose step CFL exceeds
    max_cfl (and stopped under the old, per-step rule) goes through, and its recorded
    step CFL stays below 4 max_cfl."""
    cfg, path, res = immersed
    with io.open_run(path) as f:
        c = float(np.max(f.series("cfl")[1]))
    lim = 0.5 * c
    run = config.from_dict(config.deep_update(TINY, {"initial": {"packing": str(path)},
                                                     "fluid": {"max_cfl": lim, "advection_substeps": 4,
                                                               "advection_cfl": adaptive}}))
    out = tmp_path / "s.h5"
    simulate(run, out, progress=False)
    with io.open_run(out) as f:
        got = float(np.max(f.series("cfl")[1]))
    assert lim < got < 4 * lim, (c, got)


@pytest.mark.slow  # CI time: 85 s; test_sweep's vmapped cases against single runs stay in CI
def test_vmapped_batch_equals_single_runs(immersed):
    cfg, path, res = immersed
    dem = build(cfg.scene)
    p0 = jax.tree_util.tree_map(jnp.asarray, cfg.params)
    amps = [0.003, 0.005]
    singles = []
    fn = chunk_fn(dem, 15, 2, 2)
    for a in amps:
        s, _ = fn(res.state, p0.replace(amplitude=jnp.asarray(a)))
        singles.append(s)
    batch = dem.stack([res.state, res.state])
    pb = jax.tree_util.tree_map(lambda x: jnp.stack([x, x]), p0).replace(amplitude=jnp.asarray(amps))
    sb, _ = chunk_fn(dem, 15, 2, 2, batched=True)(batch, pb)
    for k, s in enumerate(singles):
        np.testing.assert_allclose(np.asarray(sb.dem.pos[k]), np.asarray(s.dem.pos), atol=1e-12)
        np.testing.assert_allclose(np.asarray(sb.fluid.u[1][k]), np.asarray(s.fluid.u[1]), atol=1e-10)


def test_config_errors_name_key_value_and_limit():
    for over, key in [({"cells_per_diameter": 1}, "fluid.cells_per_diameter"),
                      ({"viscosity": -1.0}, "fluid.viscosity"),
                      ({"coupling_interval": 200}, "fluid.coupling_interval"),
                      ({"ib_iterations": 0}, "fluid.ib_iterations")]:
        with pytest.raises(config.ConfigError) as e:
            config.from_dict(config.deep_update(TINY, {"fluid": over}))
        assert key in str(e.value) and "must be" in str(e.value)
    with pytest.raises(config.ConfigError) as e:
        config.from_dict(config.deep_update(TINY, {"scene": {"container": {"height": 0.1013}}}))
    assert "scene.container.height" in str(e.value) and "multiple of the fluid cell" in str(e.value)
    assert isinstance(CoupledModel, type) and io.FORMAT


def test_stream_function_finds_the_roll_of_a_known_flow():
    """u_y = U (1 - 2 r^2 / R^2) (zero net flux): psi = U (r^2/2 - r^4 / (2 R^2)),
    extremum at r = R / sqrt(2), positive (up at the axis)."""
    from vigs_jax.analysis import axisymmetric_mean, stream_function

    n, ny, dx, R = 40, 6, 0.05 / 20, 0.05
    origin = np.array([-0.05, 0.0, -0.05])
    x = origin[0] + (np.arange(n) + 0.5) * dx
    rr = np.hypot(x[:, None], x[None, :])
    uy = np.where(rr < R, 0.2 * (1 - 2 * rr**2 / R**2), 0.0)
    vel = np.zeros((2, n, ny, n, 3))
    vel[..., 1] = uy[None, :, None, :]
    alpha = np.ones((2, n, ny, n))
    r, y, u_r, u_y = axisymmetric_mean(vel, alpha, dx, origin, R)
    np.testing.assert_allclose(u_y[:, 0], 0.2 * (1 - 2 * r**2 / R**2), atol=0.01)
    psi = stream_function(r, u_y, dx)
    k = int(np.argmax(psi[:, 0]))
    assert abs(r[k] - R / np.sqrt(2)) <= 1.5 * dx and psi[k, 0] > 0
    assert np.abs(u_r).max() < 1e-12


def test_amplitude_ramp_is_smooth_and_consistent():
    """vibration.ramp_cycles: y = a R(t) sin(2 pi f t) with v = dy/dt, full amplitude after."""
    cfg = config.from_dict({k: v for k, v in TINY.items() if k != "fluid"} | {
        "vibration": {"amplitude": 0.004, "frequency": 50.0, "ramp_cycles": 2.0}})
    dem = build(cfg.scene)
    p = jax.tree_util.tree_map(jnp.asarray, cfg.params)
    assert float(p.ramp_time) == pytest.approx(0.04)
    t = np.linspace(0.0, 0.06, 6001)
    ph = jnp.stack([jnp.asarray(50.0 * t % 1.0), jnp.zeros_like(jnp.asarray(t)), jnp.asarray(t)])
    y, v = jax.vmap(lambda q: dem.wall_offset(q, p), in_axes=1)(ph)
    y, v = np.asarray(y), np.asarray(v)
    dydt = np.gradient(y, t)
    assert np.abs(dydt[1:-1] - v[1:-1]).max() < 2e-3 * np.abs(v).max()
    assert y[0] == 0.0 and v[0] == 0.0
    late = t > 0.04
    np.testing.assert_allclose(y[late], 0.004 * np.sin(2 * np.pi * 50 * t[late]), atol=1e-12)


@pytest.mark.parametrize("start, k", [pytest.param(7, 25, marks=pytest.mark.slow), (7, 3),
                                      pytest.param(0, 30, marks=pytest.mark.slow)])  # CI time: 82 s, 51 s
def test_block_of_steps_equals_step_by_step(immersed, start, k):
    """advance (one coupling test per block) = k calls of step (a cond per
    step), from an unaligned start: the same spheres and fluid to round-off (XLA
    fuses the two programs differently: 4e-16 N in the forces, float64)."""
    cfg, path, res = immersed
    dem = build(cfg.scene)
    params = jax.tree_util.tree_map(jnp.asarray, cfg.params)
    s0 = jax.jit(lambda s: jax.lax.fori_loop(0, start, lambda _, x: dem.step(x, params), s))(res.state)
    want = jax.jit(lambda s: jax.lax.fori_loop(0, k, lambda _, x: dem.step(x, params), s))(s0)
    got = jax.jit(lambda s: dem.advance(s, params, k))(s0)
    assert int(got.dem.step) == int(want.dem.step) == int(s0.dem.step) + k
    close = lambda a, b: np.testing.assert_allclose(  # noqa: E731
        np.asarray(a), np.asarray(b), rtol=0, atol=1e-11 * float(np.abs(np.asarray(b)).max()))
    close(got.dem.pos, want.dem.pos)
    close(got.dem.vel, want.dem.vel)
    close(got.fluid.force, want.fluid.force)
    for a, b in zip(got.fluid.u, want.fluid.u):
        close(a, b)


def test_non_finite_fluid_sets_the_guard_bit(immersed):
    """A NaN or an inf in the velocity raises Error.FLUID_NONFINITE after the fluid
    step (tested through the CFL maximum and max|p|); a clean step does not."""
    ERR_FLUID_NONFINITE = int(Error.FLUID_NONFINITE)

    cfg, path, res = immersed
    dem = build(cfg.scene)
    params = jax.tree_util.tree_map(jnp.asarray, cfg.params)
    step = jax.jit(lambda s: dem.fluid_step(s, params))
    h = res.state.fluid
    bad_u = res.state.set(fluid=h.set(u=(h.u[0], h.u[1].at[3, 4, 2].set(jnp.nan), h.u[2])))
    inf_u = res.state.set(fluid=h.set(u=(h.u[0].at[2, 5, 3].set(jnp.inf), h.u[1], h.u[2])))
    assert isinstance(res.state, CoupledState)
    assert not int(step(res.state).dem.error) & ERR_FLUID_NONFINITE
    assert int(step(bad_u).dem.error) & ERR_FLUID_NONFINITE
    assert int(step(inf_u).dem.error) & ERR_FLUID_NONFINITE


@pytest.mark.slow  # CI time: 62 s; fluid.substeps is a diagnostic of docs/coupling_factors.md
def test_fluid_substeps_equal_short_fluid_steps_with_the_spheres_held(immersed):
    """fluid.substeps = 3: one coupling's fluid advance = three ib_fluid_step calls of
    dt_f / 3 at the same sphere motion (geometry built once), the held force their
    mean; the consistent blend is the forcing of both."""
    from vigs_jax.fluid.ib_step import ib_fluid_step

    cfg0, _, res = immersed
    cfg = config.from_dict(config.deep_update(TINY, {"fluid": {"substeps": 3, "ib_forcing": "consistent"}}))
    model = build(cfg.scene)
    params = jax.tree_util.tree_map(jnp.asarray, cfg.params)
    got = jax.jit(lambda s: model.fluid_step(s, params))(res.state)
    x, v, w = model.all_motion(res.state.dem, params)
    h, forces = res.state.fluid, []
    dt3 = float(cfg.params.dt) * 15 / 3
    for _ in range(3):
        h = ib_fluid_step(model.grid, h, x, v, w, cfg.scene.radius, params.fluid_density, params.viscosity, dt3,
                          n_force=cfg.scene.n_particles, forcing="consistent")
        forces.append(h.force)
    scale = float(jnp.abs(h.u[1]).max())
    np.testing.assert_allclose(np.asarray(got.fluid.u[1]), np.asarray(h.u[1]), rtol=0, atol=1e-10 * scale)
    want_f = np.mean(np.stack([np.asarray(f) for f in forces]), axis=0)
    np.testing.assert_allclose(np.asarray(got.fluid.force), want_f, rtol=0, atol=1e-10 * np.abs(want_f).max())
    assert cfg0.scene.fluid.substeps == 1


def test_force_timing_end_is_the_force_of_the_fields_the_step_leaves(immersed):
    """fluid.force_timing = end: the held force is the stress integral of the step's
    own result (same fields as the default, the force one step later in the default)."""
    from vigs_jax.fluid import ib

    cfg0, _, res = immersed
    cfg = config.from_dict(config.deep_update(TINY, {"fluid": {"force_timing": "end"}}))
    model = build(cfg.scene)
    params = jax.tree_util.tree_map(jnp.asarray, cfg.params)
    got = jax.jit(lambda s: model.fluid_step(s, params))(res.state)
    start = jax.jit(lambda s: build(cfg0.scene).fluid_step(s, params))(res.state)
    scale = float(jnp.abs(start.fluid.u[1]).max())
    np.testing.assert_allclose(np.asarray(got.fluid.u[1]), np.asarray(start.fluid.u[1]), rtol=0, atol=1e-12 * scale)
    x, _, _ = model.all_motion(res.state.dem, params)
    n = cfg.scene.n_particles
    cov = jax.tree_util.tree_map(lambda q: q[:n], ib.cover(model.grid, x, cfg.scene.radius))
    want, _ = ib.hydro_force(model.grid, cov, got.fluid.u, got.fluid.p, params.fluid_density, params.viscosity)
    np.testing.assert_allclose(np.asarray(got.fluid.force), np.asarray(want), rtol=1e-6,
                               atol=1e-9 * float(jnp.abs(want).max()))
    assert not np.allclose(np.asarray(got.fluid.force), np.asarray(start.fluid.force))
