"""Immersed vs dry bed: E_TK/(m_p a^2 f^2) per cycle and the liquid's mean flow.

    python validation/immersed_physics.py IMMERSED.h5 DRY.h5 [--t-from 1.0] [--doc docs/vigs_physics.md]

Both runs must share the scene (Table I); the immersed one needs field snapshots.
Writes the per-cycle energies (JSON, PNG) and a markdown report.
"""
from __future__ import annotations

import argparse
import json
import os


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("immersed")
    ap.add_argument("dry")
    ap.add_argument("--t-from", type=float, default=1.0, help="start of the averaging window [s]")
    ap.add_argument("--doc", default="docs/vigs_physics.md")
    args = ap.parse_args()

    from vigs_jax.outputs import open_run
    import numpy as np

    from vigs_jax.analysis import cycle_means, roll_summary, summarize_run

    out = {}
    grid = None
    for name, path in (("immersed", args.immersed), ("dry", args.dry)):
        with open_run(path) as f:
            raw = f.config.to_dict()
            if name == "immersed":
                grid = raw["fluid"]["cells_per_diameter"]
            mass = f.static["mass"]
            ts, ke = f.series("kinetic_energy")
        a, fr = raw["vibration"]["amplitude"], raw["vibration"]["frequency"]
        t_end = min(float(ts[-1]), 3.0 + 1e-9)
        sel = ts <= t_end
        starts, means = cycle_means(ts[sel], ke[sel] / (mass * a**2 * fr**2), fr, 0.0)
        win = starts >= args.t_from
        s = summarize_run(path, t_from=args.t_from)
        s.pop("height_histogram_d", None)
        out[name] = {"path": path, "cycle_start": starts.tolist(), "etk_norm": means.tolist(),
                     "etk_norm_mean": float(means[win].mean()), "etk_norm_std": float(means[win].std(ddof=1)),
                     "summary": s}
    imm = out["immersed"]
    imm["rolls_above_5d"] = roll_summary(args.immersed, args.t_from)
    ratio = imm["etk_norm_mean"] / out["dry"]["etk_norm_mean"]
    base = os.path.splitext(args.doc)[0]
    with open(base + ".json", "w") as fh:
        json.dump(out, fh, indent=1)

    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(7, 3.5))
    for name in ("dry", "immersed"):
        ax.semilogy(out[name]["cycle_start"], out[name]["etk_norm"], label=name)
    ax.set_xlabel("t [s] (start of cycle)")
    ax.set_ylabel("E_TK / (m_p a^2 f^2), cycle mean")
    ax.legend()
    fig.tight_layout()
    fig.savefig(base + "_etk.png", dpi=110)
    r = imm["rolls_above_5d"]
    s = imm["summary"]
    lines = [f"# Immersed (grid d/{grid}) vs dry bed (issue 3, item 7)", "",
             f"`python validation/immersed_physics.py {args.immersed} {args.dry} --t-from {args.t_from}`", "",
             "| | dry | immersed |", "|---|---|---|",
             f"| E_TK/(m_p a^2 f^2), cycle mean over t >= {args.t_from} s | {out['dry']['etk_norm_mean']:.1f} +- "
             f"{out['dry']['etk_norm_std']:.1f} | {imm['etk_norm_mean']:.2f} +- {imm['etk_norm_std']:.2f} |",
             f"| ratio immersed/dry | | {ratio:.4f} |",
             f"| bed height above the layer, median / p90 [d] | {out['dry']['summary']['height_above_layer_d']['p50']:.2f}"
             f" / {out['dry']['summary']['height_above_layer_d']['p90']:.2f} | "
             f"{s['height_above_layer_d']['p50']:.2f} / {s['height_above_layer_d']['p90']:.2f} |",
             f"| spectral peak of E_TK [Hz] | {out['dry']['summary']['dominant_frequency_hz']:.1f} | "
             f"{s['dominant_frequency_hz']:.1f} |", "",
             f"Liquid: mean kinetic energy {s.get('fluid_ke_mean_J', float('nan')):.3g} J; CFL mean "
             f"{s['fluid_cfl']['mean']:.2f}, max {s['fluid_cfl']['max']:.2f}, above 1 in "
             f"{100 * s['fluid_cfl']['fraction_above_1']:.0f} % of the series points.", "",
             f"Mean flow above 5 d (azimuthal and time average of {r['snapshots']} field snapshots, "
             f"{r['window_s'][0]:.2f}-{r['window_s'][1]:.2f} s): stream-function extremum at r = "
             f"{r['roll_centre_r_over_d']:.1f} d, {r['roll_centre_height_over_d']:.1f} d above the layer, "
             f"sense: {r['sense']} (axis mean u_y above 5 d = {r['axis_mean_uy_above_5d_m_s']:.3g} m/s; largest "
             f"mean speed there {r['max_mean_speed_above_5d_m_s']:.3g} m/s).", "",
             f"![E_TK per cycle]({os.path.basename(base)}_etk.png)", ""]
    with open(args.doc, "w") as fh:
        fh.write("\n".join(lines))
    print("\n".join(lines))


if __name__ == "__main__":
    main()
