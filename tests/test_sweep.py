"""`vigs sweep`: cases equal single runs, sharding over 4 CPU devices changes nothing,
a failing case leaves the others, an overflow re-allocates the whole batch, bad input."""
import copy
import dataclasses
import os
import subprocess
import sys

import jax
import jax.numpy as jnp
import numpy as np
import pytest
import yaml

from vigs_jax import config, io
from vigs_jax.config import ConfigError
from vigs_jax.dem.geometry import random_insertion
from vigs_jax import build
from vigs_jax.packing import settle
from vigs_jax.outputs import open_sweep
from vigs_jax.sweep import batch_stepper, case_mesh, load_sweep, read_summary, run_sweep

POS, KE = "particles/spheres/position/value", "observables/kinetic_energy/value"

BASE = {
    "scene": {"particles": {"count": 40, "diameter": 0.01}, "container": {"radius": 0.025, "height": 0.1},
              "wall": {"enabled": True, "height": 0.02}},
    "vibration": {"amplitude": 0.004, "frequency": 50.0},
    "time": {"dt": 1.0e-5, "duration": 0.02},
    "output": {"snapshot_rate": 400.0, "series_interval": 5.0e-4, "chunk_snapshots": 4},
    "initial": {"fill_fraction": 0.3, "settle_max_time": 0.3, "settle_ke": 1.0e-6},
    "precision": "float64",
}
GRID = {"vibration.amplitude": [0.004, 0.008], "material.restitution": [0.6, 0.95]}


@pytest.fixture(scope="module")
def packing(tmp_path_factory):
    cfg = config.from_dict(BASE)
    dem = build(cfg.scene)
    p = jax.tree_util.tree_map(jnp.asarray, cfg.params)
    pos = random_insertion(40, 0.005, 0.025, 0.0265, 0.3, 0)
    state, info = settle(cfg, dem, p, dem.init_state(pos, p), progress=False)
    path = tmp_path_factory.mktemp("pack") / "bed.npz"
    io.save_packing(path, state.pos, cfg.to_yaml(), info)
    return str(path)


def _sweep_dict(packing, grid=GRID, **over):
    base = config.deep_update(BASE, {"initial": {"packing": packing}})
    return {"base": base, "grid": grid, "window_from": 0.0, **over}


@pytest.fixture(scope="module")
def swept(packing, tmp_path_factory):
    out = tmp_path_factory.mktemp("sweep") / "s.h5"
    sw = load_sweep(_sweep_dict(packing, batch_size=4))
    return sw, out, run_sweep(sw, out, progress=False)


def test_cases_equal_single_runs(swept, tmp_path):
    sw, out, res = swept
    assert sw.n_cases == 4 and res["status"] == ["done"] * 4
    with open_sweep(out) as f:
        pos = f[POS][()]
        ke = f[KE][()]
        np.testing.assert_allclose(f["cases/vibration.amplitude"][()], [0.004, 0.004, 0.008, 0.008])
        np.testing.assert_allclose(f["cases/material.restitution"][()], [0.6, 0.95, 0.6, 0.95])
    assert pos.shape == (8, 4, 40, 3) and not np.isnan(pos).any()
    for c in (1, 2):                       # two cases differing in amplitude and restitution
        # the single run in its own process: in the full suite an in-process compile here
        # segfaulted inside XLA (twice in CI, not reproduced with this file alone)
        cfg_path = tmp_path / f"case{c}.yaml"
        cfg_path.write_text(sw.configs[c].to_yaml())
        single = tmp_path / f"single{c}.h5"
        r = subprocess.run([sys.executable, "-m", "vigs_jax.cli", "run", str(cfg_path), "-o", str(single), "-q"],
                           capture_output=True, text=True, timeout=900)
        assert r.returncode == 0, r.stderr[-2000:]
        with io.open_run(single) as run:
            np.testing.assert_allclose(pos[:, c], run.snapshots("position", slice(1, None)), rtol=0, atol=1e-12)
            np.testing.assert_allclose(ke[:, c], run.series("kinetic_energy")[1], rtol=1e-10, atol=1e-15)
    # the summary is the window mean of the stored series; the CSV holds the same numbers
    np.testing.assert_allclose(res["etk_mean_J"], ke.mean(0), rtol=1e-12)
    rows = np.genfromtxt(str(out).replace(".h5", ".csv"), delimiter=",", names=True, dtype=None, encoding=None)
    np.testing.assert_allclose(rows["etk_mean_J"], res["etk_mean_J"], rtol=1e-5)
    s = read_summary(out)
    assert s["status"] == ["done"] * 4 and np.ptp(s["etk_mean_J"]) > 0


