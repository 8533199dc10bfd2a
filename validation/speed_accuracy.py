"""The measured speed/accuracy map (issue 5, item 3) -> docs/speed_accuracy.{json,md}.

Each point is one run of a reduced scene from one shared packing; it reports the
wall time of the vibrating part, and the error against the finest reference of
its family:
  * sum |dP| of the log10-binned PDFs of E_K and of ||F|| (contact + fluid +
    buoyancy + gravity) over the analysis window, as the paper's Fig. 3;
  * the relative error of the window's mean E_TK.
A *noise floor* is measured too: the reference settings from a packing perturbed by
1e-6 d, so that the trajectories decorrelate (the bed is chaotic). An error below
the floor is not distinguishable from the reference.

Families:
  dry (configs/demo.yaml, 300 spheres, 1 s, window 0.5-1 s): DEM dt from t_c/10 to
    t_c/50 (reference t_c/50), and float64 against float32 at the default dt.
  immersed (configs/demo_vigs.yaml, d/4 unless varied, 0.3 s, window 0.1-0.3 s):
    grid d/3 .. d/8 (reference d/8; --fine 10 adds d/10), coupling interval 5 .. 30
    at d/4 (reference 5), float64 at d/4.
The Voronoi lattice and VWGI candidate-h rows come from docs/analysis_accuracy.json
and docs/analysis_baselines.json (validation/analysis_accuracy.py).

The presets family runs configs/presets/{fast,balanced,paper,accurate} on both demo
scenes against the finest references (immersed: the grid family's d/10 where it exists);
a preset whose settings equal a run already made reuses that run.

    python validation/speed_accuracy.py [--outdir /work/runs/speed] [--only dry immersed grid presets]

The grid family (``--only grid``, ``--grid-coupling 5``, ``--fine 10``): grid d/3 ..
d/10 on the immersed demo scene, every point at 5 DEM steps per fluid step (d/8 and
finer exceed the CFL guard at the default 15 there), reference d/10.
"""
from __future__ import annotations

import argparse
import json
import math
import os
import sys
import time

sys.path.insert(0, os.path.dirname(__file__))   # mesh_independence.pdfs



def _run(name, cfg_name, over, path, packing):
    """Run (or reuse) one point in its own process (precision is per process); returns its record."""
    import subprocess

    import h5py

    over = json.loads(json.dumps(over))
    over.setdefault("initial", {})["packing"] = packing
    if not _done(path):
        r = subprocess.run([sys.executable, __file__, "--point", name, cfg_name, json.dumps(over), path],
                           capture_output=True, text=True)
        if r.returncode:
            raise RuntimeError(f"point {name} failed:\n{r.stderr[-3000:]}")
    with h5py.File(path, "r") as f:
        meta = json.loads(f.attrs["speed_accuracy"])
    print(json.dumps(meta), flush=True)
    return meta


def _done(path) -> bool:
    import h5py

    if not os.path.exists(path):
        return False
    try:
        with h5py.File(path, "r") as f:
            return json.loads(f.attrs.get("speed_accuracy", "{}")).get("done", False)
    except OSError:
        return False


def _point(name, cfg_name, over_json, path) -> None:
    """Child: one run, timed; its record goes into the file's attributes."""
    import h5py

    import vigs_jax  # noqa: F401
    from vigs_jax import config
    from vigs_jax._platform import set_precision

    cfg = config.load(cfg_name, json.loads(over_json))
    set_precision(cfg.scene.dtype)
    from vigs_jax import run

    t = time.perf_counter()
    res = run.simulate(cfg, path, progress=False)
    meta = {"name": name, "path": path, "wall_s": time.perf_counter() - t, "vibrating_wall_s": res.wall_seconds,
            "sim_s": res.t, "dt": float(cfg.params.dt), "precision": cfg.scene.dtype, "done": True}
    if cfg.scene.fluid is not None:
        meta["grid"] = list(cfg.scene.fluid.shape)
        meta["coupling_interval"] = cfg.scene.fluid.coupling_interval
    with h5py.File(path, "a") as f:
        f.attrs["speed_accuracy"] = json.dumps(meta)


