"""Accuracy of the analysis kernels on real paper-bed snapshots -> docs/analysis_accuracy.json.

  * Voronoi: the ray-cast estimator's (the default) and the lattice estimator's
    per-cell error against voro++ clipped to the cylinder (free spheres): rays for
    256 ... 1024 directions per cell (refined cells 8192 or 16384), lattices for
    spacings d/3 ... d/8, with and without splitting the cells cut by a bisector;
    each with its time per snapshot (float32);
  * VWGI: the jitted pair-list version against the brute-force O(N M H) one, and
    the distribution of |1 - W_t| at the mesh points inside the bed.

    python validation/analysis_accuracy.py RUN.h5 [RUN2.h5 ...] [--snapshots 400 1000 1500]
        [--only rays|lattice|vwgi ...]   (the other sections of the JSON are kept)
"""
from __future__ import annotations

import argparse
import json
import time
from functools import partial


_SECTIONS = {"voronoi_rays": "rays", "voronoi": "lattice", "vwgi": "vwgi"}


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("runs", nargs="+")
    ap.add_argument("--snapshots", type=int, nargs="+", default=[400, 1000, -1])
    ap.add_argument("--json", default="docs/analysis_accuracy.json")
    ap.add_argument("--only", nargs="+", choices=["rays", "lattice", "vwgi"], default=["rays", "lattice", "vwgi"],
                    help="sections to compute (the others are kept from an existing JSON)")
    args = ap.parse_args()

    import vigs_jax  # noqa: F401
    from vigs_jax.outputs import open_run
    import jax
    import jax.numpy as jnp
    import numpy as np

    import os

    from vigs_jax.analysis import voronoi, voronoi_rays, vwgi

    out = {"voronoi_rays": [], "voronoi": [], "vwgi": []}
    if os.path.exists(args.json):
        with open(args.json) as fh:
            old = json.load(fh)
        out.update({k: v for k, v in old.items() if k not in _SECTIONS or _SECTIONS[k] not in args.only})
        for key in _SECTIONS:
            if _SECTIONS[key] in args.only:
                out[key] = []
    for run in args.runs:
        with open_run(run) as f:
            raw = f.config.to_dict()
            sites = f.static["wall_sites"]
            snaps = [(k, f.snapshots("position", k), f.snapshots("velocity", k), f.snapshots("wall_displacement", k))
                     for k in args.snapshots if abs(k) < f.n_snapshots]
        sc = raw["scene"]
        d, R, H = sc["particles"]["diameter"], sc["container"]["radius"], sc["container"]["height"]
        n = sc["particles"]["count"]
        for k, pos, vel, wy in snaps:
            gen = np.concatenate([pos, sites + np.array([0, wy, 0])])
            ex = voronoi.exact_voronoi_volumes(gen, R, 0.0, H)
            g32 = jnp.asarray(gen, jnp.float32)
            for m, m2 in (((256, 8192), (512, 8192), (512, 16384), (1024, 16384)) if "rays" in args.only else ()):
                fn = jax.jit(partial(voronoi_rays.ray_voronoi_volumes, n_cells=n, radius=R, y0=0.0, y1=H,
                                     directions=m, refine_directions=m2))
                v, over = fn(g32)
                t0 = time.perf_counter()
                jax.block_until_ready(fn(g32))
                dt = time.perf_counter() - t0
                rel = np.abs(np.asarray(v) - ex[:n]) / ex[:n]
                row = {"run": run, "snapshot": k, "directions": m, "refine_directions": m2, "overflow": bool(over),
                       "mean": float(rel.mean()), "p95": float(np.percentile(rel, 95)),
                       "p99": float(np.percentile(rel, 99)), "max": float(rel.max()), "ms": 1e3 * dt}
                out["voronoi_rays"].append(row)
                print(json.dumps(row), flush=True)
            for cells in ((3, 4, 6, 8) if "lattice" in args.only else ()):
                lat = voronoi.make_lattice(R, 0.0, H, d / cells, d)
                for split in (False, True):
                    fn = jax.jit(partial(voronoi.voronoi_volumes, lat, split=split))
                    v = np.asarray(fn(g32))
                    t0 = time.perf_counter()
                    jax.block_until_ready(fn(g32))
                    dt = time.perf_counter() - t0
                    rel = np.abs(v[:n] - ex[:n]) / ex[:n]
                    row = {"run": run, "snapshot": k, "cells_per_d": cells, "split": split,
                           "mean": float(rel.mean()), "p95": float(np.percentile(rel, 95)),
                           "p99": float(np.percentile(rel, 99)), "max": float(rel.max()), "ms": 1e3 * dt}
                    out["voronoi"].append(row)
                    print(json.dumps(row), flush=True)
            if "vwgi" not in args.only:
                continue
            # VWGI on this snapshot with the exact volumes
            mesh = vwgi.cylinder_mesh(R, 0.0, H, 0.8 * d)
            hs = vwgi.h_candidates(d)
            c = (np.pi / 6) * d**3 / ex[:n]
            vals = np.concatenate([vel, c[:, None]], 1)
            cap = int(1.2 * int(vwgi.pair_list(jnp.asarray(mesh), jnp.asarray(pos), float(hs.max()), 1).count))
            res = vwgi.interpolate(jnp.asarray(mesh), jnp.asarray(pos, jnp.float32), jnp.asarray(ex[:n], jnp.float32),
                                   jnp.asarray(vals, jnp.float32), hs, cap)
            fb, wtb, hb = vwgi.interpolate_bruteforce(mesh, pos, ex[:n], vals, hs)
            bed = fb[:, 3] >= 0.2
            wt = np.abs(1 - np.asarray(res.wt))[bed]
            row = {"run": run, "snapshot": k, "mesh_points": len(mesh), "bed_points": int(bed.sum()),
                   "max_rel_diff_vs_bruteforce": float(np.max(np.abs(np.asarray(res.values) - fb)) / np.abs(fb).max()),
                   "same_h_fraction": float(np.mean(np.isclose(np.asarray(res.h), hb))),
                   "one_minus_wt_p50": float(np.median(wt)), "p90": float(np.percentile(wt, 90)),
                   "p99": float(np.percentile(wt, 99)), "fraction_below_0.2": float(np.mean(wt < 0.2)),
                   "h_chosen_histogram_d": np.bincount(np.round(np.asarray(res.h)[bed] / d * 2).astype(int) - 2,
                                                       minlength=11).tolist()}
            # baselines against a known field: y_j = a smooth field at the sphere centres,
            # compared with the same field at the bed's mesh points
            def truth(p):
                return np.sin(p[:, 0] / (3 * d)) + (p[:, 1] / (10 * d)) ** 2 + 0.5 * np.cos(p[:, 2] / (4 * d))
            yv = truth(pos)[:, None]
            exact = truth(mesh)
            m32 = jnp.asarray(mesh)
            methods = {
                "vwgi": np.asarray(vwgi.interpolate(m32, jnp.asarray(pos), jnp.asarray(ex[:n]), jnp.asarray(yv),
                                                    hs, cap).values)[:, 0],
                "vwgi_normalised": np.asarray(vwgi.interpolate(m32, jnp.asarray(pos), jnp.asarray(ex[:n]),
                                                               jnp.asarray(yv), hs, cap, normalise=True).values)[:, 0],
                "gaussian_h_d": np.asarray(vwgi.gaussian_interpolate(m32, jnp.asarray(pos), jnp.asarray(yv), d))[:, 0],
                "gaussian_h_2d": np.asarray(vwgi.gaussian_interpolate(m32, jnp.asarray(pos), jnp.asarray(yv),
                                                                      2 * d))[:, 0],
                "cell_average": np.asarray(vwgi.cell_average(m32, jnp.asarray(pos), jnp.asarray(yv), 0.8 * d))[:, 0],
            }
            row["field_error_rms"] = {}
            row["field_coverage"] = {}
            for name, f in methods.items():
                ok = bed & np.isfinite(f)
                row["field_error_rms"][name] = float(np.sqrt(np.mean((f[ok] - exact[ok]) ** 2)))
                row["field_coverage"][name] = float(ok.sum() / bed.sum())
            row["field_rms"] = float(np.sqrt(np.mean(exact[bed] ** 2)))
            out["vwgi"].append(row)
            print(json.dumps(row), flush=True)
    with open(args.json, "w") as fh:
        json.dump(out, fh, indent=1)


if __name__ == "__main__":
    main()
