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
  * ``c15_adv3``: the advective update sub-cycled 3 times per fluid step (the
    advection limit alone: the TVD cap at CFL 0.5 is active in the jets);
  * ``cons_*``: the time-consistent IB blend (``fluid.ib_forcing: consistent``)
    at 15 and 5 DEM steps per fluid step, with and without advection sub-cycles,
    against its own small-step limit ``cons_c5_dt5e-6``;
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
    "c15_adv3": {"fluid": {"advection_substeps": 3}},
    # the time-consistent blend (fluid/ib.py correct_velocity_consistent)
    "cons_c15": {"fluid": {"ib_forcing": "consistent"}},
    "cons_c15_adv3": {"fluid": {"ib_forcing": "consistent", "advection_substeps": 3}},
    "consb_c15": {"fluid": {"ib_forcing": "consistent_body"}},
    "consb_c5": {"fluid": {"ib_forcing": "consistent_body", "coupling_interval": 5}},
    "full2_c15": {"fluid": {"ib_forcing": "cfdem_full", "ib_iterations": 2}},
    "full3_c15": {"fluid": {"ib_forcing": "cfdem_full", "ib_iterations": 3}},
    "cons3_c15": {"fluid": {"ib_forcing": "consistent", "ib_iterations": 3}},
    "cons3_c5": {"fluid": {"ib_forcing": "consistent", "ib_iterations": 3, "coupling_interval": 5}},
    "cons2_c15": {"fluid": {"ib_forcing": "consistent", "ib_iterations": 2}},
    "cons_sub3_c15": {"fluid": {"ib_forcing": "consistent", "substeps": 3}},
    "cons_c5": {"fluid": {"ib_forcing": "consistent", "coupling_interval": 5}},
    # the force of the fluid step just taken (its fields answer the spheres' current motion)
    "end_c15": {"fluid": {"force_timing": "end"}},
    "end_c5": {"fluid": {"force_timing": "end", "coupling_interval": 5}},
    "end_c5_dt5e-6": {"fluid": {"force_timing": "end", "coupling_interval": 5}, "time": {"dt": 5e-6}},
    "end_c15_sub3": {"fluid": {"force_timing": "end", "substeps": 3}},
    "cons_c5_dt5e-6": {"fluid": {"ib_forcing": "consistent", "coupling_interval": 5}, "time": {"dt": 5e-6}},
}
# the implicit correction (fluid/ib_implicit.py) with the advection sub-cycled 4x (its layer jets reach
# CFL ~3 at Table I's step, layer_pumping.py); the guard bounds one sub-step's CFL (coupled.py):
# 1.25 x 4 = the step CFL 5 these points ran with
_IMP = {"ib_forcing": "implicit", "advection_substeps": 4, "max_cfl": 1.25}
POINTS.update({"imp_c15": {"fluid": dict(_IMP)}, "imp_c5": {"fluid": {**_IMP, "coupling_interval": 5}},
               "imp_c5_dt5e-6": {"fluid": {**_IMP, "coupling_interval": 5}, "time": {"dt": 5e-6}},
               "imp3_c15": {"fluid": {**_IMP, "ib_solver_iterations": 3}},
               "imp3_c5": {"fluid": {**_IMP, "ib_solver_iterations": 3, "coupling_interval": 5}}})
# d/6 and finer: the layer jets reach step CFL ~5-6, so the advection is sub-cycled 8x and the
# guard bounds one sub-step's CFL at 1 (coupled.py); 3 PCG iterations (imp3 = imp at d/4)
_IMP8 = {"ib_forcing": "implicit", "advection_substeps": 8, "max_cfl": 1.0, "ib_solver_iterations": 3}
POINTS.update({"imp8_c15": {"fluid": dict(_IMP8)}, "imp8_c5": {"fluid": {**_IMP8, "coupling_interval": 5}},
               "imp8_c5_dt5e-6": {"fluid": {**_IMP8, "coupling_interval": 5}, "time": {"dt": 5e-6}}})
