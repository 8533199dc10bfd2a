"""Clean exits (issue 17, item 3): Ctrl-C -> 130, SIGTERM -> 143, no crash, a valid file.

The CLI runs a tiny scene in a subprocess; the signal is sent once the first
chunk after t = 0 is in the file (polled with plain h5py while the run is live,
then read by ``vigs info``; before Ctrl-C, also by ``summary``, ``analyze`` and plain
h5py while it grows: issue 17, item 2), and the file must then open with its checkpoint.
~30 s each (one small compile).
"""
import os
import signal
import subprocess
import sys
import time

import h5py
import pytest
import yaml

from vigs_jax import config, io

from test_run import TINY


def _first_chunk_written(path) -> bool:
    try:  # plain h5py with its default locking: a reader polling a live run (issue 17, item 2)
        with h5py.File(path, "r") as f:
            return f["particles/spheres/position/time"].shape[0] > 1 and "vigs_jax/checkpoint" in f
    except Exception:  # not created yet, or caught between two writes
        return False


def _poll_readers(out, tmp_path, p, rounds=4):
    """`vigs info`, `summary`, plain h5py and (once) `vigs analyze` on the running file, while
    it grows; the CLI readers retry a read that met a chunk's write (outputs/live.py)."""
    import contextlib
    import io as _io

    from vigs_jax.cli import main

    sizes = []
    for k in range(rounds):
        assert p.poll() is None
        with contextlib.redirect_stdout(_io.StringIO()):
            assert main(["info", str(out)]) == 0
            assert main(["summary", str(out)]) == 0
            if k == 0:
                assert main(["analyze", str(out), "--out", str(tmp_path / "an"), "--field-cycles", "1",
                             "--voronoi-cells", "3", "-q"]) == 0
        with h5py.File(out, "r") as f:                   # plain h5py, default locking
            sizes.append(f["particles/spheres/position/time"].shape[0])
    assert (tmp_path / "an" / "summary.json").exists() and sizes[-1] > sizes[0], sizes


@pytest.mark.parametrize("sig, code, word", [(signal.SIGINT, 130, "interrupted"),
                                             (signal.SIGTERM, 143, "SIGTERM")])
def test_signal_exits_cleanly_and_leaves_a_valid_file(tmp_path, sig, code, word):
    cfg_path = tmp_path / "tiny.yaml"
    # long enough to be running when the signal comes after the readers' polls (5 s of
    # this scene once ran to its end first on CI: 28.8 s wall)
    cfg_path.write_text(yaml.safe_dump(config.deep_update(TINY, {"time": {"duration": 100.0},
                                                                 "precision": "float32"})))
    out = tmp_path / "run.h5"
    env = dict(os.environ, PYTHONPATH=os.pathsep.join(p for p in (os.path.dirname(os.path.dirname(
        os.path.abspath(io.__file__))), os.environ.get("PYTHONPATH")) if p))
    p = subprocess.Popen([sys.executable, "-m", "vigs_jax.cli", "run", str(cfg_path), "-o", str(out), "-q"],
                         stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env)
    try:
        t0 = time.time()
        while not _first_chunk_written(out):
            assert p.poll() is None, p.communicate()[1]
            assert time.time() - t0 < 300, "no chunk written in 300 s"
            time.sleep(0.2)
        from vigs_jax.cli import main
        assert main(["info", str(out)]) == 0            # `vigs info` reads the running file
        if sig == signal.SIGINT:                         # every reader polls it (issue 17, item 2)
            _poll_readers(out, tmp_path, p)
        p.send_signal(sig)
        _, err = p.communicate(timeout=120)
    finally:
        if p.poll() is None:
            p.kill()
    assert p.returncode == code, err
    assert word in err and "Traceback" not in err and "Segmentation" not in err, err
    with io.open_run(out, min_snapshots=2, checkpoint=True) as run:
        assert run.checkpoint_time == pytest.approx(run.times[-1])
        assert run.n_snapshots == 1 + round(run.checkpoint_time * 400)


@pytest.mark.parametrize("sig, code", [(signal.SIGINT, 130), (signal.SIGTERM, 143)])
def test_a_signal_after_the_work_is_done_ends_teardown_without_a_traceback(sig, code):
    """signals.finished (cli.main, after a command returned): a signal during interpreter
    teardown exits at once with 128 + signal and prints nothing (it used to raise
    Interrupted inside jax's atexit callback: 'Exception ignored ... Traceback', exit 0)."""
    src = ("import os, signal, time\n"
           "from vigs_jax.outputs import signals\n"
           "signals.install(); signals.finished()\n"
           f"os.kill(os.getpid(), {int(sig)}); time.sleep(30)\n")
    r = subprocess.run([sys.executable, "-c", src], capture_output=True, text=True, timeout=60)
    assert r.returncode == code and r.stderr == "", (r.returncode, r.stderr)


def test_a_signal_swallowed_by_a_finalizer_is_raised_at_the_next_write():
    """A signal that lands while Python runs a finalizer raises there, where Python can only
    print "Exception ignored" and go on (a SIGTERM once left a CI run running for 120 s): the
    handler records it, the unraisable hook drops it quietly, and the next critical section
    (a chunk's write) raises it before writing; cli.main clears it once handled."""
    import gc

    from vigs_jax.outputs import signals

    hook = sys.unraisablehook
    seen = []
    sys.unraisablehook = lambda info: seen.append(info)
    try:
        sys.unraisablehook = signals._unraisable(sys.unraisablehook)

        class Finalized:
            def __del__(self):
                signals._handler(signal.SIGTERM, None)   # the signal arrives in here

        Finalized()
        gc.collect()
        assert seen == []                                # dropped quietly, not printed
        with pytest.raises(signals.Interrupted) as e:
            with signals.critical():
                raise AssertionError("the section must not run")
        assert e.value.exit_code == 143
        signals.clear()
        with signals.critical():                         # handled: nothing owed any more
            pass
        class Broken:                                    # any other unraisable error still reaches the hook
            def __del__(self):
                raise ValueError("x")

        Broken()
        gc.collect()
        assert len(seen) == 1 and isinstance(seen[0].exc_value, ValueError)
    finally:
        signals.clear()
        sys.unraisablehook = hook
