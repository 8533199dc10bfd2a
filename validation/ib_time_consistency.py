"""Is the immersed-boundary drag consistent in time? (issue 16, items 1-2) -> JSON rows.

Stokes flow through a simple cubic array (Zick & Homsy 1982), one fixed sphere in
a periodic cube, d/dx ~ 8 (or 16), at viscous numbers nu dt_f / dx^2 from 1e-4 to
0.15: the paper scene runs at ~1e-4 (water, dt_f = 1.5e-4 s, dx = d/8), every
earlier fluid validation at 0.125-0.16. Each point runs to steady state (the
array's momentum relaxation time is tau = L^2 / (6 pi nu (a/L) K); 10-12 tau).

    python validation/ib_time_consistency.py --phi 0.064 0.216 0.343 --visc 1e-4 1e-3 0.01 0.0375 0.15 \
        [--passes 1 3] [--forcing cfdem consistent] [--d-cells 8] [--json out.json]
"""
from __future__ import annotations

import argparse
import json
import math
import time

from vigs_jax.fluid.cases import ZICK_HOMSY_SC
from vigs_jax.fluid.ib import SIGMA_REF

# d / L of the sphere at each solid fraction, and the relaxation time in L^2 / nu
def _geometry(phi):
    a = (3.0 * phi / (4.0 * math.pi)) ** (1.0 / 3.0)
    tau = 1.0 / (6.0 * math.pi * a * ZICK_HOMSY_SC[phi])
    return 2.0 * a, tau


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--phi", type=float, nargs="+", default=[0.064, 0.216, 0.343])
    ap.add_argument("--visc", type=float, nargs="+", default=[1e-4, 1e-3, 0.01, 0.0375, 0.15])
    ap.add_argument("--passes", type=int, nargs="+", default=[1])
    ap.add_argument("--forcing", nargs="+", default=["cfdem"])
    ap.add_argument("--sigma-ref", type=float, nargs="+", default=[SIGMA_REF])
    ap.add_argument("--d-cells", type=float, default=8.0)
    ap.add_argument("--tau", type=float, default=12.0, help="run length in relaxation times")
    ap.add_argument("--steady", action="store_true",
                    help="the step map's fixed point by Newton-GMRES instead of --tau of time marching")
    ap.add_argument("--json", default=None)
    ap.add_argument("--doc", nargs="+", default=None, metavar="JSON",
                    help="write docs/ib_time_consistency.md from these result files and stop")
    args = ap.parse_args(argv)
    if args.doc:
        rows = [r for p in args.doc for r in json.load(open(p))]
        write_doc(rows, "docs/ib_time_consistency.md")
        return 0
    import jax

    jax.config.update("jax_enable_x64", True)
    from vigs_jax.fluid.cases import periodic_array

    rows = []
    for phi in args.phi:
        d_over_l, tau = _geometry(phi)
        cells = max(4, round(args.d_cells / d_over_l))
        runs = [(f, s) for f in args.forcing for s in (args.sigma_ref if f == "consistent" else [None])]
        for forcing, sref in runs:
            for passes in args.passes:
                for vn in args.visc:
                    t = time.perf_counter()
                    r = periodic_array(phi=phi, cells=cells, visc_number=vn, time_visc=args.tau * tau,
                                       iterations=passes, forcing=forcing, sigma_ref=sref or SIGMA_REF,
                                       steady=args.steady)
                    r.update(steady=args.steady, forcing=forcing, sigma_ref=sref, passes=passes, visc_number=vn, wall_s=time.perf_counter() - t,
                             err_stress=r["K_stress"] / r["K_reference"] - 1.0,
                             err_balance=r["K_balance"] / r["K_reference"] - 1.0)
                    rows.append(r)
                    print(json.dumps(r), flush=True)
    if args.json:
        with open(args.json, "w") as f:
            json.dump(rows, f, indent=1)
    return 0


def write_doc(rows, path) -> None:
    """The K(nu dt_f / dx^2) table, one row per (phi, d/dx, blend, passes); "steady": the step
    map's fixed point (--steady), the others 12 relaxation times of marching."""
    keyf = lambda r: (r["phi"], round(r["d_over_dx"]), r["forcing"] + (", steady" if r.get("steady") else ""),  # noqa: E731
                      r.get("sigma_ref") or 0, r["passes"])
    visc = sorted({r["visc_number"] for r in rows})
    groups = {}
    for r in rows:
        groups.setdefault(keyf(r), {})[r["visc_number"]] = r
    head = "| phi | d/dx | blend | sigma_ref | passes | " + " | ".join(f"{v:g}" for v in visc) + " |"
    lines = ["| K(stress) error at nu dt_f / dx^2 = ... |", "", head, "|" + "---|" * (5 + len(visc))]
    for k in sorted(groups):
        g = groups[k]
        cells = [(f"{100 * g[v]['err_stress']:+.1f} % ({100 * g[v]['err_balance']:+.1f})" if v in g else "")
                 for v in visc]
        lines.append(f"| {k[0]} | {next(iter(g.values()))['d_over_dx']:.2f} | {k[2]} | {k[3] or ''} | {k[4]} | "
                     + " | ".join(cells) + " |")
    with open(path + ".table", "w") as f:
        f.write("\n".join(lines[2:]) + "\n")


if __name__ == "__main__":
    raise SystemExit(main())
