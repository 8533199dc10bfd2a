"""Sweep and natural-convection files under write failures and a second writer, and
readers of a file that is being written (issue 17, items 1 and 2; docs/reliability.md).

One child process runs ``vigs sweep`` (a 4-case sweep of the tiny bed in 2 batches,
a lattice packing: no settling) and ``vigs natconv`` (the coarse Table II cylinder)
under several file-size limits (``ulimit -f``, EFBIG) and with an exception injected
between two datasets, through ``cli.main`` (one compile for all), and ends with the
real entry point (``os._exit``) under a limit. Each must give exit 4, one message, and
a file that opens with every chunk (check) completed before the failure.
"""
import json
import os
import subprocess
import sys

import h5py
import numpy as np
import pytest
import yaml

from vigs_jax import config
from helpers import TINY_BED
from test_write_failures import SNAP_DT, _chunk, _env, _observer, _write_initial, _writer

DT_SNAP = 1 / 2000.0           # the sweep's snapshot interval: 80 snapshots in 0.04 s, 20 chunks per batch
SWEEP_SIZES = [8_000, 500_000, 1_000_000, 1_400_000, 1_800_000, 3_000_000]
NATCONV_SIZES = [150_000, 400_000]


def _lattice(n=30):
    """n spheres on a 3x3 lattice in layers above the tiny bed's layer (no overlap; they fall)."""
    xs = [-0.011, 0.0, 0.011]
    return np.array([(x, 0.03 + 0.012 * k, z) for k in range(4) for x in xs for z in xs][:n])


def _inputs(d):
    np.savez(d / "lat.npz", position=_lattice())
    base = config.deep_update(TINY_BED, {"initial": {"packing": str(d / "lat.npz")},
                                         "output": {"snapshot_rate": 2000.0, "series_interval": 2.5e-4,
                                                    "chunk_snapshots": 4}})
    sw = {"base": base, "grid": {"vibration.amplitude": [0.003, 0.004, 0.005, 0.006]}, "batch_size": 2,
          "window_from": 0.0, "store_particles": True}
    (d / "sw.yaml").write_text(yaml.safe_dump(sw, sort_keys=False))
    from vigs_jax import natconv

    nc = natconv.load("natconv_ra4.8e3", {"grid": {"dx": 0.0125}, "steady": {"check_steps": 200}})
    (d / "nc.yaml").write_text(yaml.safe_dump(config.to_dict(nc), sort_keys=False))
    return sw


CHILD = """
import contextlib, io, json, os, resource, sys
from vigs_jax.cli import main
d = sys.argv[1]
soft, hard = resource.getrlimit(resource.RLIMIT_FSIZE)

def run(name, argv, limit=None):
    err = io.StringIO()
    if limit:
        resource.setrlimit(resource.RLIMIT_FSIZE, (limit, hard))
    try:
        with contextlib.redirect_stderr(err):
            rc = main(argv)
    finally:
        resource.setrlimit(resource.RLIMIT_FSIZE, (soft, hard))
    print(json.dumps({"name": name, "rc": rc, "err": err.getvalue()}), flush=True)

for size in SWEEP_SIZES:
    run(f"sweep{size}", ["sweep", f"{d}/sw.yaml", "-o", f"{d}/s{size}.h5", "-q"], size)
import vigs_jax.outputs.h5 as h5
import vigs_jax.outputs.sweep_file as sf
real_put, real_append = sf._put, h5.append

def failing(real, at):            # the at-th call raises an I/O error
    n = [0]
    def f(*a):
        n[0] += 1
        if n[0] == at:
            raise OSError(5, "Input/output error (injected)")
        return real(*a)
    return f
sf._put = failing(real_put, 8 * 5 + 3)     # 8 datasets per chunk: the 3rd dataset of the 6th chunk fails
run("sweep-injected", ["sweep", f"{d}/sw.yaml", "-o", f"{d}/sx.h5", "-q"])
sf._put = real_put
for size in NATCONV_SIZES:
    run(f"natconv{size}", ["natconv", f"{d}/nc.yaml", "-o", f"{d}/n{size}.h5", "-q"], size)
h5.append = failing(real_append, 7 * 2 + 3)  # 7 appends per check: the 3rd of the 3rd check fails
run("natconv-injected", ["natconv", f"{d}/nc.yaml", "-o", f"{d}/nx.h5", "-q"])
h5.append = real_append
resource.setrlimit(resource.RLIMIT_FSIZE, (1_000_000, hard))   # the real entry point: os._exit(4)
sys.argv = ["vigs", "sweep", f"{d}/sw.yaml", "-o", f"{d}/cli.h5", "-q"]
main()
"""


