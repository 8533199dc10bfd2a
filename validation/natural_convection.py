"""Natural convection (issue 6): de Vahl Davis' cavity, Rayleigh-Benard onset, and the
Table II cylinder runs with their convection centres against the particle beds'.

    python validation/natural_convection.py [--quick]

Writes docs/natural_convection.json, docs/natural_convection.md (tables below the
``<!-- tables -->`` line) and docs/natural_convection_fig15.png; the cylinder runs
go to runs/natconv/ (HDF5, one per config and grid).
"""
from __future__ import annotations

import argparse
import json
import os
import sys
import time
from pathlib import Path

import vigs_jax  # noqa: F401  (XLA flags)
from vigs_jax._platform import set_precision

set_precision("float64")

import numpy as np  # noqa: E402

from vigs_jax import natconv  # noqa: E402
from vigs_jax.fluid import thermal_cases as tc  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
DOCS = ROOT / "docs"
D = 0.01  # the beds' sphere diameter [m]
# paper Sec. IV.3: centres (height above the heated / vibrating wall, radius) in d
PAPER = {"natconv_ra2.9e4": (9.5, 4.0), "natconv_ra4.8e3": (5.0, 4.0), "VDGS": (9.5, 5.0), "VIGS": (5.0, 3.8)}


def cavity_table(quick):
    grids = {1e3: (32, 64), 1e4: (48, 96), 1e5: (64, 128)}
    out = []
    for ra, ns in grids.items():
        for n in ns[:1] if quick else ns:
            t0 = time.time()
            r = tc.cavity(ra, n)
            r["wall_s"] = time.time() - t0
            print(f"cavity Ra {ra:g} n {n}: Nu {r['Nu_hot']:.4f} ({100 * r['Nu_error']:+.2f} %), u_max {r['u_max']:.3f}, "
                  f"v_max {r['v_max']:.3f}, residual {r['residual']:.1e}, {r['wall_s']:.0f} s", flush=True)
            out.append(r)
    return out


def onset_table(quick):
    out = []
    for ny in (16, 24) if quick else (16, 24, 32):
        t0 = time.time()
        r = tc.rb_onset(ny, ras=(1600.0, 1700.0, 1800.0))
        r["wall_s"] = time.time() - t0
        print(f"onset ny {ny}: Ra_c {r['Ra_c']:.1f} ({100 * r['error']:+.2f} %)", flush=True)
        out.append(r)
    a, b = out[-2], out[-1]   # Richardson, second order
    w = b["ny"] ** 2 / (b["ny"] ** 2 - a["ny"] ** 2)
    return {"grids": out, "richardson_Ra_c": w * b["Ra_c"] + (1 - w) * a["Ra_c"],
            "reference_k_pi": tc.rb_marginal_ra(np.pi), "reference_k_c": tc.rb_marginal_ra(3.117)}


def _reuse(path, cfg):
    """A finished run of the same config (steady), read back, or None."""
    try:
        res = natconv.read(path)
    except (OSError, ValueError, KeyError):
        return None
    if res.get("status") != "steady" or res["cfg"] != cfg:
        return None
    res["grid_shape"] = list(res["grid"].shape)
    return res


def cylinder_runs(quick, runs_dir, reuse=False):
    runs_dir.mkdir(parents=True, exist_ok=True)
    out = {}
    for name in ("natconv_ra2.9e4", "natconv_ra4.8e3"):
        for dx in (0.01, 0.005) if quick else (0.01, 0.005, 0.0025):
            cfg = natconv.load(name, {"grid": {"dx": dx}})
            path = runs_dir / f"{name}_dx{dx * 1000:g}mm.h5"
            res = _reuse(path, cfg) if reuse else None
            if res is None:
                res = natconv.run(cfg, path, progress=False)
            c = natconv.convection(res)
            row = {k: res[k] for k in ("status", "time_s", "steps", "wall_s", "Ra", "Pr", "residual_T", "residual_u",
                                       "u_max", "heat_bottom", "heat_top", "grid_shape", "dx", "thermal_time_s")}
            row["centres"] = {s: None if v is None else {"H_y_d": v["H_y"] / D, "R_xz_d": v["R_xz"] / D, "A": v["A"]}
                              for s, v in c.items()}
            row["file"] = str(path)
            lc = row["centres"]["left"]
            print(f"{name} dx {dx * 1000:g} mm {tuple(res['grid_shape'])}: {res['status']} at t = {res['time_s']:.3g} s "
                  f"({res['steps']} steps, {res['wall_s']:.0f} s), r_T {res['residual_T']:.1e}, r_u {res['residual_u']:.1e}; "
                  f"centre H {lc['H_y_d']:.2f} d, R {lc['R_xz_d']:.2f} d, A {lc['A']:.3e} 1/s", flush=True)
            out.setdefault(name, []).append(row)
    return out