def test_sharded_over_4_devices_and_padding_equal_one_device(swept, packing, tmp_path):
    """4 CPU devices (XLA_FLAGS), one batch of 8 (4 cases + 4 padded copies), against 1 device."""
    sw, out, _ = swept
    d = _sweep_dict(packing, batch_size=8)
    path = tmp_path / "s4.yaml"
    path.write_text(yaml.safe_dump(d, sort_keys=False))
    env = dict(os.environ, XLA_FLAGS="--xla_force_host_platform_device_count=4")
    r = subprocess.run([sys.executable, "-m", "vigs_jax.cli", "sweep", str(path), "-o", str(tmp_path / "s4.h5"),
                        "-q"], env=env, capture_output=True, text=True, timeout=900)
    assert r.returncode == 0, r.stderr[-2000:]
    assert "on 4 device(s)" in r.stderr
    with open_sweep(out) as a, open_sweep(tmp_path / "s4.h5") as b:
        # equal up to round-off grown over 2000 steps of contacts (XLA vectorises 1 and 4 cases differently)
        for k, tol in ((POS, 1e-11), ("particles/spheres/velocity/value", 1e-8), (KE, 1e-10)):
            np.testing.assert_allclose(b[k][()], a[k][()], rtol=0, atol=tol)
        assert b[POS].shape == a[POS].shape   # padding is not written


def test_failing_case_is_marked_and_others_finish(packing, tmp_path):
    # E = 5e4 Pa: legal dt, but the layer's impacts overlap spheres by ~0.5 d -> overlap guard
    d = _sweep_dict(packing, grid={"material.youngs_modulus": [5.0e7, 5.0e4]}, batch_size=2)
    d["base"] = config.deep_update(d["base"], {"vibration": {"amplitude": 0.01, "frequency": 40.0},
                                               "time": {"duration": 0.04}})
    sw = load_sweep(d)
    res = run_sweep(sw, tmp_path / "f.h5", progress=False)
    assert res["status"][0] == "done"
    assert res["status"][1].startswith("failed: simulation stopped at t = ") and "overlap" in res["status"][1]
    # the member's time is its tripping DEM step's (issue 17, item 6): against the model
    # stepped one by one from the member's start (the sweep's state: the shared packing
    # evaluated with its own material), within one step (batched and single round-off)
    from test_run import _first_stop_step
    from vigs_jax.sweep import _evaluate_batch

    cfg = sw.configs[1]
    dem = build(cfg.scene)
    p = jax.tree_util.tree_map(jnp.asarray, cfg.params)
    s0 = _evaluate_batch(dem)(dem.stack([dem.init_state(io.load_packing(cfg.run.packing), p)]),
                              jax.tree_util.tree_map(lambda x: x[None], p))
    # buffers 3x: the reference steps without replays, and the impacts overflow the cell list
    # (at step 121 with the sweep's sizes; dropped contacts then move its overlap guard)
    k = _first_stop_step(dem, dem.reallocate(jax.tree_util.tree_map(lambda x: x[0], s0), p, factor=3.0), p, 4000)
    t = float(res["status"][1].split("t = ")[1].split(" s")[0])
    assert abs(t - (k + 1) * 1e-5) <= 1.0001e-5 and abs(t / 5e-4 - round(t / 5e-4)) > 1e-6, (t, k)
    with open_sweep(tmp_path / "f.h5") as f:
        pos = f[POS][()]
    assert not np.isnan(pos[:, 0]).any() and np.isnan(pos[-1, 1]).all()
    assert np.isfinite(res["etk_mean_J"][0])