def _rows_ok(f, cases, t_done):
    """Every row of these cases is written up to t_done [s] and NaN after (rolled back)."""
    for name in ("particles/spheres/position", "particles/spheres/velocity", "observables/kinetic_energy"):
        t, v = f[f"{name}/time"][()], f[f"{name}/value"][()]
        for c in cases:
            vc = v[:, c].reshape(len(t), -1)
            assert np.isfinite(vc[t <= t_done + 1e-12]).all(), (name, c, t_done)
            assert np.isnan(vc[t > t_done + 1e-12]).all(), (name, c, t_done)


@pytest.mark.slow  # 80 s; test_write_failures and the run's live-file tests stay
def test_sweep_and_natconv_survive_file_size_limits_and_injected_errors(tmp_path):
    from vigs_jax import natconv
    from vigs_jax.outputs import open_sweep

    _inputs(tmp_path)
    script = f"SWEEP_SIZES, NATCONV_SIZES = {SWEEP_SIZES!r}, {NATCONV_SIZES!r}\n" + CHILD
    r = subprocess.run([sys.executable, "-c", script, str(tmp_path)], capture_output=True, text=True,
                       timeout=600, env=_env())
    out = {o["name"]: o for o in map(json.loads, r.stdout.splitlines())}
    assert r.returncode == 4, r.stderr[-3000:]                     # the real entry point, under a limit
    errs = [ln for ln in r.stderr.splitlines() if ln.startswith("vigs")]
    assert "Traceback" not in r.stderr and "Exception ignored" not in r.stderr, r.stderr[-3000:]
    assert len(errs) == 2 and errs[1].startswith("vigs: output error: ") and "holds cases 0-1" in errs[1], errs
    held = {}
    for name, o in out.items():
        lines = [ln for ln in o["err"].splitlines() if ln.strip()]
        assert "Traceback" not in o["err"] and "Exception ignored" not in o["err"], o["err"]
        if o["rc"] == 4:
            assert [ln.startswith("vigs: output error: ") for ln in lines].count(True) == 1, lines
            held[name] = lines[-1].split("holds ")[-1] if "holds" in lines[-1] else "nothing"
        else:
            assert o["rc"] == 0, o
    s = {size: tmp_path / f"s{size}.h5" for size in SWEEP_SIZES}
    assert "cannot create the file" in out["sweep8000"]["err"] and not s[8000].exists()
    assert held["sweep500000"] == "nothing" and not s[500_000].exists()
    assert not (tmp_path / "s500000.csv").exists()
    expect = {1_000_000: ("cases 0-1 up to t = 0.032000 s", 0.032, 0.0),
              1_400_000: ("every case before 2 and cases 2-3 not started", 0.04, 0.0),
              1_800_000: ("every case before 2 and cases 2-3 up to t = 0.032000 s", 0.04, 0.032)}
    for size, (words, t01, t23) in expect.items():
        assert held[f"sweep{size}"] == words and os.path.getsize(s[size]) <= size
        with open_sweep(s[size]) as f:
            st = [x.decode() for x in f["cases/status"][()]]
            _rows_ok(f, [0, 1], t01)
            _rows_ok(f, [2, 3], t23)
        done = t01 == 0.04
        assert st == ["done"] * 2 * done + ["interrupted (output error)"] * 2 + ["pending"] * 2 * (not done), st
    assert out["sweep3000000"]["rc"] == 0
    with open_sweep(s[3_000_000]) as f:
        _rows_ok(f, [0, 1, 2, 3], 0.04)
    # the exception between two datasets of the 6th chunk: its rows are rolled back
    assert "writing a chunk failed (OSError: [Errno 5] Input/output error (injected))" in out["sweep-injected"]["err"]
    assert held["sweep-injected"] == "cases 0-1 up to t = 0.010000 s"
    with open_sweep(tmp_path / "sx.h5") as f:
        _rows_ok(f, [0, 1], 0.01)
        _rows_ok(f, [2, 3], 0.0)
    # natural convection: no room for the first check (no file left), room for one check
    assert held["natconv150000"] == "nothing" and not (tmp_path / "n150000.h5").exists()
    assert held["natconv400000"].startswith("every convergence check up to t = ") and "(1 check)" in \
        held["natconv400000"]
    back = natconv.read(tmp_path / "n400000.h5")
    assert back["history"]["time"].shape == (1,) and back["status"] == "stopped (OutputError)"
    assert "writing a convergence check failed (OSError" in out["natconv-injected"]["err"]
    assert "(2 checks)" in held["natconv-injected"]
    back = natconv.read(tmp_path / "nx.h5")
    assert back["history"]["time"].shape == (2,) and np.isfinite(back["temperature"]).all()
    with h5py.File(tmp_path / "nx.h5", "r") as f:
        assert "fields_new" not in f and f["fields"].attrs["checks"] == 2


