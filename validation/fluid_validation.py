"""The fluid's validation cases at the paper's resolution; writes docs/fluid_validation.md.

    python validation/fluid_validation.py [--quick] [--out docs/fluid_validation.md]
    python validation/fluid_validation.py --from-json docs/fluid_validation.json   # page only, no runs

Cases (vigs_jax/fluid/cases.py): Hagen-Poiseuille flow through the cylinder mask
at the paper's R/dx = 60; Stokes flow through simple cubic arrays (Zick & Homsy
1982) at d/dx ~ 8 for 1-3 immersed-boundary passes (the accuracy/cost trade);
a settling sphere against ten Cate et al. (2002), cases E1-E4 at d/dx = 8, scored
against their measured maximum settling speeds u_max (until issue 16: u_inf).
float64 throughout.
"""
from __future__ import annotations

import argparse
import json
import time


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--quick", action="store_true", help="fewer cases (smoke test)")
    ap.add_argument("--out", default="docs/fluid_validation.md")
    ap.add_argument("--from-json", help="rewrite the page from a stored results file, re-scoring the settling "
                    "speeds against TEN_CATE's u_max (no simulation; the figure is kept)")
    args = ap.parse_args()
    if args.from_json:
        with open(args.from_json) as fh:
            res = json.load(fh)
        _rescore(res["ten_cate"])
        with open(args.out.replace(".md", ".json"), "w") as fh:
            json.dump(res, fh, indent=1)
        _write_md(res, args.out, rescored=True)
        return
    import vigs_jax  # noqa: F401
    from vigs_jax._platform import set_precision

    set_precision("float64")
    import numpy as np

    from vigs_jax.fluid import cases

    res = {"poiseuille": [], "zick_homsy": [], "ten_cate": []}
    for it in ([3] if args.quick else [1, 3]):
        t = time.perf_counter()
        r = cases.poiseuille(radius_cells=20 if args.quick else 60, iterations=it)
        r.update(iterations=it, wall_s=time.perf_counter() - t)
        res["poiseuille"].append(r)
        print("poiseuille", r, flush=True)
    d_over_dx = 8.0
    for phi in ([0.064] if args.quick else [0.027, 0.064, 0.125, 0.216]):
        cells = int(round(d_over_dx * (np.pi / 6 / phi) ** (1 / 3)))
        for it in ([3] if args.quick else [1, 2, 3]):
            t = time.perf_counter()
            r = cases.periodic_array(phi, cells, iterations=it)
            r.update(iterations=it, wall_s=time.perf_counter() - t)
            res["zick_homsy"].append(r)
            print("zick_homsy", r, flush=True)
    t_end = {"E1": 1.6, "E2": 1.3, "E3": 1.1, "E4": 1.0}
    curves = {}
    runs = [("E4", 8.0, 0.3, 3)] if args.quick else [(c, 8.0, 0.3, 3) for c in ("E1", "E2", "E3", "E4")] + [
        (c, 8.0, 0.3, 1) for c in ("E1", "E2", "E3", "E4")] + [("E4", 8.0, 0.15, 3), ("E4", 12.0, 0.3, 3)]
    for case, dcells, cfl, it in runs:
        t = time.perf_counter()
        r = cases.settling_sphere(case, dcells, t_end[case], cfl=cfl, iterations=it)
        tv = (r.pop("t"), r.pop("v"), r.pop("y"))
        if (dcells, cfl, it) == (8.0, 0.3, 3):
            curves[case] = tv
        r.update(wall_s=time.perf_counter() - t, grid=list(r["grid"]), cfl=cfl, iterations=it)
        res["ten_cate"].append(r)
        print("ten_cate", r, flush=True)
    with open(args.out.replace(".md", ".json"), "w") as fh:
        json.dump(res, fh, indent=1)
    _plot(curves, args.out.replace(".md", "_settling.png"))
    _write_md(res, args.out)


def _rescore(rows):
    """Settling rows of an older results file scored against today's TEN_CATE reference (u_max):
    the measured speed u_terminal [m/s] is kept, the reference and errors recomputed."""
    from vigs_jax.fluid.cases import TEN_CATE

    for r in rows:
        _, _, u_max, u_inf = TEN_CATE[r["case"]]
        u = r["u_terminal"]
        r.update(u_reference=u_max, error=u / u_max - 1.0, u_inf=u_inf, error_inf=u / u_inf - 1.0)


def _plot(curves, path):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from vigs_jax.fluid.cases import TEN_CATE

    fig, ax = plt.subplots(figsize=(6, 4))
    for case, (t, v, _) in curves.items():
        line, = ax.plot(t, -v, label=f"{case} (vigs_jax, d/dx = 8)")
        ax.axhline(TEN_CATE[case][2], color=line.get_color(), ls="--", lw=0.8)
    ax.set_xlabel("t [s]")
    ax.set_ylabel("settling velocity [m/s]")
    ax.set_title("Settling sphere, ten Cate et al. 2002 (dashed: measured u_max)")
    ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=120)