# the same with the sub-step count adaptive (fluid.advection_cfl: ceil(CFL / 0.5), at most 16)
_IMPA = {**_IMP8, "advection_substeps": 16, "advection_cfl": 0.5}
POINTS.update({"impa_c15": {"fluid": dict(_IMPA)}, "impa_c5": {"fluid": {**_IMPA, "coupling_interval": 5}}})
# the layer as a moving porous slab (fluid.layer: porous, fluid/porous.py): its liquid passes at the
# slab's superficial speed, so the advection's sub-steps are adaptive (ceil(CFL / 0.5), up to 8)
_POR = {**_IMP8, "layer": "porous", "advection_cfl": 0.5}
POINTS.update({"por_c15": {"fluid": dict(_POR)}, "por_c5": {"fluid": {**_POR, "coupling_interval": 5}},
               "por_c5_dt5e-6": {"fluid": {**_POR, "coupling_interval": 5}, "time": {"dt": 5e-6}},
               # the slab's resistance 4x (the resolved touching layer's Darcy term is >= 4x Ergun's,
               # validation/layer_permeability.py): does the bed feel the constants?
               "por4x_c15": {"fluid": {**_POR, "layer_ergun": [600.0, 7.0]}},
               # one factor each: the fluid's own time error (3 fluid sub-steps per interval, the
               # spheres held) against the coupling's lag (the force held over 15 DEM steps)
               "porsub3_c15": {"fluid": {**_POR, "substeps": 3}},
               # the advection alone: sub-cycled to CFL 0.15 per update (~3x at d/4's 0.4)
               "poradv_c15": {"fluid": {**_POR, "advection_cfl": 0.15, "advection_substeps": 16}}})
# the bundled paper_vigs_porous.yaml's setting (CFL 0.15 per advective update) as a family of its own,
# with its small-step limit
_PORADV = {**_POR, "advection_cfl": 0.15, "advection_substeps": 16}
POINTS.update({"poradv_c5": {"fluid": {**_PORADV, "coupling_interval": 5}},
               "poradv_c5_dt5e-6": {"fluid": {**_PORADV, "coupling_interval": 5}, "time": {"dt": 5e-6}},
               # the implicit solve converged further: 10 PCG iterations (3 leave a 5 % rms velocity
               # error at the layer's fastest up-stroke on the paper bed, docs/coupling_factors.md)
               "poradv10_c15": {"fluid": {**_PORADV, "ib_solver_iterations": 10}},
               # the same 3 iterations started from the last step's correction (fluid.ib_solver_warm_start)
               "porwarm_c15": {"fluid": {**_PORADV, "ib_solver_warm_start": True}},
               "porwarm_c5": {"fluid": {**_PORADV, "ib_solver_warm_start": True, "coupling_interval": 5}},
               "porwarm_c5_dt5e-6": {"fluid": {**_PORADV, "ib_solver_warm_start": True, "coupling_interval": 5},
                                     "time": {"dt": 5e-6}},
               # one warm iteration: on the paper bed as accurate as 3 cold ones (validation/implicit_solve.py)
               "porwarm1_c15": {"fluid": {**_PORADV, "ib_solver_warm_start": True, "ib_solver_iterations": 1}}})
CONSISTENT_REF = "cons_c5_dt5e-6"
NOISE = ("c15", "c5", "cons_c15", "cons_c5")


def _cfl(path):
    import numpy as np

    from vigs_jax.outputs import open_run

    with open_run(path) as f:
        t, c = f.series("cfl")
    return float(np.max(c)), float(np.mean(c > 0.5))


def collect(path, ref, name, grid, scene="demo_vigs", t1=0.3):
    """The row of a finished (or, with ``t1``, partly finished) run file against ``ref``."""
    from vigs_jax.outputs import open_run

    err = _errors(path, ref, 0.1, t1)
    cmax, cfrac = _cfl(path)
    with open_run(path) as f:
        t_end = float(f.times[-1])
    return {"grid": grid, "point": name, "against": os.path.basename(ref), "wall_s": float("nan"),
            "cfl_max": cmax, "cfl_above_cap": cfrac, **err, "etk_ratio": err["etk_mean_J"] / err["etk_ref_J"],
            "scene": scene, "window_end": t1, "t_end": t_end}


