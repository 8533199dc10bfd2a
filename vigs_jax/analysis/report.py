"""The paper's analysis of one run file (Sec. II B, III, IV, V; Figs. 4-17): ``vigs analyze``.

:func:`analyze_run` reads a run, computes the container-bounded Voronoi volume
of every sphere in the snapshots it needs (jitted; threads on CPU, vmapped batches
on accelerators), the
discrete-particle statistics, and the VWGI fields over the last
``field_cycles`` cycles, and returns plain numpy arrays and a dict of key
scalars (:func:`key_scalars`). Figures are drawn by
:mod:`vigs_jax.analysis.figures`.

Heights H_y are measured from the layer's mean centre height (``wall.height``).
Kinetic energies are normalised by m_p a^2 f^2 as in the paper.
"""
from __future__ import annotations

import math
import time
from functools import partial

import numpy as np

from .._platform import choices
from . import convection, kinematics, series, voronoi, voronoi_rays, vwgi


def _read(path):
    from ..outputs import open_run

    with open_run(path, min_snapshots=2) as run:
        st = run.static
        series_t, etk = run.series("kinetic_energy")
        cols = run.series_attrs("new_contacts").get("columns", "")
        out = {
            "config": run.config,
            "mass": st["mass"],
            "radius": st["radius"],
            "wall_sites": st["wall_sites"],
            "t": run.times,
            "wall_y": run.snapshots("wall_displacement"),
            "pos": run.snapshots("position"),
            "vel": run.snapshots("velocity"),
            "series_t": series_t,
            "etk": etk,
            "contacts": run.series("new_contacts")[1],
            "contact_columns": [str(c) for c in (cols.split(",") if isinstance(cols, str) else cols) if c],
        }
        if run.has("fluid_force"):
            out["fluid_force"] = run.snapshots("fluid_force")
            out["buoyancy"] = st["buoyancy"]
    return out


def _threaded(fn, items, parallel: bool):
    """fn over items, in order; on CPU on as many threads as cores. XLA's CPU programs
    for one snapshot leave the second core mostly idle, and jax releases the GIL while
    they run (measured: 54 against 72 ms per Voronoi snapshot on 2 cores)."""
    import os
    from concurrent.futures import ThreadPoolExecutor

    workers = min(os.cpu_count() or 1, 8) if parallel else 1
    if workers == 1:
        return map(fn, items)
    pool = ThreadPoolExecutor(workers)
    try:
        return list(pool.map(fn, items))
    finally:
        pool.shutdown()