def _write_md(res, path, rescored=False):
    import os

    lines = ["# Fluid validation", "",
             "Produced by `python validation/fluid_validation.py` (float64; this page is overwritten).",
             "All cases run the production fluid step `vigs_jax.fluid.ib_step.ib_fluid_step`.", "",
             "## Hagen-Poiseuille flow through the cylinder mask", "",
             "Periodic along the axis, driven by a body force, started from the analytic profile and run for "
             "0.5 R^2/nu. Tolerance (issue 3): 2 %.", "",
             "| R/dx | IB passes | flow rate error | centreline error | RMS profile error / u_max | wall s |",
             "|---|---|---|---|---|---|"]
    for r in res["poiseuille"]:
        lines.append(f"| {r['radius_cells']} | {r['iterations']} | {100 * r['flow_rate_error']:+.2f} % | "
                     f"{100 * r['centre_error']:+.2f} % | {100 * r['profile_rms_error']:.2f} % | {r['wall_s']:.0f} |")
    lines += ["", "## Stokes flow through a simple cubic array (Zick & Homsy 1982)", "",
              "One fixed sphere in a periodic cube, body force G, Re << 1. K = F / (6 pi mu a U), U the superficial "
              "velocity. K(stress) uses the sphere's force as the code computes it for the DEM (stress integral over "
              "its cells, plus the mean-pressure-gradient part a periodic pressure lacks); K(balance) uses the exact "
              "momentum balance F = rho G L^3, i.e. measures the flow rate. The last column checks that the "
              "immersed-boundary forcing removes exactly the momentum the driving force adds. "
              "Tolerance (issue 3): 5 %.", "",
              "| phi | d/dx | IB passes | K reference | K(stress) | error | K(balance) | error | IB momentum / (rho G L^3) | wall s |",
              "|---|---|---|---|---|---|---|---|---|---|"]
    for r in res["zick_homsy"]:
        ref = r["K_reference"]
        lines.append(f"| {r['phi']} | {r['d_over_dx']:.2f} | {r['iterations']} | {ref} | {r['K_stress']:.3f} | "
                     f"{100 * (r['K_stress'] / ref - 1):+.1f} % | {r['K_balance']:.3f} | "
                     f"{100 * (r['K_balance'] / ref - 1):+.1f} % | {r['ib_momentum_rate'] / r['force_balance']:.4f} | "
                     f"{r['wall_s']:.0f} |")
    lines += ["", "## Settling sphere (ten Cate et al. 2002)", "",
              "d = 15 mm, rho_p = 1120 kg/m^3, box 100 x 100 x 160 mm, released at rest with its centre 120 mm above "
              "the bottom; the sphere is integrated with the held fluid force over 10 sub-steps per "
              "fluid step as in the coupled scene (three IB passes unless stated). vigs_jax = the largest settling "
              "speed, scored against ten Cate's measured maximum settling speed u_max in the same box (the walls "
              "keep it below the unbounded terminal speed u_inf). Tolerance (issue 3): 5 %. "
              "The last rows vary the time step (CFL at u_inf), the IB passes and the resolution for E4. "
              "Until issue 16 this table scored against u_inf (0.038, 0.060, 0.091, 0.128 m/s); that error is "
              "the last column but one.",
              "", "| case | Re (measured) | d/dx | CFL | IB passes | u_max measured [m/s] | vigs_jax [m/s] | error | "
              "error vs u_inf | grid | wall s |",
              "|---|---|---|---|---|---|---|---|---|---|---|"]
    for it in sorted({r["iterations"] for r in res["ten_cate"]}):
        base = [r for r in res["ten_cate"] if r["iterations"] == it and r["cfl"] == 0.3 and r["d_over_dx"] < 9]
        if base:   # the E1-E4 rows at d/dx ~ 8, CFL 0.3, in one sentence
            err = [100 * r["error"] for r in base]
            lines.insert(-2, f"With {it} IB pass(es) at d/dx ~ 8 the error against u_max spans {min(err):+.1f} ... "
                             f"{max(err):+.1f} % ({sum(abs(e) <= 5 for e in err)} of {len(err)} cases within 5 %).")
    if rescored:
        lines.insert(-2, "The errors were re-scored from the stored speeds (`--from-json`): speeds, Re and wall times are "
                         "those of the last full run, and the figure's dashed lines still mark u_inf until a full run "
                         "redraws it.")
    lines.insert(-2, "")
    for r in res["ten_cate"]:
        lines.append(f"| {r['case']} | {r['re']:.1f} | {r['d_over_dx']:.2f} | {r['cfl']} | {r['iterations']} | "
                     f"{r['u_reference']:g} | {r['u_terminal']:.4f} | {100 * r['error']:+.1f} % | "
                     f"{100 * r['error_inf']:+.1f} % | {'x'.join(map(str, r['grid']))} | {r['wall_s']:.0f} |")
    lines += ["", f"![settling velocity]({os.path.basename(path).replace('.md', '_settling.png')})", ""]
    with open(path, "w") as fh:
        fh.write("\n".join(lines))


if __name__ == "__main__":
    main()