HOLD = """
import sys
sys.path.insert(0, {tests!r})
from vigs_jax._platform import set_precision
set_precision("float64")
from vigs_jax import config, natconv
from vigs_jax.models import build
from vigs_jax.outputs import SweepWriter
from vigs_jax.outputs.natconv_file import NatconvWriter
from vigs_jax.sweep import load_sweep
sw = load_sweep({sweep!r})
w = SweepWriter({spath!r}, sw, build(sw.configs[0].scene), 80, 2)
cfg = natconv.load({ncfg!r})
grid = natconv.build(cfg)[0]
n = NatconvWriter({npath!r}, cfg, grid, natconv.numbers(cfg))
print("ready", flush=True)
sys.stdin.readline()
w.close()
n.finish({{"status": "done"}})
"""


def test_one_writer_per_sweep_and_natconv_file(tmp_path, capsys):
    """A live sweep or natconv writer keeps its file: a second `vigs sweep` / `vigs natconv`,
    --force included, is refused naming its pid before any compile, and nothing changes."""
    import signal

    from vigs_jax.cli import main
    from vigs_jax.outputs import SweepWriter
    from vigs_jax.outputs.lock import FileBusy
    from vigs_jax.sweep import load_sweep

    sw = _inputs(tmp_path)
    spath, npath = tmp_path / "live_s.h5", tmp_path / "live_n.h5"
    script = HOLD.format(tests=os.path.dirname(__file__), sweep=sw, spath=str(spath), ncfg=str(tmp_path / "nc.yaml"),
                         npath=str(npath))
    handlers = {s: signal.getsignal(s) for s in (signal.SIGINT, signal.SIGTERM)}
    p = subprocess.Popen([sys.executable, "-c", script], stdin=subprocess.PIPE, stdout=subprocess.PIPE,
                         stderr=subprocess.PIPE, text=True, env=_env())
    try:
        assert p.stdout.readline().strip() == "ready", p.stderr.read()
        before = {q: q.read_bytes() for q in (spath, npath)}
        for argv in (["sweep", str(tmp_path / "sw.yaml"), "-o", str(spath), "--force", "-q"],
                     ["natconv", str(tmp_path / "nc.yaml"), "-o", str(npath), "--force", "-q"]):
            with pytest.raises(SystemExit) as e:
                main(argv)
            assert f"process {p.pid}" in str(e.value) and argv[3] in str(e.value), e.value
        s = load_sweep(sw)
        from vigs_jax.models import build
        with pytest.raises(FileBusy, match=f"process {p.pid}"):     # past the check: refused before HDF5 truncates
            SweepWriter(spath, s, build(s.configs[0].scene), 80, 2)
        assert {q: q.read_bytes() for q in (spath, npath)} == before
        assert main(["info", str(spath)]) == 0 and "cases/status" in capsys.readouterr().out
        with h5py.File(npath, "r") as f:                             # plain h5py, default locking
            assert f["vigs_jax"].attrs["status"] == "running"
    finally:
        for s_, h in handlers.items():
            signal.signal(s_, h)
        p.communicate("\n", timeout=60)
    assert p.returncode == 0


