"""Writes that cannot lose completed work (issue 17, item 1) and one writer per file (item 2).

The run writer's chunk path (run.WriterObserver -> run.guarded_write) is driven
with synthetic chunks (numpy rows, a small pytree state): no simulation, no compile.
A failure injected at every write of a chunk, and file-size limits (``ulimit -f``,
EFBIG) at several sizes, must stop with one OutputError and leave a file that
opens with every chunk completed before it, checkpoint included.
"""
import os
import subprocess
import sys
import textwrap

import h5py
import numpy as np
import pytest

from vigs_jax import config
from vigs_jax.errors import OutputError
from vigs_jax.outputs import open_run

from test_bad_inputs import TINY

N, SPP, K = 30, 10, 4          # spheres, series per snapshot, snapshots per chunk
SNAP_DT = 1 / 400.0


def _env():
    """The environment of a child process, with this checkout's vigs_jax first on the path."""
    import vigs_jax

    root = os.path.dirname(os.path.dirname(os.path.abspath(vigs_jax.__file__)))
    return dict(os.environ, PYTHONPATH=os.pathsep.join(p for p in (root, os.environ.get("PYTHONPATH")) if p))


def _writer(path):
    from vigs_jax.models import build
    from vigs_jax.outputs import RunWriter

    cfg = config.from_dict(TINY)
    return RunWriter(path, cfg, build(cfg.scene)), cfg


def _chunk(i):
    from vigs_jax.runner import Chunk

    rng = np.random.default_rng(i)
    snaps = {k: rng.random((K, N, 3)) for k in ("pos", "vel", "omega", "force")}
    snaps["wall_y"] = rng.random(K)
    series = {"ke": rng.random((K, SPP)), "ke_rot": rng.random((K, SPP)),
              "counts": rng.integers(0, 5, (K, SPP, 5)).astype(np.int32)}
    state = {"pos": rng.random((N, 3)), "idx": np.arange(8 * N, dtype=np.int32), "t": np.float64(i)}
    return Chunk(state, (i + 1) * K * SNAP_DT, (snaps, series, K), np.zeros(1, np.int64), 0)


def _observer(w):
    from vigs_jax.run import WriterObserver

    return WriterObserver(w, None, None, 25, 1e-5, 0, 0)


def _write_initial(w):
    from vigs_jax.run import _write, guarded_write

    def initial():
        w.write_initial(np.zeros((N, 3)))
        z = np.zeros((1, N, 3))
        _write(w, [0.0], {"pos": z, "vel": z, "omega": z, "force": z, "wall_y": np.zeros(1)}, None, None)
        w.write_checkpoint({"pos": np.zeros((N, 3))}, 0.0)
    guarded_write(w, initial, 10**4)


def _check_consistent(path, n_chunks):
    with open_run(path, checkpoint=True) as run:
        assert run.n_snapshots == 1 + K * n_chunks
        assert run.checkpoint_time == pytest.approx(n_chunks * K * SNAP_DT)
        assert run.series_times.shape[0] == K * SPP * n_chunks
        for name in ("position", "velocity", "angular_velocity", "contact_force"):
            assert run.dataset(name).shape[0] == run.n_snapshots
        assert run.snapshots("wall_displacement").shape[0] == run.n_snapshots
        assert "checkpoint_new" not in run.f["vigs_jax"]


def _count_calls(monkeypatch):
    """How many h5 appends + checkpoint leaves one chunk writes."""
    import vigs_jax.outputs.checkpoint as ck
    import vigs_jax.outputs.h5 as h5

    calls = [0]
    real_append, real_create = h5.append, h5py.Group.create_dataset

    def append(ds, v):
        calls[0] += 1
        return real_append(ds, v)

    def create(self, *a, **k):
        calls[0] += 1
        return real_create(self, *a, **k)
    monkeypatch.setattr(h5, "append", append)
    monkeypatch.setattr(h5py.Group, "create_dataset", create)
    return calls, (h5, real_append, real_create, ck)


