"""Mesh independence of the immersed scene, as the paper's Fig. 3.

Runs (or reuses) the immersed scene at several grids from the same settled
packing, then compares the PDFs of the particle kinetic energy E_K = m |v|^2 / 2
and of the total force magnitude ||F|| (contact + fluid stress + buoyancy +
gravity) over an analysis window, with log10 bins of width 0.1 as in the paper;
sum |Delta P| is the cumulative absolute difference of the bin probabilities
against the finest grid. Reports each run's wall time: the speed/accuracy trade.

    python validation/mesh_independence.py --config paper_vigs --grids 3 5 8 \
        --duration 0.3 --window 0.1 --packing RUN.h5 --outdir runs/mesh \
        [--reuse 5=runs/vigs_d5.h5] [--doc docs/mesh_independence.md]
"""
from __future__ import annotations

import argparse
import json
import os
import time


def pdfs(path, t0, t1, bins_ek, bins_f):
    import numpy as np

    from vigs_jax.outputs import open_run

    with open_run(path) as f:
        t = f.times
        sel = np.flatnonzero((t >= t0 - 1e-9) & (t <= t1 + 1e-9))
        v = f.snapshots("velocity", sel)
        mass = f.static["mass"]
        force = f.snapshots("contact_force", sel) + mass * np.array([0.0, -9.81, 0.0])
        if f.has("fluid_force"):   # immersed: fluid stress + buoyancy (dry runs have neither)
            force = force + f.snapshots("fluid_force", sel) + f.static["buoyancy"]
    ek = 0.5 * mass * np.sum(v * v, axis=-1).ravel()
    fm = np.linalg.norm(force, axis=-1).ravel()
    p_ek = np.histogram(np.log10(np.maximum(ek, 1e-30)), bins_ek)[0] / ek.size
    p_f = np.histogram(np.log10(np.maximum(fm, 1e-30)), bins_f)[0] / fm.size
    return p_ek, p_f, int(sel.sum())


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--config", default="paper_vigs")
    ap.add_argument("--grids", type=int, nargs="+", default=[3, 5, 8])
    ap.add_argument("--duration", type=float, default=0.3)
    ap.add_argument("--window", type=float, default=0.1, help="analysis starts at this time [s]")
    ap.add_argument("--packing", default=None)
    ap.add_argument("--outdir", default="mesh_runs")
    ap.add_argument("--reuse", nargs="*", default=[], help="CPD=RUN.h5: an existing run for that grid")
    ap.add_argument("--doc", default=None, help="write a markdown report here")
    args = ap.parse_args()

    import numpy as np

    import vigs_jax  # noqa: F401
    from vigs_jax import config, run

    os.makedirs(args.outdir, exist_ok=True)
    reuse = dict(r.split("=", 1) for r in args.reuse)
    runs = {}
    for cpd in args.grids:
        if str(cpd) in reuse:
            runs[cpd] = {"path": reuse[str(cpd)], "wall_s": None}
            continue
        over = {"fluid": {"cells_per_diameter": cpd, "field_rate": 0.0}, "time": {"duration": args.duration}}
        if args.packing:
            over["initial"] = {"packing": args.packing}
        cfg = config.load(args.config, over)
        path = os.path.join(args.outdir, f"d{cpd}.h5")
        t = time.perf_counter()
        res = run.simulate(cfg, path, progress=False)
        runs[cpd] = {"path": path, "wall_s": time.perf_counter() - t, "vibrating_wall_s": res.wall_seconds,
                     "grid": list(cfg.scene.fluid.shape)}
        print(cpd, runs[cpd], flush=True)
    bins_ek = np.arange(-9.0, 0.01, 0.1)  # log10 E_K [J]
    bins_f = np.arange(-5.0, 2.01, 0.1)   # log10 ||F|| [N]
    ref = max(args.grids)
    p_ref = pdfs(runs[ref]["path"], args.window, args.duration, bins_ek, bins_f)
    out = {"reference_cpd": ref, "window": [args.window, args.duration], "runs": {}}
    for cpd in args.grids:
        p = pdfs(runs[cpd]["path"], args.window, args.duration, bins_ek, bins_f)
        out["runs"][cpd] = dict(runs[cpd], dP_ek=float(np.abs(p[0] - p_ref[0]).sum()),
                                dP_force=float(np.abs(p[1] - p_ref[1]).sum()), snapshots=p[2],
                                pdf_ek=p[0].tolist(), pdf_force=p[1].tolist())
        print(cpd, {k: v for k, v in out["runs"][cpd].items() if not k.startswith("pdf")}, flush=True)
    out["bins_log10_ek"], out["bins_log10_force"] = bins_ek.tolist(), bins_f.tolist()
    with open(os.path.join(args.outdir, "mesh_independence.json"), "w") as fh:
        json.dump(out, fh, indent=1)
    png = _plot(out, os.path.join(args.outdir, "mesh_independence.png"))
    if args.doc:
        _doc(out, args, png)


def _plot(out, path):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import numpy as np

    fig, axs = plt.subplots(1, 2, figsize=(10, 4))
    for cpd, r in sorted(out["runs"].items(), key=lambda kv: int(kv[0])):
        for ax, key, bins in ((axs[0], "pdf_ek", out["bins_log10_ek"]), (axs[1], "pdf_force", out["bins_log10_force"])):
            b = np.asarray(bins)
            ax.plot(0.5 * (b[1:] + b[:-1]), np.asarray(r[key]) / 0.1, label=f"d/{cpd}")
    axs[0].set_xlabel("log10 E_K [J]")
    axs[1].set_xlabel("log10 ||F|| [N]")
    for ax in axs:
        ax.set_ylabel("PDF")
        ax.legend()
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    return path


def _doc(out, args, png):
    import shutil

    dst = os.path.join(os.path.dirname(args.doc), "mesh_independence.png")
    shutil.copy(png, dst)
    lines = ["# Mesh independence (paper Fig. 3)", "",
             f"`python validation/mesh_independence.py --config {args.config} --grids {' '.join(map(str, args.grids))} "
             f"--duration {args.duration} --window {args.window}` — reference: d/{out['reference_cpd']}; analysis "
             f"window {out['window'][0]}-{out['window'][1]} s; log10 bins of 0.1.", "",
             "| grid | cells | sum abs dP, E_K | sum abs dP, F | wall s (run incl. compile) |", "|---|---|---|---|---|"]
    for cpd, r in sorted(out["runs"].items(), key=lambda kv: int(kv[0])):
        wall = "reused" if r.get("wall_s") is None else f"{r['wall_s']:.0f}"
        grid = "x".join(map(str, r["grid"])) if r.get("grid") else "-"
        lines.append(f"| d/{cpd} | {grid} | {r['dP_ek']:.3f} | {r['dP_force']:.3f} | {wall} |")
    lines += ["", "![PDFs](mesh_independence.png)", ""]
    with open(args.doc, "w") as fh:
        fh.write("\n".join(lines))


if __name__ == "__main__":
    main()