WRITE = """
import sys, time
sys.path.insert(0, {tests!r})
from vigs_jax._platform import set_precision
set_precision("float64")
from test_write_failures import _writer, _write_initial, _observer, _chunk, K, SNAP_DT
w, _ = _writer({path!r})
_write_initial(w)
obs = _observer(w)
print("ready", flush=True)
import os
for i in range({n}):  # until the reader has seen enough (its stop file), or n chunks
    if os.path.exists({path!r} + ".stop"):
        break
    obs.on_chunk(_chunk(i), i * K * SNAP_DT)
    time.sleep(0.2)  # a run computes for seconds between chunks; at 0.05 s a loaded 2-core machine's
                     # reader met a write at every try for 20 s (2026-12-21) and gave up, as it should
w.close()
"""


@pytest.mark.filterwarnings("ignore::RuntimeWarning")   # `summary` of synthetic rows: empty cycle windows
def test_readers_poll_a_file_written_back_to_back(tmp_path):
    """A child writes run-file chunks back to back (synthetic rows, no compile) while this
    process polls it: `vigs info` and `summary` always see a consistent file (snapshot count
    and checkpoint of the same chunk); plain h5py opens it and, when its read met no write
    (the generation counter even and unchanged), reads it consistently too."""
    import contextlib
    import io

    from vigs_jax.cli import main
    from vigs_jax.outputs.live import generation

    path = tmp_path / "busy.h5"
    w, _ = _writer(tmp_path / "warm.h5")                 # the readers' imports before the race starts
    _write_initial(w)
    _observer(w).on_chunk(_chunk(0), 0.0)
    w.close()
    with contextlib.redirect_stdout(io.StringIO()):
        assert main(["info", w.path]) == 0 and main(["summary", w.path]) == 0
    # the writer goes on until this reader has what it needs (a slow reader on a loaded CI
    # machine saw only 3 distinct chunks of 60 written at a fixed pace), at most 1200 chunks
    p = subprocess.Popen([sys.executable, "-c", WRITE.format(tests=os.path.dirname(__file__), path=str(path), n=1200)],
                         stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=_env())
    seen, plain, overlapped = [], 0, 0
    try:
        assert p.stdout.readline().strip() == "ready", p.stderr.read()
        while p.poll() is None:
            buf = io.StringIO()
            with contextlib.redirect_stdout(buf):
                assert main(["info", str(path)]) == 0
                assert main(["summary", str(path)]) == 0
            line = buf.getvalue().splitlines()[0]
            n = int(line.split(", ")[1].split()[0])
            t_ck = float(line.split("checkpoint at t = ")[1].split()[0])
            assert n == 1 + round(t_ck / SNAP_DT), line               # one chunk's rows and its checkpoint
            seen.append(n)
            g0 = generation(path)
            try:
                with h5py.File(path, "r") as f:
                    m = f["particles/spheres/position/value"].shape[0]
                    t_ck = float(f["vigs_jax/checkpoint"].attrs["time"])
                ok = m == 1 + round(t_ck / SNAP_DT)
            except Exception:
                ok = False
            if g0 == generation(path) and not g0 & 1:
                assert ok, (m, t_ck)
                plain += 1
            else:
                overlapped += 1
            if len(seen) >= 12 and len(set(seen)) >= 6 and plain >= 6:
                open(str(path) + ".stop", "w").close()
    finally:
        if p.poll() is None:
            p.kill()
    assert p.wait() == 0, p.stderr.read()
    assert len(seen) >= 10 and seen == sorted(seen) and len(set(seen)) >= 5, seen
    assert plain >= 5, (plain, overlapped)


def test_writer_left_mid_unit_does_not_block_readers(tmp_path):
    """kill -9 inside a unit leaves the counter odd: readers do not wait for a dead writer."""
    from vigs_jax.cli import main
    from vigs_jax.outputs.live import generation

    w, _ = _writer(tmp_path / "odd.h5")
    _write_initial(w)
    _observer(w).on_chunk(_chunk(0), 0.0)
    w._bump()                          # as if it died inside a unit
    os.close(w._fd)                    # its lock gone (the kernel drops it at exit)
    w._fd = os.open(w.path, os.O_RDONLY)
    assert generation(w.path) & 1
    assert main(["info", w.path]) == 0
    w.f.close()
    os.close(w._fd)