def test_overflow_in_one_case_reallocates_the_batch(swept):
    sw, _, _ = swept
    cfg = sw.configs[0]
    dem = build(cfg.scene)
    from vigs_jax.sweep import _globalize
    p = [jax.tree_util.tree_map(jnp.asarray, c.params) for c in sw.configs[:2]]
    s0 = dem.init_state(io.load_packing(cfg.run.packing), p[0])
    caps = dem.capacities(s0)
    # far too few pair slots (resize never sizes below the need: cut them by hand), and a stale
    # reference so that the first step rebuilds the list and overflows; the big state rebuilds too
    # (histories zeroed in both: the cut drops the histories of the pairs beyond slot k)
    k = dem.occupancy(s0, p[0]).pairs // 2
    s0 = s0.set(pair_shear=jnp.zeros_like(s0.pair_shear), pair_touch=jnp.zeros_like(s0.pair_touch),
                pair_roll=None if s0.pair_roll is None else jnp.zeros_like(s0.pair_roll))
    stale = lambda s: s.set(nbr=s.nbr.set(reference_position=s.nbr.reference_position + 1.0))  # noqa: E731
    small = stale(s0.set(nbr=dataclasses.replace(s0.nbr, idx=s0.nbr.idx[:, :k], max_occupancy=k),
                         pair_shear=s0.pair_shear[:k], pair_touch=s0.pair_touch[:k],
                         pair_roll=None if s0.pair_roll is None else s0.pair_roll[:k]))
    s0 = stale(s0)
    mesh = case_mesh()
    pb = _globalize(jax.tree_util.tree_map(lambda *x: np.stack(x), *p), mesh)
    failed = np.zeros(2, bool)
    step = batch_stepper(dem, pb, 50, 1, 50 * float(cfg.params.dt), lambda t: 2, mesh, failed)
    big = step(_globalize(dem.stack([s0, s0]), mesh), 0.0)
    got = step(_globalize(dem.stack([small, small]), mesh), 0.0)
    assert not got.stop.any() and got.replays >= 1 and dem.capacities(got.state).pairs > k
    np.testing.assert_allclose(np.asarray(got.state.pos), np.asarray(big.state.pos), rtol=0, atol=1e-13)


def test_bad_sweeps_name_the_key(packing):
    good = _sweep_dict(packing)
    cases = [
        ({"grid": {"scene.particles.count": [40, 50]}}, "change the scene"),
        ({"grid": {"material.restitution": [0.5, 1.5]}}, "material.restitution"),
        ({"grid": {"vibration.amplitude": []}}, "non-empty"),
        ({"grid": {"vibration.amplitude": {"from": 0.001, "to": 0.01}}}, "from, to, num"),
        ({"window_from": 5.0}, "window_from"),
        ({"batch_size": 0}, "batch_size"),
        ({"bogus": 1}, "unknown sweep key 'bogus'"),
        ({"grid": {"time.dt": [1e-5, 5e-6]}}, "time step"),
    ]
    for over, msg in cases:
        d = copy.deepcopy(good)
        d.update(over)
        with pytest.raises(ConfigError, match=msg):
            load_sweep(d)
    # the failing case and its value are named
    d = copy.deepcopy(good)
    d["grid"] = {"material.restitution": [0.5, 1.5]}
    with pytest.raises(ConfigError, match=r"case 1 \(material.restitution = 1.5\)"):
        load_sweep(d)


@pytest.mark.slow
def test_two_processes_equal_one(swept, packing, tmp_path):
    """jax.distributed on this machine: 2 processes x 2 CPU devices, one global mesh of 4."""
    sw, out, _ = swept
    path = tmp_path / "mp.yaml"
    path.write_text(yaml.safe_dump(_sweep_dict(packing, batch_size=4), sort_keys=False))
    env = dict(os.environ, XLA_FLAGS="--xla_force_host_platform_device_count=2")
    port = 20000 + os.getpid() % 20000
    procs = [subprocess.Popen([sys.executable, "-m", "vigs_jax.cli", "sweep", str(path), "-o",
                               str(tmp_path / "mp.h5"), "-q", "--coordinator", f"localhost:{port}",
                               "--num-processes", "2", "--process-id", str(r)], env=env,
                              stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True) for r in (0, 1)]
    errs = [p.communicate(timeout=900)[1] for p in procs]
    assert all(p.returncode == 0 for p in procs), errs[0][-2000:] + errs[1][-2000:]
    assert "on 4 device(s), 2 process(es)" in errs[0]
    with open_sweep(out) as a, open_sweep(tmp_path / "mp.h5") as b:
        for k, tol in ((POS, 1e-11), (KE, 1e-10)):
            np.testing.assert_allclose(b[k][()], a[k][()], rtol=0, atol=tol)
        assert [s.decode() for s in b["cases/status"][()]] == ["done"] * 4