def figure(runs, path):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 2, figsize=(9, 6), constrained_layout=True)
    for ax, name in zip(axes, ("natconv_ra2.9e4", "natconv_ra4.8e3")):
        finest = runs[name][-1]
        res = natconv.read(finest["file"])
        xs, ys, ux, uy = natconv.plane_fields(res)
        k = res["grid"].shape[2] // 2
        T = np.where(np.isfinite(ux), res["temperature"][:, :, k], np.nan)
        im = ax.pcolormesh(xs / D, ys / D, T.T, cmap="coolwarm", shading="nearest")
        step = max(1, len(xs) // 16)
        sp = np.hypot(ux, uy)
        sl = (slice(None, None, step), slice(None, None, step))
        with np.errstate(invalid="ignore"):
            ax.quiver(xs[sl[0]] / D, ys[sl[1]] / D, (ux / sp)[sl].T, (uy / sp)[sl].T, sp[sl].T, cmap="viridis",
                      scale=30, width=0.004)
        for side, c in natconv.convection(res).items():
            ax.plot(c["X"] / D, c["Y"] / D, "o", ms=9, mfc="none", mec="k", mew=2,
                    label="centre (this code)" if side == "left" else None)
        h, r = PAPER[name]
        ax.plot([-r, r], [h, h], "kx", ms=10, mew=2, label="centre (paper)")
        ax.set_aspect("equal")
        ax.set_xlabel("X / d")
        ax.set_ylabel("Y / d (above the heated lid)")
        ra = finest["Ra"]
        ax.set_title(f"Ra = {ra:.2g}, Z = 0 (dx = {finest['dx'] * 1000:g} mm)")
        ax.legend(loc="upper right", fontsize=8)
        fig.colorbar(im, ax=ax, label="T [K]", shrink=0.6)
    fig.suptitle("Natural convection in the beds' cylinder (cf. paper Fig. 15): velocity direction (colour: speed), T")
    fig.savefig(path, dpi=110)
    plt.close(fig)


def particle_centres():
    s = json.loads((DOCS / "analysis_paper_summary.json").read_text())
    return {"VDGS": s["paper_vdgs_4s.h5"]["convection"], "VIGS": s["vigs_d5.h5"]["convection"]}


def tables(res) -> str:
    L = ["### de Vahl Davis (1983) square cavity, Pr = 0.71", "",
         "| Ra | cells | Nu (hot) | Nu (cold) | benchmark Nu | error | u_max | v_max | benchmark u_max / v_max | max dT/dt | wall |",
         "|---|---|---|---|---|---|---|---|---|---|---|"]
    for r in res["cavity"]:
        ref = r["reference"]
        L.append(f"| {r['Ra']:.0e} | {r['n']}² | {r['Nu_hot']:.4f} | {r['Nu_cold']:.4f} | {ref['Nu']} | "
                 f"{100 * r['Nu_error']:+.2f} % | {r['u_max']:.3f} | {r['v_max']:.3f} | {ref['u_max']} / {ref['v_max']} | "
                 f"{r['residual']:.1e} | {r['wall_s']:.0f} s |")
    o = res["onset"]
    L += ["", "### Rayleigh-Bénard onset between rigid plates (infinite Pr, k = π)", "",
          f"Reference: the linear-stability eigenproblem of `thermal_cases.rb_marginal_ra` gives "
          f"{o['reference_k_c']:.2f} at k = 3.117 (Ra_c = 1707.76) and {o['reference_k_pi']:.2f} at k = π.", "",
          "| cells in the layer | σ at Ra = 1600 / 1700 / 1800 [κ/H²] | neutral Ra | error vs 1707.76 |", "|---|---|---|---|"]
    for g in o["grids"]:
        L.append(f"| {g['ny']} | {' / '.join(f'{s:+.3f}' for s in g['sigma'])} | {g['Ra_c']:.1f} | {100 * g['error']:+.2f} % |")
    L.append(f"| Richardson ({o['grids'][-2]['ny']}, {o['grids'][-1]['ny']}) | | {o['richardson_Ra_c']:.1f} | "
             f"{100 * (o['richardson_Ra_c'] / tc.RA_C - 1):+.2f} % |")
    L += ["", "### Table II runs in the cylinder (Stokes flow, steady state)", "",
          "| config | Ra | Pr | dx | cells | steady at t | steps | r_T | r_u | u_max | Q_bottom / Q_top [K m] | centre H_y, R_xz | A (left) | wall |",
          "|---|---|---|---|---|---|---|---|---|---|---|---|---|---|"]
    for name, rows in res["cylinder"].items():
        for r in rows:
            c = r["centres"]["left"]
            L.append(f"| {name} | {r['Ra']:.3g} | {r['Pr']:.2g} | {r['dx'] * 1000:g} mm | {'×'.join(map(str, r['grid_shape']))} | "
                     f"{r['time_s']:.3g} s ({r['time_s'] / r['thermal_time_s']:.2f} H²/κ) | {r['steps']} | {r['residual_T']:.1e} | "
                     f"{r['residual_u']:.1e} | {r['u_max']:.2e} m/s | {r['heat_bottom']:.3f} / {r['heat_top']:.3f} | "
                     f"{c['H_y_d']:.2f} d, {c['R_xz_d']:.2f} d | {c['A']:.2e} 1/s | {r['wall_s']:.0f} s |")
    pc = res["particle_centres"]
    fin = {n: rows[-1]["centres"]["left"] for n, rows in res["cylinder"].items()}
    L += ["", "### Convection centres: natural convection against the particle beds", "",
          "Heights above the heated lid (natural convection) or above the vibrating layer's mean height, 2 d "
          "(particles); radius from the axis; in d. Left roll (X < 0); the rolls are mirror images in the natural "
          "convection runs.", "",
          "| system | this code: H_y*, R_xz | paper: H_y*, R_xz |", "|---|---|---|"]
    for sys_name, nc_name in (("VDGS", "natconv_ra2.9e4"), ("VIGS", "natconv_ra4.8e3")):
        p = pc[sys_name]["left"]
        L.append(f"| {sys_name} particles (left / right) | {p['H_y_d']:.1f} d, {p['R_xz_d']:.1f} d / "
                 f"{pc[sys_name]['right']['H_y_d']:.1f} d, {pc[sys_name]['right']['R_xz_d']:.1f} d | "
                 f"{PAPER[sys_name][0]} d, {PAPER[sys_name][1]} d |")
        f = fin[nc_name]
        L.append(f"| natural convection, {nc_name} | {f['H_y_d']:.2f} d, {f['R_xz_d']:.2f} d | "
                 f"{PAPER[nc_name][0]} d, {PAPER[nc_name][1]} d |")
    return "\n".join(L) + "\n"


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--quick", action="store_true", help="coarse grids only")
    ap.add_argument("--runs", default=str(ROOT.parent / "runs" / "natconv"))
    ap.add_argument("--reuse", action="store_true", help="reuse finished steady cylinder runs of the same config")
    args = ap.parse_args()
    t0 = time.time()
    res = {"machine": f"{os.cpu_count()} CPU cores, jax {__import__('jax').__version__}",
           "command": "python validation/natural_convection.py" + (" --quick" if args.quick else "")}
    res["cavity"] = cavity_table(args.quick)
    res["onset"] = onset_table(args.quick)
    res["cylinder"] = cylinder_runs(args.quick, Path(args.runs), args.reuse)
    res["particle_centres"] = particle_centres()
    res["wall_s"] = time.time() - t0
    DOCS.mkdir(exist_ok=True)
    tmp = DOCS / "natural_convection.json.tmp"
    tmp.write_text(json.dumps(res, indent=1, default=float))
    os.replace(tmp, DOCS / "natural_convection.json")
    figure(res["cylinder"], DOCS / "natural_convection_fig15.png")
    md = DOCS / "natural_convection.md"
    head = md.read_text().split("<!-- tables -->")[0] if md.exists() else "# Natural convection\n\n"
    md.write_text(head + "<!-- tables -->\n\n" + f"Measured by `{res['command']}` ({res['machine']}, "
                  f"{res['wall_s'] / 60:.0f} min).\n\n" + tables(res))
    print(f"wrote {md}, {DOCS / 'natural_convection.json'}, {DOCS / 'natural_convection_fig15.png'}", file=sys.stderr)


if __name__ == "__main__":
    main()
