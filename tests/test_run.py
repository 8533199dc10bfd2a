"""Driver and output: HDF5 layout, restart continuity, interrupted runs, guards, CLI."""
import subprocess
import sys

import numpy as np
import pytest
import yaml

from vigs_jax import config, io
from vigs_jax.dem.state import COUNT_COLUMNS
from vigs_jax.run import SimulationError, restart, simulate
from helpers import TINY_BED

TINY = TINY_BED


@pytest.fixture(scope="module")
def settled(tmp_path_factory):
    cfg = config.from_dict(TINY)
    path = tmp_path_factory.mktemp("runs") / "ref.h5"
    res = simulate(cfg, path, progress=False)
    return cfg, path, res


def test_layout_units_and_config(settled):
    cfg, path, res = settled
    with io.open_run(path) as run:
        assert run.meta["format"] == io.FORMAT and run.meta["version"] == io.VERSION
        assert run.config.to_dict() == cfg.to_dict()
        n_snap = 1 + 16
        assert run.dataset("position").shape == (n_snap, 30, 3)
        t = run.times
        assert t[-1] == pytest.approx(0.04)
        np.testing.assert_allclose(np.diff(t), 1 / 400, rtol=1e-9)
        # the layer moves as a sin(2 pi f t), exactly
        np.testing.assert_allclose(run.snapshots("wall_displacement"), 0.004 * np.sin(2 * np.pi * 50 * t), atol=1e-12)
        _, ke = run.series("kinetic_energy")
        assert ke.shape == (160,)
        assert run.series("new_contacts")[1].shape == (160, 5)
        assert run.series_attrs("new_contacts")["columns"].split(",") == list(COUNT_COLUMNS)
        for name in ("position", "velocity", "angular_velocity", "contact_force"):
            assert run.dataset(name).attrs["unit"] in ("m", "m/s", "rad/s", "N")
            assert run.dataset(name).maxshape[0] is None
        assert run.series_attrs("kinetic_energy")["unit"] == "J"
        assert run.checkpoint_time == pytest.approx(0.04)
        v = run.snapshots("velocity", -1)
        mass = run.static["mass"]
    # the last series value is E_TK of the last snapshot
    assert ke[-1] == pytest.approx(0.5 * mass * np.sum(v**2), rel=1e-12)
    assert np.all(np.isfinite(ke)) and ke.max() > 0


def test_restart_continues_the_same_trajectory(settled, tmp_path):
    cfg, path, res = settled
    with io.open_run(path) as run:
        p0 = run.static["initial_position"]
    # same start for both runs: the settled packing of the reference run
    c = config.from_dict(config.deep_update(TINY, {"initial": {"packing": str(path)}}))
    straight = simulate(c, tmp_path / "a.h5", progress=False)
    half = simulate(c, tmp_path / "b.h5", progress=False, duration=0.02)
    assert half.t == pytest.approx(0.02)
    cont = restart(tmp_path / "b.h5", duration=0.04, progress=False)
    assert cont.t == pytest.approx(0.04)
    np.testing.assert_allclose(np.asarray(cont.state.pos), np.asarray(straight.state.pos), rtol=0, atol=1e-13)
    np.testing.assert_allclose(np.asarray(cont.state.vel), np.asarray(straight.state.vel), rtol=0, atol=1e-10)
    with io.open_run(tmp_path / "a.h5") as fa, io.open_run(tmp_path / "b.h5") as fb:
        np.testing.assert_allclose(fb.snapshots("position"), fa.snapshots("position"), atol=1e-13)
        assert fb.series_times.shape == fa.series_times.shape
    assert p0.shape == (30, 3)


def test_interrupted_run_leaves_a_valid_file(settled, tmp_path):
    cfg, path, _ = settled
    c = config.from_dict(config.deep_update(TINY, {"initial": {"packing": str(path)}}))
    calls = []

    def stop(t):
        calls.append(t)
        if len(calls) == 2:
            raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        simulate(c, tmp_path / "cut.h5", progress=False, on_chunk=stop)
    with io.open_run(tmp_path / "cut.h5", checkpoint=True) as run:
        assert run.n_snapshots == 1 + 2 * 4
        assert run.series_times.shape[0] == 2 * 4 * 10
        assert run.checkpoint_time == pytest.approx(calls[-1])
        assert np.all(np.isfinite(run.snapshots("position")))
    # and it can be finished from its checkpoint
    done = restart(tmp_path / "cut.h5", duration=0.04, progress=False)
    assert done.t == pytest.approx(0.04)


def _first_stop_step(model, state, params, n_steps: int) -> int:
    """Reference: the 0-based index of the first DEM step after which a stop bit is set,
    stepping ``model.step`` one by one in a scan of its own (not the runner's code)."""
    import jax

    from vigs_jax.errors import STOP

    @jax.jit
    def errors(s, p):
        return jax.lax.scan(lambda x, _: (lambda y: (y, model.error(y)))(model.step(x, p)), s, None,
                            length=n_steps)[1]
    hit = np.flatnonzero((np.asarray(errors(state, params)).reshape(n_steps, -1) & int(STOP)).any(1))
    assert hit.size, "the reference never trips"
    return int(hit[0])