def family(outdir, cpd, rows, only=None, scene="demo_vigs", noise=None):
    from vigs_jax import config

    pack = _packing(scene, os.path.join(outdir, f"{scene}_pack.npz"))
    pack_b = _packing(scene, os.path.join(outdir, f"{scene}_pack_perturbed.npz"), perturb=1e-8)
    common = {"time": {"duration": 0.3}, "fluid": {"field_rate": 0.0, "cells_per_diameter": cpd}}
    tag = f"d{cpd}" if scene == "demo_vigs" else f"{scene}_d{cpd}"
    recs = {}
    for name, over in POINTS.items():
        if only and name not in only:
            continue
        try:
            recs[name] = _run(name, scene, config.deep_update(common, over),
                              os.path.join(outdir, f"f_{tag}_{name}.h5"), pack)
        except RuntimeError as e:
            rows.append({"grid": f"d/{cpd}", "point": name, "stopped": str(e).strip().splitlines()[-1]})
            print(json.dumps(rows[-1]), flush=True)
    for name in NOISE if noise is None else noise:
        recs[name + "_noise"] = _run(name + "_noise", scene, config.deep_update(common, POINTS[name]),
                                     os.path.join(outdir, f"f_{tag}_{name}_noise.h5"), pack_b)
    if not recs:
        return
    ref_name = "c5_dt5e-6" if "c5_dt5e-6" in recs else ("c5" if "c5" in recs else next(iter(recs)))
    for name, r in recs.items():
        fam_ref = name.split("_c")[0] + "_c5_dt5e-6"
        against = name[:-6] if name.endswith("_noise") else fam_ref if fam_ref in recs else (
            CONSISTENT_REF if name.startswith("cons") and CONSISTENT_REF in recs else
            "imp_c5_dt5e-6" if name.startswith("imp") and "imp_c5_dt5e-6" in recs else ref_name)
        err = _errors(r["path"], recs[against]["path"], 0.1, 0.3)
        cmax, cfrac = _cfl(r["path"])
        row = {"grid": f"d/{cpd}", "point": name, "against": against, "wall_s": r["vibrating_wall_s"],
               "cfl_max": cmax, "cfl_above_cap": cfrac, **err}
        row["etk_ratio"] = err["etk_mean_J"] / err["etk_ref_J"]
        row["scene"] = scene
        rows.append(row)
        print(json.dumps(row), flush=True)


WHAT = {
    "c15": "Table I: 15 DEM steps per fluid step, cfdemSolverIB blend, 1 pass",
    "c5": "dt_f = 5e-5 s", "c5_dt5e-6": "dt_f = 2.5e-5 s (DEM dt 5e-6 s)",
    "imp_c15": "implicit IB correction solved with the pressure (10 PCG iterations), advection sub-cycled 4x",
    "imp_c5": "imp_c15 at dt_f = 5e-5 s", "imp3_c15": "imp_c15 with 3 PCG iterations",
    "imp3_c5": "imp3_c15 at dt_f = 5e-5 s",
    "imp8_c15": "imp3_c15 with the advection sub-cycled 8x, guard at CFL 1 per sub-step",
    "imp8_c5": "imp8_c15 at dt_f = 5e-5 s", "imp8_c5_dt5e-6": "imp8_c15 at dt_f = 2.5e-5 s (DEM dt 5e-6 s)",
    "imp_c5_dt5e-6": "imp_c15 at dt_f = 2.5e-5 s (DEM dt 5e-6 s)",
    "impa_c15": "imp8_c15 with the sub-step count adaptive, ceil(CFL / 0.5) up to 16",
    "impa_c5": "impa_c15 at dt_f = 5e-5 s",
    "por_c15": "the layer as a porous slab (Ergun), implicit, 3 PCG, adaptive sub-steps up to 8",
    "porsub3_c15": "por_c15 with the fluid in 3 sub-steps per interval (fluid time error removed, lag kept)",
    "poradv_c15": "por_c15 with the advection sub-cycled to CFL 0.15 per update (the advection's time error)",
    "por_c5": "por_c15 at dt_f = 5e-5 s", "poradv_c5": "poradv_c15 at dt_f = 5e-5 s",
    "poradv_c5_dt5e-6": "poradv_c15 at dt_f = 2.5e-5 s (DEM dt 5e-6 s)",
    "poradv10_c15": "poradv_c15 with 10 PCG iterations (the implicit solve's own error)",
    "porwarm_c15": "poradv_c15 with its 3 PCG iterations started from the last step's correction",
    "porwarm_c5": "porwarm_c15 at dt_f = 5e-5 s",
    "porwarm_c5_dt5e-6": "porwarm_c15 at dt_f = 2.5e-5 s (DEM dt 5e-6 s)",
    "porwarm1_c15": "porwarm_c15 with 1 PCG iteration", "por4x_c15": "por_c15 with Ergun's constants 4x (600, 7.0)", "por_c5_dt5e-6": "por_c15 at dt_f = 2.5e-5 s (DEM dt 5e-6 s)",
    "c15_sub3": "fluid in 3 sub-steps per interval (fluid time error removed, coupling lag kept)",
    "c15_ib2": "2 correction + projection passes (blend applied twice)",
    "c15_adv3": "advection sub-cycled 3x (advective cap 0.5 -> 1.5)",
    "end_c15": "force from the fields the fluid step leaves (one step less lag)",
    "end_c5": "end_c15 at dt_f = 5e-5 s",
    "end_c5_dt5e-6": "end_c15 at dt_f = 2.5e-5 s",
    "end_c15_sub3": "end_c15 with the fluid in 3 sub-steps per interval",
    "full2_c15": "2nd pass re-imposes full cells only (projection leak, blend once)",
    "full3_c15": "as full2, 3 passes",
    "consb_c15": "time-consistent blend, rate from the body's speed",
    "consb_c5": "as consb_c15, dt_f = 5e-5 s",
    "cons_c15": "time-consistent blend (slip rate), 1 pass",
    "cons_c15_adv3": "cons_c15 + advection sub-cycled 3x",
    "cons_c5": "cons_c15 at dt_f = 5e-5 s", "cons_c5_dt5e-6": "cons_c15 at dt_f = 2.5e-5 s",
    "cons2_c15": "consistent blend, 2 passes (rate shared)",
    "cons_sub3_c15": "consistent blend, fluid in 3 sub-steps per 15-step interval",
    "cons3_c15": "consistent blend, 3 passes (rate shared)", "cons3_c5": "cons3_c15 at dt_f = 5e-5 s",
}


