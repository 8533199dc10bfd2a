"""VWGI support-radius candidates: cost against the field error (issue 5, item 3).

On real snapshots of the dry paper run (Voronoi volumes at d/6), the VWGI fields
(velocity, E_K, C) on the paper's 0.8 d mesh are computed with the paper's
candidate set (h = d .. 6 d in steps of 0.5 d, 11 candidates) and with coarser
and finer sets. Each set reports its time per snapshot and the RMS difference of
C and of |u| at the bed points (time-averaged C >= 0.1) against the finest set
(h = d .. 6 d in steps of 0.25 d).

    python validation/vwgi_candidates.py RUN.h5 [--snapshots 40] [--json docs/vwgi_candidates.json]
"""
from __future__ import annotations

import argparse
import json
import os
import sys
import time


def main(argv=None) -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("run")
    ap.add_argument("--snapshots", type=int, default=40)
    ap.add_argument("--json", default="docs/vwgi_candidates.json")
    a = ap.parse_args(argv)
    import vigs_jax  # noqa: F401
    import jax
    import jax.numpy as jnp
    import numpy as np

    from vigs_jax.analysis import voronoi, vwgi
    from vigs_jax.outputs import open_run

    with open_run(a.run, min_snapshots=a.snapshots) as f:
        raw = f.config.to_dict()
        n = f.n_snapshots
        sl = slice(n - a.snapshots, n)
        x, v = f.snapshots("position", sl), f.snapshots("velocity", sl)
        wy, sites = f.snapshots("wall_displacement", sl), f.static["wall_sites"]
        mass = f.static["mass"]
    d = raw["scene"]["particles"]["diameter"]
    R, H = raw["scene"]["container"]["radius"], raw["scene"]["container"]["height"]
    y_wall = raw["scene"]["wall"]["height"]
    N = x.shape[1]
    lat = voronoi.make_lattice(R, 0.0, H, d / 6, d)
    vol_fn = jax.jit(lambda p: voronoi.voronoi_volumes(lat, p))
    vols = []
    for k in range(len(x)):
        allp = np.concatenate([x[k], sites + np.array([0.0, wy[k], 0.0])])
        vols.append(np.asarray(vol_fn(jnp.asarray(allp, jnp.float32)))[:N])
    vols = np.stack(vols)
    c = (np.pi * d**3 / 6) / vols
    ek = 0.5 * mass * np.sum(v * v, -1)
    vals = np.concatenate([v, ek[..., None], c[..., None]], -1)
    mesh = vwgi.cylinder_mesh(R, y_wall, H, 0.8 * d)
    sets = {"step 1.0 d (6)": (1.0, 6.0, 1.0), "step 0.5 d (11, paper)": (1.0, 6.0, 0.5),
            "step 0.25 d (21, reference)": (1.0, 6.0, 0.25), "d..3 d step 0.5 d (5)": (1.0, 3.0, 0.5)}
    out = {}
    fields = {}
    for name, (lo, hi, st) in sets.items():
        hs = vwgi.h_candidates(d, lo, hi, st)
        lattice = vwgi.MeshLattice(mesh, 0.8 * d, float(hs.max()))
        fn = jax.jit(lambda p, vo, y: vwgi.interpolate_on_lattice(lattice, p, vo, y, hs))
        res = [fn(jnp.asarray(x[0]), jnp.asarray(vols[0]), jnp.asarray(vals[0]))]
        jax.block_until_ready(res[0].values)
        t = time.perf_counter()
        res = [fn(jnp.asarray(x[k]), jnp.asarray(vols[k]), jnp.asarray(vals[k])) for k in range(len(x))]
        jax.block_until_ready(res[-1].values)
        ms = 1e3 * (time.perf_counter() - t) / len(x)
        fields[name] = np.stack([np.asarray(r.values) for r in res])
        out[name] = {"candidates": len(hs), "ms_per_snapshot": ms,
                     "median_abs_1_minus_wt": float(np.median(np.abs(1 - np.stack([np.asarray(r.wt) for r in res]))))}
    ref = fields["step 0.25 d (21, reference)"]
    bed = vwgi.bed_mask(ref[..., 4].mean(0), 0.1)
    for name, f in fields.items():
        mc, mr = f[..., 4].mean(0)[bed], ref[..., 4].mean(0)[bed]
        um = np.linalg.norm(f[..., :3].mean(0), axis=-1)[bed]
        ur = np.linalg.norm(ref[..., :3].mean(0), axis=-1)[bed]
        out[name].update(rms_dC=float(np.sqrt(np.mean((mc - mr) ** 2))), rms_C=float(np.sqrt(np.mean(mr**2))),
                         rms_d_umean=float(np.sqrt(np.mean((um - ur) ** 2))), rms_umean=float(np.sqrt(np.mean(ur**2))),
                         bed_points=int(bed.sum()))
        print(name, json.dumps(out[name]), flush=True)
    os.makedirs(os.path.dirname(a.json) or ".", exist_ok=True)
    with open(a.json, "w") as fh:
        json.dump({"run": os.path.basename(a.run), "snapshots": a.snapshots, "sets": out}, fh, indent=1)
    return 0


if __name__ == "__main__":
    sys.exit(main())
