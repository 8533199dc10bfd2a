"""Readers polling a live run (issue 17, item 2): how often each reader succeeds.

Starts ``vigs run`` on the tests' tiny bed (30 spheres, float32) in a child process
and, while it writes, reads the file in turn with plain ``h5py.File(path, "r")``
(default HDF5 locking), ``vigs info``, ``vigs summary`` and (every few rounds)
``vigs analyze`` — the CLI readers in this process through ``vigs_jax.cli.main``.
Prints, per reader, the reads that succeeded and the failures with their first line.

    PYTHONPATH=. python benchmarks/live_readers.py [--duration 0.3] [--analyze-every 6]
"""
from __future__ import annotations

import argparse
import collections
import contextlib
import io
import os
import subprocess
import sys
import tempfile
import time

sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), "..", "tests"))


OVERLAPS = collections.Counter()   # plain h5py reads during which the writer wrote (its counter moved)
ATTEMPTS = collections.Counter()   # calls of fn inside read_live, by reader
CALLS = collections.Counter()      # calls of read_live, by reader


def plain_h5py(path):
    import h5py

    try:
        from vigs_jax.outputs.live import generation
    except ImportError:                # the code before the counter
        generation = lambda p: None    # noqa: E731
    g0 = generation(path)
    with h5py.File(path, "r") as f:
        t = f["particles/spheres/position/time"][()]
        x = f["particles/spheres/position/value"][-1]
        ck = float(f["vigs_jax/checkpoint"].attrs["time"])
    g1 = generation(path)
    if g0 is not None and (g0 != g1 or g0 & 1):
        OVERLAPS["h5py"] += 1
    assert x.shape == (30, 3) and t.shape[0] >= 1 and ck <= t[-1] + 1e-12, (x.shape, t.shape, ck)
    return t.shape[0]


def count_attempts(name):
    """Count the attempts read_live makes (0 for the code before read_live existed)."""
    try:
        from vigs_jax.outputs import live
    except ImportError:
        return contextlib.nullcontext()
    real = live.read_live

    def counted(fn, path, **kw):
        CALLS[name] += 1

        def once():
            ATTEMPTS[name] += 1
            return fn()
        return real(once, path, **kw)

    @contextlib.contextmanager
    def patched():
        live.read_live = counted
        try:
            yield
        finally:
            live.read_live = real
    return patched()


def cli(argv):
    from vigs_jax.cli import main

    out, err = io.StringIO(), io.StringIO()
    try:
        with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
            code = main(argv)
    except SystemExit as e:
        raise RuntimeError(str(e.code)) from None
    if code != 0:
        raise RuntimeError(f"exit {code}: {err.getvalue().strip()[:200]}")
    return out.getvalue()


def main():
    import yaml

    from helpers import TINY_BED
    from vigs_jax import config

    ap = argparse.ArgumentParser()
    ap.add_argument("--duration", type=float, default=0.3)
    ap.add_argument("--analyze-every", type=int, default=6)
    a = ap.parse_args()
    d = tempfile.mkdtemp()
    cfg = os.path.join(d, "tiny.yaml")
    with open(cfg, "w") as fh:
        yaml.safe_dump(config.deep_update(TINY_BED, {"time": {"duration": a.duration}, "precision": "float32"}), fh)
    path = os.path.join(d, "live.h5")
    env = dict(os.environ, PYTHONPATH=os.pathsep.join(
        p for p in (os.path.dirname(os.path.dirname(os.path.abspath(__file__))), os.environ.get("PYTHONPATH")) if p))
    tic = time.time()
    p = subprocess.Popen([sys.executable, "-m", "vigs_jax.cli", "run", cfg, "-o", path, "-q"],
                         stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env)
    readers = {"h5py": lambda: plain_h5py(path), "info": lambda: cli(["info", path]),
               "summary": lambda: cli(["summary", path]),
               "analyze": lambda: cli(["analyze", path, "--out", os.path.join(d, "an"), "--field-cycles", "1",
                                       "--voronoi-cells", "3", "-q"])}
    ok, bad = collections.Counter(), collections.defaultdict(collections.Counter)
    rounds = 0
    while p.poll() is None:
        import h5py

        try:
            with h5py.File(path, "r") as f:
                started = f["particles/spheres/position/time"].shape[0] > 1
        except Exception:
            started = False
        if not started:
            time.sleep(0.2)
            continue
        rounds += 1
        for name, fn in readers.items():
            if name == "analyze" and rounds % a.analyze_every != 0:
                continue
            if p.poll() is not None:
                break
            try:
                with count_attempts(name):
                    fn()
                ok[name] += 1
            except Exception as e:
                bad[name][f"{type(e).__name__}: {str(e).splitlines()[0][:150] if str(e) else ''}"] += 1
    _, err = p.communicate()
    print(f"writer exit {p.returncode} after {time.time() - tic:.1f} s; {rounds} polling rounds")
    if p.returncode:
        print(err[-2000:])
    for name in readers:
        extra = (f"  overlapped a write {OVERLAPS[name]}" if name == "h5py" else
                 f"  retried {ATTEMPTS[name] - CALLS[name]}" if ATTEMPTS[name] else "")
        print(f"{name:8s} ok {ok[name]:4d}  failed {sum(bad[name].values()):4d}{extra}")
        for msg, n in bad[name].most_common():
            print(f"           {n:4d} x {msg}")


if __name__ == "__main__":
    main()