def test_failure_injected_at_every_write_of_a_chunk(tmp_path, monkeypatch):
    calls, _ = _count_calls(monkeypatch)
    w, _ = _writer(tmp_path / "count.h5")
    _write_initial(w)
    obs = _observer(w)
    obs.on_chunk(_chunk(0), 0.0)
    c0 = calls[0]
    obs.on_chunk(_chunk(1), K * SNAP_DT)
    per_chunk = calls[0] - c0
    w.close()
    assert per_chunk >= 10
    monkeypatch.undo()

    import vigs_jax.outputs.h5 as h5
    real_append, real_create = h5.append, h5py.Group.create_dataset
    for k in range(per_chunk):
        path = tmp_path / f"fail{k}.h5"
        w, _ = _writer(path)
        _write_initial(w)
        obs = _observer(w)
        obs.on_chunk(_chunk(0), 0.0)         # one complete chunk
        n = [0]

        def boom():
            n[0] += 1
            if n[0] == k + 1:
                raise OSError(28, "No space left on device (injected)")

        def append(ds, v):
            boom()
            return real_append(ds, v)

        def create(self, *a, **kw):
            boom()
            return real_create(self, *a, **kw)
        monkeypatch.setattr(h5, "append", append)
        monkeypatch.setattr(h5py.Group, "create_dataset", create)
        with pytest.raises(OutputError) as e:
            obs.on_chunk(_chunk(1), K * SNAP_DT)
        monkeypatch.undo()
        msg = str(e.value)
        assert str(path) in msg and "No space left" in msg and f"t = {K * SNAP_DT:.6f} s" in msg, msg
        w.close()
        _check_consistent(path, 1)


def test_file_size_limits_stop_cleanly(tmp_path):
    """ulimit -f at several sizes (EFBIG), in a child process: one OutputError, a whole file."""
    sizes = [90_000, 130_000, 180_000, 260_000, 400_000]
    script = textwrap.dedent(f"""
        import resource, sys
        sys.path.insert(0, {os.path.dirname(__file__)!r})
        from vigs_jax._platform import set_precision
        set_precision("float64")
        from test_write_failures import _writer, _write_initial, _observer, _chunk
        from vigs_jax.errors import OutputError
        soft, hard = resource.getrlimit(resource.RLIMIT_FSIZE)
        for size in {sizes!r}:
            resource.setrlimit(resource.RLIMIT_FSIZE, (size, hard))
            path = {str(tmp_path)!r} + f"/u{{size}}.h5"
            n = 0
            try:
                w, _ = _writer(path)
                _write_initial(w)
                obs = _observer(w)
                for i in range(100):
                    obs.on_chunk(_chunk(i), i * {K * SNAP_DT!r})
                    n += 1
                w.close()
                print(size, "no-failure", n)
            except OutputError as e:
                w.close(quiet=True)
                print(size, n, "|", e)
            except Exception as e:
                print(size, "OTHER", type(e).__name__, e)
            resource.setrlimit(resource.RLIMIT_FSIZE, (soft, hard))
    """)
    r = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, timeout=300, env=_env())
    assert r.returncode == 0 and "Traceback" not in r.stderr, r.stderr
    lines = [ln for ln in r.stdout.splitlines() if ln.split()[0].isdigit()]
    assert len(lines) == len(sizes), r.stdout
    done = []
    for ln in lines:
        size, n, *_ = ln.split()
        assert n.isdigit() and "|" in ln and "File too large" in ln, ln
        path = tmp_path / f"u{size}.h5"
        assert os.path.getsize(path) <= int(size)
        if "nothing was written" in ln:      # no room for the first snapshot (the CLI removes the file)
            assert int(n) == 0
        else:
            _check_consistent(path, int(n))
        done.append(int(n))
    assert done == sorted(done) and done[-1] >= 3 and done[-1] > done[0], lines  # more room, more chunks


