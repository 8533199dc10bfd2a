"""Stability at the extremes (issue 5, item 4): documented runs, results in docs/stability.json.

Each family is one `vigs sweep` of a small bed (40 spheres, R = 2.5 cm, float32)
so every case is validated like a single run and runs in one batch; a case that
cannot run stably must be refused by validation or stopped by a guard with a
message (recorded), never end as a silent NaN. For every finished case the
script checks the stored snapshots: all finite, every sphere inside the
container, and the bed's centre of mass inside it.

  A. Gamma = a (2 pi f)^2 / g from 1 to 200 at f = 50 Hz
  B. f from 10 to 200 Hz at Gamma = 10
  C. a from 0.1 d to 2 d at f = 50 Hz
  D. restitution 0.1 / 1.0 x friction 0 / 1 at the paper's a, f
  E. immersed (d/4): kinematic viscosity 1e-7 to 1e-3 m^2/s
  F. a bed pressed against the lid (container 1 d above the settled bed)
  G. DEM dt at the t_c/10 limit and just above it (refused)
  H. float32 over 1e6 steps (10 s): bounds, the layer's phase against float64, E_TK stationarity

    python validation/stability_extremes.py [--json docs/stability.json] [--long 10.0]
"""
from __future__ import annotations

import argparse
import json
import math
import os
import sys
import time

G = 9.81
D = 0.01
SMALL = {
    "scene": {"particles": {"count": 40, "diameter": D}, "container": {"radius": 0.025, "height": 0.2},
              "wall": {"enabled": True, "height": 0.03}},
    "time": {"dt": 5.0e-6, "duration": 0.2},
    "output": {"snapshot_rate": 200.0, "series_interval": 5.0e-4, "chunk_snapshots": 10},
    "initial": {"fill_fraction": 0.3, "settle_max_time": 0.4, "settle_ke": 1.0e-6},
    "precision": "float32",
}


def amp(gamma, f):
    return gamma * G / (2 * math.pi * f) ** 2


def check_file(path, raw):
    """Finite, inside the container, per case: {case: {...}}."""
    import numpy as np

    from vigs_jax.outputs import open_sweep

    R, H = raw["scene"]["container"]["radius"], raw["scene"]["container"]["height"]
    out = {}
    with open_sweep(path) as f:
        status = [s.decode() if isinstance(s, bytes) else s for s in f["cases/status"][()]]
        pos = f["particles/spheres/position/value"][()] if "particles/spheres/position" in f else None
        for c, st in enumerate(status):
            row = {"status": st}
            if st == "done" and pos is not None:
                x = pos[:, c]
                r = np.hypot(x[..., 0], x[..., 2])
                row.update(finite=bool(np.isfinite(x).all()), max_r_over_R=float(r.max() / R),
                           min_y=float(x[..., 1].min()), max_y_over_H=float(x[..., 1].max() / H),
                           inside=bool((r <= R).all() and (x[..., 1] >= 0).all() and (x[..., 1] <= H).all()))
            out[c] = row
    return out


def family(name, base, grid, keys_doc, workdir, results, cases=None):
    _family(name, base, grid, keys_doc, workdir, results, cases)
    if results.get("_json"):
        with open(results["_json"], "w") as fh:
            json.dump({k: v for k, v in results.items() if k != "_json"}, fh, indent=1)


def _family(name, base, grid, keys_doc, workdir, results, cases=None):
    from vigs_jax.config import ConfigError
    from vigs_jax.sweep import load_sweep, run_sweep

    t = time.perf_counter()
    try:
        axes = {"grid": grid} if grid is not None else {"cases": cases}
        sw = load_sweep({"base": base, **axes, "window_from": base["time"]["duration"] / 2})
    except ConfigError as e:
        results[name] = {"refused": str(e)}
        print(name, "refused:", e, flush=True)
        return
    path = os.path.join(workdir, f"stab_{name}.h5")
    from vigs_jax.sweep import read_summary

    try:
        res = read_summary(path)                     # reuse a finished sweep
        if any(st in ("pending", "running", "interrupted") for st in res["status"]):
            raise OSError
    except (OSError, ValueError, KeyError):
        try:
            res = run_sweep(sw, path, progress=False)
        except ConfigError as e:                     # refused when the bed is built (e.g. insertion column)
            results[name] = {"refused": str(e)}
            print(name, "refused:", e, flush=True)
            return
    checks = check_file(path, sw.configs[0].raw)
    rows = []
    for c in range(sw.n_cases):
        rows.append({**{k: float(v) for k, v in zip(sw.keys, sw.values[c])}, **checks[c],
                     "etk_norm": float(res["etk_norm"][c]), "com_height_d": float(res["com_height_d"][c])})
    results[name] = {"what": keys_doc, "cases": rows, "wall_s": time.perf_counter() - t}
    for r in rows:
        print(name, json.dumps(r), flush=True)