def analyze_run(path, t_from: float | None = None, field_cycles: int = 40, voronoi_spacing_d: float | None = None,
                voronoi_directions: int = 512, mesh_spacing_d: float = 0.8, c_crit: float = 0.1, batch: int = 8,
                progress=None) -> dict:
    """Every analysis of the paper on run file ``path``; returns a dict of numpy arrays.

    t_from: start of the statistics window [s] (default: the last 200 cycles, but
      not the first half of a run shorter than that).
    field_cycles: cycles at the end of the window used for the VWGI fields (paper: 40).
    voronoi_directions: rays per Voronoi cell (default 512: every cell within 1 % of
      voro++ on the dry and immersed paper beds, docs/analysis.md), the default estimator.
    voronoi_spacing_d: if given, the lattice estimator with this spacing in d instead
      (d/6: every cell within 2 %).
    c_crit: critical time-averaged volume fraction of the bed mask.
    """
    import jax
    import jax.numpy as jnp

    from ..outputs.live import read_live

    tic = time.perf_counter()
    r = read_live(lambda: _read(path), path)  # a running file: a read that meets a chunk's write is retried
    cfg = r["config"]
    sc = cfg.scene_section
    d = sc.particles.diameter
    R, height = sc.container.radius, sc.container.height
    a, fr = cfg.vibration.amplitude, cfg.vibration.frequency
    layer = sc.wall.enabled
    y_wall = sc.wall.height if layer else 0.0
    norm = r["mass"] * a * a * fr * fr
    t = r["t"]
    t_end = float(t[-1])
    if t_from is None:
        t_from = max(t_end - 200.0 / fr, min(1.0, 0.5 * t_end))
    win = np.flatnonzero(t >= t_from - 1e-9)
    if win.size < 2:
        raise ValueError(f"{path}: fewer than 2 snapshots at t >= {t_from} s (run ends at {t_end} s)")
    t_w, x_w, v_w = t[win], r["pos"][win], r["vel"][win]
    at_phase = np.asarray(kinematics.phase_weights(t_w, fr).sum(axis=0) > 0)  # snapshots at the paper's phases
    t_field = max(t_from, t_end - field_cycles / fr)
    in_field = t_w >= t_field - 1e-9
    need = np.flatnonzero(at_phase | in_field)

    # ---- Voronoi volumes of the snapshots needed ------------------------------
    n = x_w.shape[1]
    pick = choices()
    on_cpu = pick.analysis_threads
    per = 1 if on_cpu else batch  # CPU: single snapshots on threads; accelerators: vmapped batches
    if voronoi_spacing_d is None:
        one = voronoi_rays.make_ray_voronoi(n, R, 0.0, height, directions=voronoi_directions, batched=per > 1)
    else:
        lat = voronoi.make_lattice(R, 0.0, height, voronoi_spacing_d * d, d)
        one = jax.jit(jax.vmap(partial(voronoi.voronoi_volumes, lat)) if per > 1 else
                      partial(voronoi.voronoi_volumes, lat))
    vol_fn = one if per > 1 else (lambda g: one(g[0])[None])

    def generators(idx):
        gen = x_w[idx]
        if layer:
            sites = r["wall_sites"][None] + np.array([0.0, 1.0, 0.0]) * r["wall_y"][win][idx][:, None, None]
            gen = np.concatenate([gen, sites], axis=1)
        if len(idx) < per:
            gen = np.concatenate([gen, np.repeat(gen[-1:], per - len(idx), axis=0)])
        return np.asarray(vol_fn(jnp.asarray(gen)))[: len(idx), :n]

    vols = np.full((len(t_w), n), np.nan)
    chunks = [need[s:s + per] for s in range(0, len(need), per)]
    for j, (idx, v) in enumerate(zip(chunks, _threaded(generators, chunks, on_cpu))):
        vols[idx] = v
        if progress and (j + 1) % max(1, 64 // per) == 0:
            progress(f"voronoi {min((j + 1) * per, len(need))}/{len(need)}")
    c_w = np.asarray(voronoi.volume_fraction(vols, 0.5 * d))
    t_voronoi = time.perf_counter() - tic

    ek = kinematics.kinetic_energy(v_w, r["mass"]) / norm
    hy = (x_w[..., 1] - y_wall) / d
    ek = np.asarray(ek)
    out = {"path": str(path), "d": d, "radius": R, "frequency": fr, "norm": norm, "t_from": t_from, "t_end": t_end,
           "y_wall": y_wall, "layer": layer}

    # ---- E_TK (Fig. 5) --------------------------------------------------------------
    ts, etk = r["series_t"], r["etk"] / norm
    sw = ts > t_from
    starts, means = series.cycle_means(ts, etk, fr, t_from)
    f_peak, (freqs, amp) = series.dominant_frequency(ts[sw], etk[sw])
    out.update(series_t=ts[sw], etk=etk[sw], cycle_starts=starts, cycle_means=means, spectrum=(freqs, amp),
               f_peak=f_peak)

    # ---- phase and height PDFs of E_K and C (Figs. 6-7) ------------------------------
    ek_bins, c_bins = np.arange(0.0, 6.0 + 1e-9, 0.1), np.arange(0.0, 0.8 + 1e-9, 0.01)
    ph_sel = at_phase
    out["phase_pdf_ek"] = kinematics.phase_pdfs(t_w[ph_sel], ek[ph_sel], fr, ek_bins)
    out["phase_pdf_c"] = kinematics.phase_pdfs(t_w[ph_sel], c_w[ph_sel], fr, c_bins)
    h_edges = np.arange(0.0, 20.0 + 1e-9, 5.0)
    out["height_edges"] = h_edges
    out["height_pdf_ek"] = kinematics.height_binned_pdfs(ek[ph_sel], hy[ph_sel], h_edges, ek_bins)
    out["height_pdf_c"] = kinematics.height_binned_pdfs(c_w[ph_sel], hy[ph_sel], h_edges, c_bins)

    # ---- collisions against phase (Fig. 8) -------------------------------------------
    centres, folded = kinematics.phase_folded(ts[sw], r["contacts"][sw], fr, 40)
    out.update(collision_phase=centres, collisions=folded, collision_columns=r["contact_columns"])

    # ---- directions (Figs. 9-11), above 5 d ----------------------------------------
    up = hy > 5.0
    axis_ek = kinematics.axis_kinetic_energy(v_w, r["mass"]) / norm
    out["axis_ek_pdf"] = [kinematics.pdf(axis_ek[..., k][up], ek_bins) for k in range(3)]
    theta, rxz, alpha_y, alpha_xz = kinematics.polar_kinematics(x_w, v_w)
    th_edges = np.linspace(0, 2 * np.pi, 13)
    ang_bins = np.linspace(0, 2 * np.pi, 37)
    out["alpha_xz_vs_theta"] = kinematics.conditional_pdfs(theta[up], alpha_xz[up], th_edges, ang_bins)
    out["alpha_xz_theta_correlation"] = float(kinematics.angle_correlation(alpha_xz, theta, up))
    r_edges = np.arange(0, 7.0 + 1e-9, 1.4) * d
    out["r_edges"] = r_edges
    out["alpha_y_vs_r"] = kinematics.conditional_pdfs(rxz[up], alpha_y[up], r_edges, np.linspace(0, np.pi, 19))
    out["ek_vs_r"] = kinematics.conditional_pdfs(rxz[up], ek[up], r_edges, ek_bins)
    okc = up & np.isfinite(c_w)
    out["c_vs_r"] = kinematics.conditional_pdfs(rxz[okc], c_w[okc], r_edges, c_bins)
    out["mean_up_fraction_vs_r"] = [float(np.mean(alpha_y[up & (rxz > lo) & (rxz <= hi)] < np.pi / 2))
                                    if np.any(up & (rxz > lo) & (rxz <= hi)) else float("nan")
                                    for lo, hi in zip(r_edges[:-1], r_edges[1:])]

    # ---- local heterogeneity in cubes of 2 d (Fig. 12) -----------------------------
    sel = np.flatnonzero(ph_sel)
    keys, cmean, cstd, cnt = kinematics.cube_statistics(x_w[sel], c_w[sel], 2 * d, (-R, y_wall, -R))
    ok = cnt >= 3
    out["cube_std_pdf"] = kinematics.pdf(cstd[ok], np.arange(0, 0.3 + 1e-9, 0.01))
    # PDFs of C in the paper's sampled 2 d cubes (Fig. 12a-b): centred on Z = 0 at
    # heights 6, 8, 10 d and R_xz = 0, 2, 5 d (those that fit in the cylinder)
    samples = []
    xs_sel, cs_sel = x_w[sel], c_w[sel]
    for h_d in (6.0, 8.0, 10.0):
        for r_d in (r for r in (0.0, 2.0, 5.0) if (r + 1.0) * d <= R):
            centre = np.array([r_d * d, y_wall + h_d * d, 0.0])
            inside = np.all(np.abs(xs_sel - centre) <= d, axis=-1) & np.isfinite(cs_sel)
            if inside.sum() > 1:
                samples.append((h_d, r_d, *kinematics.pdf(cs_sel[inside], c_bins), int(inside.sum())))
    out["cube_pdfs"] = samples

    # ---- VWGI fields over the last field_cycles cycles (Figs. 4, 13, 14, 16, 17) ------------
    # the mesh starts at the layer's mean centre plane: below it is the vibrating wall, not the bed
    mesh = vwgi.cylinder_mesh(R, y_wall, height, mesh_spacing_d * d)
    hs = vwgi.h_candidates(d)
    fi = np.flatnonzero(in_field)
    vals = [v_w[fi], ek[fi][..., None], c_w[fi][..., None]]
    names = ["u_x", "u_y", "u_z", "E_K", "C"]
    immersed = "fluid_force" in r
    if immersed:
        p_t, p_d, p_b = kinematics.fluid_power(v_w, r["fluid_force"][win], r["buoyancy"])
        def power_bins(p):
            lo, hi = np.percentile(np.asarray(p[ph_sel]), [0.5, 99.5])
            return np.linspace(lo, hi, 101)

        out["power_pdf"] = {k: kinematics.pdf(p[ph_sel], power_bins(p)) for k, p in
                            (("total", p_t), ("drag", p_d), ("buoyancy", p_b))}
        out["power_below_5d_negative_fraction"] = float(np.mean(p_t[ph_sel][hy[ph_sel] <= 5] < 0))
        vals += [p_t[fi][..., None], p_d[fi][..., None], p_b[fi][..., None]]
        names += ["Power_t", "Power_d", "Power_b"]
    yv = np.concatenate(vals, axis=-1)
    lattice = vwgi.MeshLattice(mesh, mesh_spacing_d * d, float(hs.max()))
    if pick.vwgi_two_programs:  # slots and sums as two programs: 2x faster on CPU (vwgi.interpolate_on_slots)
        slots = jax.jit(lattice.slots)
        sums = jax.jit(lambda pt, r2, x, v, y: vwgi.interpolate_on_slots(lattice, pt, r2, x, v, y, hs))
        interp = lambda x, v, y: sums(*slots(x), x, v, y)  # noqa: E731
    else:
        interp = jax.jit(lambda x, v, y: vwgi.interpolate_on_lattice(lattice, x, v, y, hs))

    def field(j):
        res = interp(jnp.asarray(x_w[fi[j]]), jnp.asarray(vols[fi[j]]), jnp.asarray(yv[j]))
        return np.asarray(res.values), np.asarray(res.wt)

    f_all, wt_all = zip(*_threaded(field, range(len(fi)), on_cpu)) if len(fi) else ([], [])
    f_all, wt_all = np.stack(f_all), np.stack(wt_all)  # (K, M, k), (K, M)
    c_mean = f_all[..., names.index("C")].mean(axis=0)
    bed = vwgi.bed_mask(c_mean, c_crit)
    mean_fields = f_all.mean(axis=0)
    out.update(mesh=mesh, field_names=names, mean_fields=mean_fields, bed=bed, c_crit=c_crit,
               wt_in_bed=np.abs(1.0 - wt_all[:, bed]).ravel(), n_field_snapshots=len(fi))

    # planes, convection centres and A (Z = 0 plane, Y > 5 d)
    masked = np.where(bed[:, None], mean_fields, np.nan)
    xs, ys, gz = convection.plane_grid(mesh, masked, axis=2)
    zs, _, gx = convection.plane_grid(mesh, masked, axis=0)
    out.update(plane_z0=(xs, ys, gz), plane_x0=(zs, ys, gx))
    y_min = y_wall + 5 * d
    ux, uy = gz[..., 0], gz[..., 1]
    cen = convection.convection_centres(xs, ys, ux, uy, y_min)
    rolls = {}
    for side, c in cen.items():
        if c is None:
            rolls[side] = None
            continue
        half = (xs < 0) if side == "left" else (xs > 0)
        mask = half[:, None] & (ys > y_min)[None, :] & np.isfinite(ux)
        rolls[side] = {"X": c[0], "Y": c[1], "H_y_d": (c[1] - y_wall) / d, "R_xz_d": abs(c[0]) / d,
                       "A": convection.angular_velocity(xs, ys, ux, uy, c, mask)}
    out["rolls"] = rolls
    out["direction_gradients"] = convection.direction_gradients(xs, ys, ux, uy)

    # momentum transfer and diffusion (Eq. 21-24), points inside the bed above 5 d
    u_k, c_k = f_all[..., 0:3], f_all[..., names.index("C")]
    rho_p = cfg.material.density
    above = bed & (mesh[:, 1] > y_min)
    pc, pd, pci, pdi = convection.momentum_transfer(u_k, c_k, rho_p, above)
    out.update(p_c=pc, p_d=pd, p_c_field=pci, p_d_field=pdi)
    out["timing_s"] = {"voronoi": t_voronoi, "total": time.perf_counter() - tic,
                       "voronoi_snapshots": int(len(need)), "vwgi_snapshots": int(len(fi)),
                       "voronoi_retries": int(getattr(one, "retries", 0))}
    return out


def key_scalars(res: dict) -> dict:
    """The JSON summary of :func:`analyze_run`'s result (issue 4 item 4)."""
    q = np.percentile(res["wt_in_bed"], [50, 90, 95, 99]) if res["wt_in_bed"].size else [math.nan] * 4
    m = res["cycle_means"]
    out = {
        "file": res["path"],
        "window_s": [res["t_from"], res["t_end"]],
        "etk_norm_cycle_mean": float(m.mean()) if m.size else math.nan,
        "etk_norm_cycle_std": float(m.std(ddof=1)) if m.size > 1 else 0.0,
        "n_cycles": int(m.size),
        "spectral_peak_hz": res["f_peak"],
        "convection": res["rolls"],
        "alpha_xz_theta_correlation": res["alpha_xz_theta_correlation"],
        "p_c": dict(zip("xyz", map(float, res["p_c"]))),
        "p_d": dict(zip("xyz", map(float, res["p_d"]))),
        "one_minus_wt_quantiles": dict(zip(["p50", "p90", "p95", "p99"], map(float, q))),
        "one_minus_wt_fraction_below_0.2": float(np.mean(res["wt_in_bed"] < 0.2)) if res["wt_in_bed"].size else None,
        "bed_mesh_points": int(res["bed"].sum()),
        "field_snapshots": res["n_field_snapshots"],
        "timing_s": res["timing_s"],
    }
    if "power_pdf" in res:
        out["power_below_5d_negative_fraction"] = res["power_below_5d_negative_fraction"]
    return out


__all__ = ["analyze_run", "key_scalars"]