def _errors(path, ref, t0, t1):
    import numpy as np
    from mesh_independence import pdfs

    bins_ek, bins_f = np.arange(-9.0, 0.01, 0.1), np.arange(-5.0, 2.01, 0.1)
    p, q = pdfs(path, t0, t1, bins_ek, bins_f), pdfs(ref, t0, t1, bins_ek, bins_f)

    def etk(x):
        from vigs_jax.outputs import open_run
        with open_run(x) as f:
            ts, ke = f.series("kinetic_energy")
        w = (ts > t0) & (ts <= t1 + 1e-9)
        return float(ke[w].mean())

    e, e_ref = etk(path), etk(ref)
    return {"dP_ek": float(np.abs(p[0] - q[0]).sum()), "dP_force": float(np.abs(p[1] - q[1]).sum()),
            "etk_mean_J": e, "etk_ref_J": e_ref, "etk_rel_err": abs(e / e_ref - 1)}


def _packing(cfg_name, path, perturb=0.0):
    """A settled packing of the scene (its dry DEM), optionally perturbed [m]."""
    import numpy as np

    from vigs_jax import config, io
    from vigs_jax import build
    from vigs_jax.packing import initial_state

    if os.path.exists(path):
        return path
    cfg = config.load(cfg_name, {"fluid": {"enabled": False}} if "vigs" in cfg_name else None)
    import jax
    import jax.numpy as jnp

    dem = build(cfg.scene)
    p = jax.tree_util.tree_map(jnp.asarray, cfg.params)
    s = initial_state(cfg, dem, p, progress=False)
    pos = np.asarray(s.pos, np.float64)
    if perturb:
        pos = pos + np.random.default_rng(7).normal(scale=perturb, size=pos.shape)
    io.save_packing(path, pos, cfg.to_yaml(), {"time": 0.0, "ke_per_particle": 0.0, "settled": True})
    return path


def dry(outdir, rows):
    from vigs_jax import config
    from vigs_jax.config import collision_time_limit

    base = config.load("demo")
    tc, _ = collision_time_limit(base.raw)
    pack = _packing("demo", os.path.join(outdir, "demo_pack.npz"))
    pack_b = _packing("demo", os.path.join(outdir, "demo_pack_perturbed.npz"), perturb=1e-8)
    series = 1e-4
    pts = {}
    for n in (10, 20, 30, 50):
        k = math.ceil(series / (tc / n))
        pts[f"dt_tc/{n}"] = {"time": {"dt": series / k}}
    pts["float64"] = {"precision": "float64"}
    ref_over = pts["dt_tc/50"]
    recs = {name: _run(name, "demo", o, os.path.join(outdir, f"dry_{name.replace('/', '_')}.h5"), pack)
            for name, o in pts.items()}
    recs["noise_floor"] = _run("noise_floor", "demo", ref_over, os.path.join(outdir, "dry_noise.h5"), pack_b)
    ref = recs["dt_tc/50"]["path"]
    for name, r in recs.items():
        err = _errors(r["path"], ref, 0.5, 1.0)
        row = {"family": "dry DEM (demo, 300 spheres)", "point": name, "dt_over_tc": r["dt"] / tc,
               "precision": r["precision"], "wall_s": r["vibrating_wall_s"], "sim_s": r["sim_s"], **err}
        rows.append(row)
        print(json.dumps(row), flush=True)