def write_doc(rows, path) -> None:
    """The factor table (markdown) from the rows of :func:`family`."""
    out = ["| scene | grid | point | what changes | E_TK mean [J] | / reference | against | "
           "sum dP E_K | sum dP F | CFL max | steps above cap | wall s |", "|" + "---|" * 12]
    seen = {}
    for r in rows:  # one row per (scene, grid, point): the last given
        seen[(r.get("scene", "demo_vigs"), r["grid"], r["point"])] = r
    for r in seen.values():
        if "stopped" in r:
            out.append(f"| {r.get('scene', 'demo_vigs')} | {r['grid']} | {r['point']} | "
                       f"{WHAT.get(r['point'], '')} | stopped: {r['stopped']} |" + " |" * 7)
            continue
        name = r["point"].replace("_noise", "")
        what = WHAT.get(name, "") + (" — from the perturbed packing (noise floor)" if r["point"].endswith("_noise") else "")
        out.append(f"| {r.get('scene', 'demo_vigs')} | {r['grid']} | {r['point']} | {what} | {r['etk_mean_J']:.4f} | "
                   f"{r['etk_ratio']:.2f} | {r['against']} | {r['dP_ek']:.2f} | {r['dP_force']:.2f} | "
                   f"{r['cfl_max']:.2f} | {100 * r['cfl_above_cap']:.0f} % | "
                   + (f"{r['wall_s']:.0f}" if r["wall_s"] == r["wall_s"] else "—")
                   + (f" (to t = {r['t_end']:g} s)" if r.get("t_end", 0.3) < 0.3 else "") + " |")
    with open(path, "w") as f:
        f.write("\n".join(out) + "\n")


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--outdir", default="/work/runs/factors")
    ap.add_argument("--grids", type=int, nargs="+", default=[4, 6])
    ap.add_argument("--only", nargs="*", default=None)
    ap.add_argument("--noise", nargs="*", default=None, help="points rerun from the perturbed packing")
    ap.add_argument("--scene", default="demo_vigs", help="a bundled immersed config (paper_vigs: d/8)")
    ap.add_argument("--json", default="docs/coupling_factors.json")
    ap.add_argument("--point", nargs=4, help=argparse.SUPPRESS)
    ap.add_argument("--doc", nargs="+", default=None, metavar="JSON", help="write the table from result files")
    args = ap.parse_args(argv)
    if args.doc:
        write_doc([r for p in args.doc for r in json.load(open(p))], "docs/coupling_factors.md.table")
        return 0
    if args.point:
        from speed_accuracy import _point
        _point(*args.point)
        return 0
    os.makedirs(args.outdir, exist_ok=True)
    rows = []
    for cpd in args.grids:
        family(args.outdir, cpd, rows, args.only, args.scene, args.noise)
    with open(args.json, "w") as f:
        json.dump(rows, f, indent=1)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