def test_one_writer_per_file_readers_welcome(tmp_path, capsys):
    """A live writer (a child holding a RunWriter) keeps its file: a second run, --force and a
    restart are refused naming its pid, nothing changes; info and plain h5py read it meanwhile."""
    from vigs_jax.cli import main
    from vigs_jax.outputs import RunWriter
    from vigs_jax.outputs.lock import FileBusy

    path = tmp_path / "live.h5"
    script = textwrap.dedent(f"""
        import sys, time
        sys.path.insert(0, {os.path.dirname(__file__)!r})
        from vigs_jax._platform import set_precision
        set_precision("float64")
        from test_write_failures import _writer, _write_initial, _observer, _chunk
        w, _ = _writer({str(path)!r})
        _write_initial(w)
        _observer(w).on_chunk(_chunk(0), 0.0)
        print("ready", flush=True)
        sys.stdin.readline()
        w.close()
    """)
    import signal

    handlers = {s: signal.getsignal(s) for s in (signal.SIGINT, signal.SIGTERM)}  # `main(["run"...])` sets them
    p = subprocess.Popen([sys.executable, "-c", script], stdin=subprocess.PIPE, stdout=subprocess.PIPE,
                         stderr=subprocess.PIPE, text=True, env=_env())
    try:
        assert p.stdout.readline().strip() == "ready", p.stderr.read()
        before = path.read_bytes()
        cfg = tmp_path / "c.yaml"
        cfg.write_text(__import__("yaml").safe_dump(TINY))
        for argv in (["run", str(cfg), "-o", str(path), "--force", "-q"], ["run", "--restart", str(path)]):
            with pytest.raises(SystemExit) as e:
                main(argv)
            assert f"process {p.pid}" in str(e.value) and str(path) in str(e.value), e.value
        with pytest.raises(FileBusy, match=f"process {p.pid}"):
            RunWriter(path, config.from_dict(TINY), None)       # refused before HDF5 truncates
        with pytest.raises(FileBusy):
            RunWriter(path, config.from_dict(TINY), None, mode="a")
        assert path.read_bytes() == before
        assert main(["info", str(path)]) == 0 and "5 snapshots" in capsys.readouterr().out
        with h5py.File(path, "r") as f:                         # plain h5py, default locking
            assert f["particles/spheres/position/value"].shape[0] == 5
    finally:
        for s_, h in handlers.items():
            signal.signal(s_, h)
        p.communicate("\n", timeout=60)
    assert p.returncode == 0
    _check_consistent(path, 1)
    w = RunWriter(path, config.from_dict(TINY), None, mode="a")     # free again once it ended
    w.close()


def test_failure_before_the_first_snapshot_leaves_no_file(tmp_path):
    """simulate() creates its file first; a failure while making the initial state removes it
    (a stub would block the next run with "exists")."""
    from vigs_jax.run import simulate

    np.savez(tmp_path / "p7.npz", position=np.zeros((7, 3)))
    cfg = config.from_dict(config.deep_update(TINY, {"initial": {"packing": str(tmp_path / "p7.npz")}}))
    with pytest.raises(config.ConfigError, match="holds 7 spheres"):
        simulate(cfg, tmp_path / "o.h5", progress=False)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["p7.npz"]


def test_failure_between_deleting_and_moving_the_checkpoint_keeps_the_new_one(tmp_path, monkeypatch):
    """The new checkpoint is complete when the old one is deleted: the rollback moves it in,
    so the chunk it belongs to is kept."""
    w, _ = _writer(tmp_path / "mv.h5")
    _write_initial(w)
    obs = _observer(w)
    obs.on_chunk(_chunk(0), 0.0)
    real_move, calls = h5py.Group.move, [0]

    def move(self, a, b):
        calls[0] += 1
        if calls[0] == 1:
            raise OSError(5, "Input/output error (injected)")
        return real_move(self, a, b)
    monkeypatch.setattr(h5py.Group, "move", move)
    with pytest.raises(OutputError, match=f"t = {2 * K * SNAP_DT:.6f} s"):
        obs.on_chunk(_chunk(1), K * SNAP_DT)
    monkeypatch.undo()
    w.close()
    _check_consistent(tmp_path / "mv.h5", 2)