def immersed(outdir, rows, fine):
    pack = _packing("demo_vigs", os.path.join(outdir, "demo_vigs_pack.npz"))
    pack_b = _packing("demo_vigs", os.path.join(outdir, "demo_vigs_pack_perturbed.npz"), perturb=1e-8)
    common = {"time": {"duration": 0.3}, "fluid": {"field_rate": 0.0}}
    from vigs_jax import config

    grids = [3, 4, 5, 6, 8] + ([fine] if fine else [])
    recs = {}
    for cpd in grids:
        try:
            recs[f"d/{cpd}"] = _run(f"d/{cpd}", "demo_vigs",
                                    config.deep_update(common, {"fluid": {"cells_per_diameter": cpd}}),
                                    os.path.join(outdir, f"imm_d{cpd}.h5"), pack)
        except RuntimeError as e:          # a guard stopped it: a stability finding, recorded
            msg = str(e).strip().splitlines()[-1]
            rows.append({"family": "immersed runs stopped by a guard", "point": f"d/{cpd}", "message": msg})
            print(json.dumps(rows[-1]), flush=True)
    ref_cpd = max(int(k[2:]) for k in recs)
    recs["noise_floor"] = _run("noise_floor", "demo_vigs", config.deep_update(common, {"fluid": {"cells_per_diameter": 4}}),
                               os.path.join(outdir, "imm_noise_d4.h5"), pack_b)
    for ci in (5, 10, 30):
        recs[f"coupling_{ci}"] = _run(f"coupling_{ci}", "demo_vigs",
                                      config.deep_update(common, {"fluid": {"coupling_interval": ci}}),
                                      os.path.join(outdir, f"imm_c{ci}.h5"), pack)
    for name, r in recs.items():
        if name.startswith("d/"):
            ref, fam = recs[f"d/{ref_cpd}"]["path"], f"immersed grid (reference d/{ref_cpd})"
        elif name.startswith("coupling") or name in ("float64_d4",):
            ref, fam = recs["coupling_5"]["path"], "immersed coupling interval / precision at d/4 (reference 5)"
        else:
            ref, fam = recs["d/4"]["path"], "immersed noise floor (d/4 vs d/4 from a perturbed packing)"
        err = _errors(r["path"], ref, 0.1, 0.3)
        row = {"family": fam, "point": name, "grid": r.get("grid"), "coupling_interval": r.get("coupling_interval"),
               "precision": r["precision"], "wall_s": r["vibrating_wall_s"], "sim_s": r["sim_s"], **err}
        rows.append(row)
        print(json.dumps(row), flush=True)
    # d/4 against the coupling reference (same d/4, interval 15 vs 5)
    err = _errors(recs["d/4"]["path"], recs["coupling_5"]["path"], 0.1, 0.3)
    rows.append({"family": "immersed coupling interval / precision at d/4 (reference 5)", "point": "coupling_15",
                 "grid": recs["d/4"].get("grid"), "coupling_interval": 15, "precision": "float32",
                 "wall_s": recs["d/4"]["vibrating_wall_s"], "sim_s": recs["d/4"]["sim_s"], **err})


def immersed_grid(outdir, rows, coupling, finest):
    """Grid d/3 .. d/``finest`` on the immersed demo scene at one coupling interval.

    The family of :func:`immersed` runs at the default 15 DEM steps per fluid step,
    where d/8 and finer exceed the CFL guard on this scene; a grid family to d/10
    needs a shorter fluid step, here ``coupling`` for every point, so that the
    table isolates the grid error. Noise floor: d/5 from the perturbed packing."""
    from vigs_jax import config

    pack = _packing("demo_vigs", os.path.join(outdir, "demo_vigs_pack.npz"))
    pack_b = _packing("demo_vigs", os.path.join(outdir, "demo_vigs_pack_perturbed.npz"), perturb=1e-8)
    common = {"time": {"duration": 0.3}, "fluid": {"field_rate": 0.0, "coupling_interval": coupling}}
    recs = {}
    for cpd in [c for c in (3, 4, 5, 6, 8, 10, 12) if c <= finest]:
        # (d/4 at coupling 5 has imm_c5.h5's settings; run again so that all times are of one code)
        path = os.path.join(outdir, f"imm_c{coupling}_d{cpd}.h5")
        over = config.deep_update(common, {"fluid": {"cells_per_diameter": cpd}})
        try:
            recs[f"d/{cpd}"] = _run(f"d/{cpd}", "demo_vigs", over, path, pack)
        except RuntimeError as e:
            rows.append({"family": "immersed runs stopped by a guard", "point": f"d/{cpd}, coupling {coupling}",
                         "message": str(e).strip().splitlines()[-1]})
            print(json.dumps(rows[-1]), flush=True)
    recs["noise_floor"] = _run("noise_floor", "demo_vigs", config.deep_update(common, {"fluid": {"cells_per_diameter": 5}}),
                               os.path.join(outdir, f"imm_c{coupling}_noise_d5.h5"), pack_b)
    recs["float64"] = _run("float64", "demo_vigs", config.deep_update(common, {"fluid": {"cells_per_diameter": 4},
                                                                          "precision": "float64"}),
                           os.path.join(outdir, f"imm_c{coupling}_d4_float64.h5"), pack)
    ran = max(int(k[2:]) for k in recs if k.startswith("d/"))   # the finest grid that ran (a guard may stop one)
    ref, fam = recs[f"d/{ran}"]["path"], f"immersed grid at coupling {coupling} (reference d/{ran})"
    other = {"noise_floor": ("d/5", f"immersed noise floor at coupling {coupling} (d/5 vs d/5 from a perturbed packing)"),
             "float64": ("d/4", f"immersed precision at d/4, coupling {coupling} (reference float32)")}
    for name, r in recs.items():
        against, family = other.get(name, (None, fam))
        err = _errors(r["path"], recs[against]["path"] if against else ref, 0.1, 0.3)
        row = {"family": family, "point": name, "grid": r.get("grid"),
               "coupling_interval": r.get("coupling_interval"), "precision": r["precision"],
               "wall_s": r["vibrating_wall_s"], "sim_s": r["sim_s"], **err}
        rows.append(row)
        print(json.dumps(row), flush=True)


