"""Where the immersed bed's time-step error comes from (issue 16, item 1) -> docs/coupling_factors.{json,md}.

One factor at a time on the immersed demo scene (configs/demo_vigs.yaml, 300
spheres in water, 0.3 s of vibration from one shared settled packing, analysed
over 0.1-0.3 s), each point against the small-step reference of its grid:

  * ``c15``: Table I's coupling, 15 DEM steps per fluid step (dt_f = 1.5e-4 s);
  * ``c5`` / ``c5_dt5e-6``: dt_f = 5e-5 s and 2.5e-5 s (the second with a DEM step
    of 5e-6 s), the small-step limit;
  * ``c15_sub3``: the fluid advanced in 3 sub-steps of 5e-5 s per 15-step coupling
    interval with the spheres held (``fluid.substeps``): the fluid's own time error
    (advection limit in the jets, IB correction and second projection per fluid
    step, explicit viscous term) removed, the coupling lag (force held over 15 DEM
    steps, spheres seen by the fluid every 15) kept;
  * ``c15_ib2``: two correction + projection passes (the projection's leak);
  * noise floors: ``c15`` and ``c5`` from a packing perturbed by 1e-8 m.

Each row: E_TK mean over the window, its ratio to the reference, the sum |dP| of
the E_K and ||F|| PDFs against the reference (validation/mesh_independence.pdfs),
the max fluid CFL and the fraction of fluid steps above the advective cap 0.5, and
the wall time of the vibrating part.

    python validation/coupling_factors.py [--outdir /work/runs/factors] [--grids 4 6]
"""
from __future__ import annotations

import argparse
import json
import os
import sys

sys.path.insert(0, os.path.dirname(__file__))

from speed_accuracy import _errors, _packing, _run  # noqa: E402

POINTS = {
    "c15": {},
    "c5": {"fluid": {"coupling_interval": 5}},
    "c5_dt5e-6": {"fluid": {"coupling_interval": 5}, "time": {"dt": 5e-6}},
    "c15_sub3": {"fluid": {"substeps": 3}},
    "c15_ib2": {"fluid": {"ib_iterations": 2}},
}
NOISE = ("c15", "c5")


def _cfl(path):
    import numpy as np

    from vigs_jax.outputs import open_run

    with open_run(path) as f:
        t, c = f.series("cfl")
    return float(np.max(c)), float(np.mean(c > 0.5))


def family(outdir, cpd, rows, only=None):
    from vigs_jax import config

    pack = _packing("demo_vigs", os.path.join(outdir, "demo_vigs_pack.npz"))
    pack_b = _packing("demo_vigs", os.path.join(outdir, "demo_vigs_pack_perturbed.npz"), perturb=1e-8)
    common = {"time": {"duration": 0.3}, "fluid": {"field_rate": 0.0, "cells_per_diameter": cpd}}
    recs = {}
    for name, over in POINTS.items():
        if only and name not in only and name not in ("c5",):
            continue
        try:
            recs[name] = _run(name, "demo_vigs", config.deep_update(common, over),
                              os.path.join(outdir, f"f_d{cpd}_{name}.h5"), pack)
        except RuntimeError as e:
            rows.append({"grid": f"d/{cpd}", "point": name, "stopped": str(e).strip().splitlines()[-1]})
            print(json.dumps(rows[-1]), flush=True)
    for name in NOISE:
        if only and name not in only:
            continue
        recs[name + "_noise"] = _run(name + "_noise", "demo_vigs", config.deep_update(common, POINTS[name]),
                                     os.path.join(outdir, f"f_d{cpd}_{name}_noise.h5"), pack_b)
    ref_name = "c5_dt5e-6" if "c5_dt5e-6" in recs else "c5"
    for name, r in recs.items():
        against = name[:-6] if name.endswith("_noise") else ref_name
        err = _errors(r["path"], recs[against]["path"], 0.1, 0.3)
        cmax, cfrac = _cfl(r["path"])
        row = {"grid": f"d/{cpd}", "point": name, "against": against, "wall_s": r["vibrating_wall_s"],
               "cfl_max": cmax, "cfl_above_cap": cfrac, **err}
        row["etk_ratio"] = err["etk_mean_J"] / _errors(recs[against]["path"], recs[against]["path"], 0.1, 0.3)["etk_mean_J"]
        rows.append(row)
        print(json.dumps(row), flush=True)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--outdir", default="/work/runs/factors")
    ap.add_argument("--grids", type=int, nargs="+", default=[4, 6])
    ap.add_argument("--only", nargs="*", default=None)
    ap.add_argument("--json", default="docs/coupling_factors.json")
    ap.add_argument("--point", nargs=4, help=argparse.SUPPRESS)
    args = ap.parse_args(argv)
    if args.point:
        from speed_accuracy import _point
        _point(*args.point)
        return 0
    os.makedirs(args.outdir, exist_ok=True)
    rows = []
    for cpd in args.grids:
        family(args.outdir, cpd, rows, args.only)
    with open(args.json, "w") as f:
        json.dump(rows, f, indent=1)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