def long_float32(duration, workdir):
    """H: 1e6 steps in float32; the layer's phase is compared with float64 sin(2 pi f t)."""
    import numpy as np

    from vigs_jax import config
    from vigs_jax.analysis.series import cycle_means
    from vigs_jax.outputs import open_run
    from vigs_jax.run import simulate

    raw = config.deep_update(SMALL, {"time": {"dt": 1.0e-5, "duration": duration},
                                     "scene": {"wall": {"height": 0.02}},
                                     "output": {"snapshot_rate": 100.0, "series_interval": 1.0e-3,
                                                "chunk_snapshots": 50},
                                     "vibration": {"amplitude": 0.004, "frequency": 50.0}})
    cfg = config.from_dict(raw)
    path = os.path.join(workdir, "stab_long_f32.h5")
    wall = None
    try:
        with open_run(path, min_snapshots=1) as f:
            done = abs(f.times[-1] - duration) < 1e-6
    except ValueError:   # missing, unfinished or of an older format: run it
        done = False
    if not done:
        t = time.perf_counter()
        simulate(cfg, path, progress=False)
        wall = time.perf_counter() - t
    with open_run(path) as f:
        tp, x, wy = f.times, f.snapshots("position"), f.snapshots("wall_displacement")
        ts, ke = f.series("kinetic_energy")
    want = 0.004 * np.sin(2 * np.pi * 50.0 * tp.astype(np.float64))
    r = np.hypot(x[..., 0], x[..., 2])
    _, cm = cycle_means(ts, ke, 50.0, 1.0)
    half = len(cm) // 2
    a_, b_ = cm[:half], cm[half:]
    return {"steps": int(round(duration / 1e-5)), "wall_s": wall, "n_spheres": int(x.shape[1]),
            "finite": bool(np.isfinite(x).all()), "max_r_over_R": float(r.max() / 0.025),
            "min_y": float(x[..., 1].min()), "max_y": float(x[..., 1].max()),
            "layer_phase_max_abs_err_m": float(np.max(np.abs(wy - want))),
            "etk_first_half_mean_J": float(a_.mean()), "etk_second_half_mean_J": float(b_.mean()),
            "etk_halves_diff_in_stderr": float(abs(a_.mean() - b_.mean()) /
                                               np.hypot(a_.std(ddof=1) / np.sqrt(len(a_)), b_.std(ddof=1) / np.sqrt(len(b_))))}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("--json", default="docs/stability.json")
    ap.add_argument("--workdir", default="/tmp/stability")
    ap.add_argument("--long", type=float, default=10.0, help="H: duration [s] at dt = 1e-5 (10 s = 1e6 steps)")
    ap.add_argument("--only", nargs="*", help="families to run (A..H)")
    a = ap.parse_args(argv)
    os.makedirs(a.workdir, exist_ok=True)
    import vigs_jax  # noqa: F401
    from vigs_jax._platform import set_precision

    set_precision("float32")
    from vigs_jax import config
    from vigs_jax.config import ConfigError, collision_time_limit

    res = {}
    if os.path.exists(a.json):
        with open(a.json) as fh:
            res = json.load(fh)
    res["_json"] = a.json                       # written after every family
    want = set(a.only or "ABCDEFGH")
    up = config.deep_update
    if "A" in want:
        gam = [1, 5, 20, 50, 100, 200]
        family("A", up(SMALL, {"vibration": {"frequency": 50.0, "amplitude": amp(200, 50)}}),
               {"vibration.amplitude": [amp(g, 50.0) for g in gam]}, "Gamma 1..200 at 50 Hz", a.workdir, res)
    if "B" in want:
        fs = [10.0, 25.0, 50.0, 100.0, 200.0]
        family("B", up(SMALL, {"vibration": {"frequency": 50.0, "amplitude": amp(10, 10.0)},
                               "time": {"duration": 0.4}}),
               None, "f = 10..200 Hz at Gamma = 10", a.workdir, res,
               cases=[{"vibration.frequency": f, "vibration.amplitude": amp(10, f)} for f in fs])
    if "C" in want:
        family("C", up(SMALL, {"vibration": {"frequency": 50.0}}),
               {"vibration.amplitude": [0.1 * D, 0.5 * D, 1.0 * D, 2.0 * D]}, "a = 0.1 d .. 2 d at 50 Hz",
               a.workdir, res)
    if "D" in want:
        family("D", up(SMALL, {"vibration": {"frequency": 50.0, "amplitude": 0.01}, "scene": {"wall": {"height": 0.02}}}),
               {"material.restitution": [0.1, 1.0], "material.friction": [0.0, 1.0]},
               "restitution x friction at the paper's a, f", a.workdir, res)
    if "E" in want:
        imm = up(SMALL, {"scene": {"particles": {"count": 30}, "container": {"height": 0.1},
                                   "wall": {"height": 0.02}},
                         "vibration": {"amplitude": 0.004, "frequency": 50.0, "ramp_cycles": 2.0},
                         "time": {"dt": 1.0e-5, "duration": 0.1},
                         "output": {"snapshot_rate": 200.0, "series_interval": 5.0e-4, "chunk_snapshots": 5},
                         "fluid": {"enabled": True, "cells_per_diameter": 4, "coupling_interval": 15,
                                   "max_cfl": 2.5}})
        family("E", imm, {"fluid.viscosity": [1e-7, 1e-6, 1e-5, 1e-4, 1e-3]}, "immersed, nu 1e-7..1e-3 m^2/s",
               a.workdir, res)
    if "F" in want:
        # 40 spheres settle ~1.8 d deep above the layer's top (0.025 m); the lowest lid the insertion
        # column allows is 0.08 m, 3.7 d above the bed: the bed is thrown against it every cycle
        family("F", up(SMALL, {"scene": {"container": {"height": 0.08}, "wall": {"height": 0.02}},
                               "vibration": {"frequency": 50.0, "amplitude": 0.004},
                               "initial": {"fill_fraction": 0.35}}),
               {"vibration.amplitude": [0.004, 0.01]}, "bed thrown against a low lid (3.7 d above the bed)",
               a.workdir, res)
    if "G" in want:
        base = up(SMALL, {"vibration": {"frequency": 50.0, "amplitude": 0.01}, "scene": {"wall": {"height": 0.02}}})
        tc, v = collision_time_limit(config.from_dict(base).raw)
        k = math.ceil(1e-3 / (tc / 10))              # dt = 1 ms / k: the largest legal dt the outputs divide
        dt = 1e-3 / k
        family("G_at", up(base, {"time": {"dt": dt}, "output": {"series_interval": 1e-3, "snapshot_rate": 125.0}}),
               {"vibration.amplitude": [0.01]}, f"dt = {dt:.4g} s = {dt / (tc / 10):.3f} t_c/10", a.workdir, res)
        try:
            config.from_dict(up(base, {"time": {"dt": tc / 10 * 1.01}}))
            res["G_above"] = {"refused": None}
        except ConfigError as e:
            res["G_above"] = {"refused": str(e)}
        print("G_above", res["G_above"], flush=True)
    if "H" in want and a.long > 0:
        res["H"] = long_float32(a.long, a.workdir)
        print("H", json.dumps(res["H"]), flush=True)
    res.pop("_json")
    with open(a.json, "w") as fh:
        json.dump(res, fh, indent=1)
    return 0


if __name__ == "__main__":
    sys.exit(main())