def presets(outdir, rows):
    """The named presets (configs/presets) on the dry and immersed demo scenes."""
    import yaml

    from vigs_jax import config

    def user(name):
        with open(config.CONFIG_DIR / f"{name}.yaml") as fh:
            return yaml.safe_load(fh)

    dry_ref = os.path.join(outdir, "dry_dt_tc_50.h5")
    # the finest immersed run: the grid family's d/10 at coupling 5 where it exists
    done = [q for q in [os.path.join(outdir, f"imm_c5_d{c}.h5") for c in (12, 10, 8)]
            + [os.path.join(outdir, f"imm_d{c}.h5") for c in (10, 8, 6, 5, 4, 3)] if _done(q)]
    imm_ref = done[0]
    for pre in ("fast", "balanced", "paper", "accurate"):
        for scene, ref, dur, win, pack in (("demo", dry_ref, None, (0.5, 1.0), "demo_pack.npz"),
                                           ("demo_vigs", imm_ref, 0.3, (0.1, 0.3), "demo_vigs_pack.npz")):
            over = config.apply_preset(user(scene), pre)
            if dur:
                over = config.deep_update(over, {"time": {"duration": dur}, "fluid": {"field_rate": 0.0}})
            cfg = config.load(scene, over)
            fl = cfg.scene.fluid
            same_as_ref = False
            path = os.path.join(outdir, f"preset_{pre}_{scene}.h5")
            # a preset whose settings equal a run already made reuses that run
            if scene == "demo_vigs" and fl.shape == (64, 160, 64) and fl.coupling_interval == 15:
                path = os.path.join(outdir, "imm_d8.h5")      # the d/8 point of the coupling-15 grid family
            if scene == "demo_vigs" and fl.shape == (64, 160, 64) and fl.coupling_interval == 5 \
                    and abs(float(cfg.params.dt) - 1e-5) < 1e-12:
                path = os.path.join(outdir, "imm_c5_d8.h5")   # the d/8 point of the coupling-5 grid family
            if scene == "demo" and pre == "accurate":
                path = os.path.join(outdir, "preset_paper_demo.h5")  # dry: the same dt as `paper`, no fluid
            try:
                r = _run(f"preset {pre}", scene, over, path, os.path.join(outdir, pack))
            except RuntimeError as e:
                rows.append({"family": "immersed runs stopped by a guard", "point": f"preset {pre}, {scene}",
                             "message": str(e).strip().splitlines()[-1]})
                print(json.dumps(rows[-1]), flush=True)
                continue
            err = _errors(r["path"], ref, *win)
            row = {"family": f"presets, {scene}", "point": pre, "dt": r["dt"], "grid": r.get("grid"),
                   "coupling_interval": r.get("coupling_interval"), "precision": r["precision"],
                   "wall_s": r["vibrating_wall_s"], "sim_s": r["sim_s"], "is_reference": same_as_ref, **err}
            rows.append(row)
            print(json.dumps(row), flush=True)