def test_guard_stops_with_time_cause_and_setting(settled, tmp_path):
    from vigs_jax import runner
    from vigs_jax.models import build
    from vigs_jax.packing import initial_state

    _, path, _ = settled
    c = config.from_dict(config.deep_update(TINY, {"initial": {"packing": str(path)},
                                                    "material": {"youngs_modulus": 2.0e3}}))
    with pytest.raises(SimulationError) as e:
        simulate(c, tmp_path / "soft.h5", progress=False)
    msg = str(e.value)
    assert "t = " in msg and "overlap" in msg and "youngs_modulus" in msg
    # the time of the DEM step that tripped (issue 17, item 6), not the end of its chunk
    # (4 snapshots = 0.01 s) nor of its series interval (25 steps): against a reference
    # that steps the model one by one from the same start
    model, params = build(c.scene), runner.device_params(c.params)
    k = _first_stop_step(model, initial_state(c, model, params, progress=False), params, 1000)
    assert abs(e.value.time - (k + 1) * 1e-5) <= 1e-5 * (1 + 1e-9), (msg, k)
    assert f"t = {(k + 1) * 1e-5:.6f} s" in msg and 0 < e.value.time < 0.01
    with io.open_run(tmp_path / "soft.h5", min_snapshots=1):     # still a valid file
        pass


def test_cli_run_and_validate(tmp_path):
    cfg_path = tmp_path / "tiny.yaml"
    tiny = config.deep_update(TINY, {"time": {"duration": 0.01}, "precision": "float32"})
    cfg_path.write_text(yaml.safe_dump(tiny))
    out = tmp_path / "out.h5"
    r = subprocess.run([sys.executable, "-m", "vigs_jax.cli", "run", str(cfg_path), "-o", str(out), "-q"],
                       capture_output=True, text=True, timeout=600)
    assert r.returncode == 0, r.stderr
    with io.open_run(out) as run:
        assert run.dataset("position").dtype == np.float32
        assert run.times[-1] == pytest.approx(0.01)
    r = subprocess.run([sys.executable, "-m", "vigs_jax.cli", "run", str(cfg_path), "-o", str(out)],
                       capture_output=True, text=True, timeout=600)
    assert r.returncode != 0 and "exists" in r.stderr           # never overwrites silently
    bad = tmp_path / "bad.yaml"
    bad.write_text(yaml.safe_dump({"material": {"restitution": 1.5}}))
    r = subprocess.run([sys.executable, "-m", "vigs_jax.cli", "validate", str(bad)],
                       capture_output=True, text=True, timeout=120)
    assert r.returncode == 2 and "material.restitution" in r.stderr and "1.5" in r.stderr


def test_cli_analyze_writes_figures_and_key_scalars(settled, tmp_path):
    import json

    from vigs_jax.analysis import series
    from vigs_jax.cli import main

    cfg, path, res = settled
    out = tmp_path / "an"
    assert main(["analyze", str(path), "--compare", str(path), "--out", str(out), "--field-cycles", "1",
                 "--voronoi-cells", "4", "-q"]) == 0
    summary = json.loads((out / "summary.json").read_text())
    s = summary[path.name]
    for key in ("etk_norm_cycle_mean", "etk_norm_cycle_std", "spectral_peak_hz", "convection", "p_c", "p_d",
                "one_minus_wt_quantiles"):
        assert key in s
    with io.open_run(path) as run:
        ts, ke = run.series("kinetic_energy")
        mass = run.static["mass"]
    norm = mass * 0.004**2 * 50.0**2
    _, means = series.cycle_means(ts, ke / norm, 50.0, s["window_s"][0])
    assert s["etk_norm_cycle_mean"] == pytest.approx(means.mean(), rel=1e-12)
    pngs = sorted(p.name for p in out.glob("*.png"))
    assert len(pngs) == 13 and "fig14_convection.png" in pngs  # dry: no Fig. 17


def test_cli_analyze_bad_input(settled, tmp_path):
    from vigs_jax.cli import main

    with pytest.raises(SystemExit, match="no such run file"):
        main(["analyze", str(tmp_path / "missing.h5"), "--out", str(tmp_path)])
    _, path, _ = settled
    with pytest.raises(SystemExit, match=r"--voronoi-cells = 1.0 is out of range: must be >= 2 cells per d"):
        main(["analyze", str(path), "--voronoi-cells", "1", "--out", str(tmp_path)])
    with pytest.raises(SystemExit, match=r"--voronoi-directions = 10 is out of range: must be >= 64 rays per cell"):
        main(["analyze", str(path), "--voronoi-directions", "10", "--out", str(tmp_path)])
    with pytest.raises(SystemExit, match=r"fewer than 2 snapshots at t >= 5.0 s \(run ends at 0.04"):
        main(["analyze", str(path), "--from", "5", "--out", str(tmp_path)])