def write_doc(data, path) -> None:
    """docs/speed_accuracy.md tables from the JSON rows (the prose lives in the file's header)."""
    head = open(path).read().split("<!-- tables -->")[0] if os.path.exists(path) else "# Speed and accuracy\n\n"
    out = [head.rstrip() + "\n\n<!-- tables -->\n"]
    fams = []
    for r in data["rows"]:
        if r["family"] not in fams:
            fams.append(r["family"])
    for fam in fams:
        if fam == "immersed runs stopped by a guard":
            out += [f"\n### {fam}\n", "| point | message |", "|---|---|"]
            out += [f"| {r['point']} | {r['message']} |" for r in data["rows"] if r["family"] == fam]
            continue
        out += [f"\n### {fam}\n", "| point | settings | wall s (vibrating) | wall s / sim s | sum abs dP E_K | "
                "sum abs dP F | E_TK rel. error |", "|---|---|---|---|---|---|---|"]
        for r in (x for x in data["rows"] if x["family"] == fam):
            bits = [r["precision"]]
            if r.get("dt_over_tc"):
                bits.insert(0, f"dt = t_c/{1 / r['dt_over_tc']:.1f}")
            elif r.get("dt"):
                bits.insert(0, f"dt = {r['dt']:.3g} s")
            if r.get("grid"):
                bits.insert(0, "x".join(map(str, r["grid"])))
            if r.get("coupling_interval"):
                bits.append(f"coupling {r['coupling_interval']}")
            ref = " (reference)" if r.get("is_reference") or (r["dP_ek"] == 0 and r["dP_force"] == 0) else ""
            out.append(f"| {r['point']}{ref} | {', '.join(bits)} | {r['wall_s']:.0f} | {r['wall_s'] / r['sim_s']:.0f} | "
                       f"{r['dP_ek']:.3f} | {r['dP_force']:.3f} | {r['etk_rel_err']:.3f} |")
    with open(path, "w") as fh:
        fh.write("\n".join(out) + "\n")


def main(argv=None) -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("--outdir", default="/work/runs/speed")
    ap.add_argument("--only", nargs="*", default=["dry", "immersed", "presets"])
    ap.add_argument("--fine", type=int, default=0, help="add this finer grid (e.g. 10) as the immersed reference")
    ap.add_argument("--grid-coupling", type=int, default=5,
                    help="coupling interval of the 'grid' family (grid d/3 .. d/--fine, default d/10)")
    ap.add_argument("--json", default="docs/speed_accuracy.json")
    ap.add_argument("--point", nargs=4, help=argparse.SUPPRESS)
    a = ap.parse_args(argv)
    if a.point:
        _point(*a.point)
        return 0
    os.makedirs(a.outdir, exist_ok=True)
    import vigs_jax  # noqa: F401

    rows = []
    if "dry" in a.only:
        dry(a.outdir, rows)
    if "immersed" in a.only:
        immersed(a.outdir, rows, a.fine)
    if "grid" in a.only:
        immersed_grid(a.outdir, rows, a.grid_coupling, a.fine or 10)
    if "presets" in a.only:
        presets(a.outdir, rows)
    old = {}
    if os.path.exists(a.json):
        with open(a.json) as fh:
            old = json.load(fh)
    keep = [r for r in old.get("rows", []) if not any(r["family"] == x["family"] and r["point"] == x["point"]
                                                      for x in rows)]
    with open(a.json, "w") as fh:
        json.dump({"rows": keep + rows}, fh, indent=1)
    write_doc({"rows": keep + rows}, a.json.replace(".json", ".md"))
    return 0


if __name__ == "__main__":
    sys.exit(main())
