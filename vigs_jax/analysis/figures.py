"""The paper's figures from :func:`vigs_jax.analysis.report.analyze_run` results (matplotlib, PNG).

Every function takes a list of results (one run, or a dry and an immersed run
with ``vigs analyze --compare``) and draws them on the same axes, labelled by
file name. :func:`write_all` writes every figure into a folder.
"""
from __future__ import annotations

import os

import numpy as np


def _plt():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def _label(res):
    return os.path.splitext(os.path.basename(res["path"]))[0]


def fig04_wt(results, ax):
    for r in results:
        if r["wt_in_bed"].size:
            h, e = np.histogram(r["wt_in_bed"], bins=np.arange(0, 1.0 + 1e-9, 0.01), density=True)
            ax.plot(0.5 * (e[1:] + e[:-1]), h, label=_label(r))
    ax.axvline(0.2, color="k", ls=":", lw=0.8)
    ax.set(xlabel="|1 - W_t|", ylabel="PDF", title="Fig. 4: cumulative VWGI weight (bed points)")


def fig05_etk(results, axes):
    for r in results:
        axes[0].plot(r["series_t"], r["etk"], lw=0.5, label=_label(r))
        f, a = r["spectrum"]
        axes[1].plot(f, a, lw=0.8, label=_label(r))
        if r["cycle_means"].size > 1:
            axes[2].hist(r["cycle_means"], bins=20, density=True, histtype="step", label=_label(r))
    axes[0].set(xlabel="t [s]", ylabel="E_TK / m a^2 f^2", title="Fig. 5a")
    axes[1].set(xlabel="f [Hz]", ylabel="normalised amplitude", xlim=(0, 200), title="Fig. 5b")
    axes[2].set(xlabel="cycle-mean E_TK / m a^2 f^2", ylabel="PDF", title="Fig. 5c")


def _pdf_lines(ax, pdfs, label, styles=("-", "--", ":", "-.", (0, (1, 3)))):
    from .kinematics import PAPER_PHASES

    c, dens, counts = pdfs
    for key, row, n, ls in zip(PAPER_PHASES, np.asarray(dens), np.asarray(counts), styles):
        if n > 0:
            ax.plot(c, row, ls=ls, label=f"{label} {key:g} T")


def fig06_phase(results, axes):
    for r in results:
        _pdf_lines(axes[0], r["phase_pdf_ek"], _label(r))
        _pdf_lines(axes[1], r["phase_pdf_c"], _label(r))
    axes[0].set(xlabel="E_K / m a^2 f^2", ylabel="PDF", yscale="log", title="Fig. 6: E_K at cycle phases")
    axes[1].set(xlabel="C", ylabel="PDF", title="Fig. 6: C at cycle phases")


def fig07_height(results, axes):
    for r in results:
        e = r["height_edges"]
        for ax, key in ((axes[0], "height_pdf_ek"), (axes[1], "height_pdf_c")):
            c, dens, counts = r[key]
            for lo, hi, row, n in zip(e[:-1], e[1:], np.asarray(dens), np.asarray(counts)):
                if n > 1:
                    ax.plot(c, row, label=f"{_label(r)} H_y in ({lo:g}, {hi:g}] d")
    axes[0].set(xlabel="E_K / m a^2 f^2", ylabel="PDF", yscale="log", title="Fig. 7: by height")
    axes[1].set(xlabel="C", ylabel="PDF", title="Fig. 7: by height")


def fig08_collisions(results, axes):
    for r in results:
        cols = r["collision_columns"] or [f"col{k}" for k in range(r["collisions"].shape[1])]
        for k, ax in enumerate(axes):
            if k < r["collisions"].shape[1]:
                ax.plot(r["collision_phase"], r["collisions"][:, k], label=_label(r))
                ax.set(title=f"Fig. 8: {cols[k]}", xlabel="t / T", ylabel="new contacts per interval")


def fig09_axes(results, ax):
    for r in results:
        for k, name in enumerate("xyz"):
            c, dens = r["axis_ek_pdf"][k]
            ax.plot(c, dens, label=f"{_label(r)} E_{name}K")
    ax.set(xlabel="E / m a^2 f^2", ylabel="PDF", yscale="log", title="Fig. 9a: per-axis E_K (H_y > 5 d)")


def fig10_theta(results, axes):
    for ax, r in zip(axes, results):
        ax.imshow(r["alpha_xz_vs_theta"].T, origin="lower", aspect="auto", extent=(0, 2 * np.pi, 0, 2 * np.pi))
        ax.set(xlabel="theta [rad]", ylabel="alpha_xz [rad]",
               title=f"Fig. 10: {_label(r)} (corr {r['alpha_xz_theta_correlation']:.2f})")


def fig11_radius(results, ax):
    for r in results:
        rc = 0.5 * (r["r_edges"][1:] + r["r_edges"][:-1]) / r["d"]
        ax.plot(rc, r["mean_up_fraction_vs_r"], "o-", label=_label(r))
    ax.set(xlabel="R_xz / d", ylabel="fraction moving up (alpha_y < pi/2)", title="Fig. 11: H_y > 5 d")


def fig12_heterogeneity(results, axes):
    styles = ("-", "--", ":")
    for r in results:
        for k, (h_d, r_d, c, dens, n) in enumerate(r["cube_pdfs"]):
            axes[0].plot(c, dens, ls=styles[k % 3], label=f"{_label(r)} H_y {h_d:g} d, R_xz {r_d:g} d")
        c, dens = r["cube_std_pdf"]
        axes[1].plot(c, dens, label=_label(r))
    axes[0].set(xlabel="C", ylabel="PDF", title="Fig. 12a-b: C in sampled 2 d cubes (Z = 0)")
    axes[1].set(xlabel="std of C in a 2 d cube", ylabel="PDF", title="Fig. 12c-d: local heterogeneity")


def _plane(ax, plane, k, d, y_wall, title):
    xs, ys, g = plane
    im = ax.pcolormesh(xs / d, (ys - y_wall) / d, g[..., k].T, shading="nearest")
    ax.quiver(xs / d, (ys - y_wall) / d, g[..., 0].T, g[..., 1].T, scale=None)
    ax.set(aspect="equal", xlabel="X / d", ylabel="H_y / d", title=title)
    return im


def fig13_fields(results, axes):
    for row, r in zip(axes, results):
        for ax, (name, plane, label) in zip(row, [(n, p, lab) for p, lab in (("plane_z0", "Z = 0"),
                                                                            ("plane_x0", "X = 0"))
                                                  for n in ("E_K", "C")]):
            k = r["field_names"].index(name)
            xs, ys, g = r[plane]
            if plane == "plane_x0":  # horizontal axis Z, in-plane velocity (u_z, u_y)
                g = g[..., [2, 1, 0] + list(range(3, g.shape[-1]))]
            im = _plane(ax, (xs, ys, g), k, r["d"], r["y_wall"], f"Fig. 13 {_label(r)}: {name}, {label}")
            ax.figure.colorbar(im, ax=ax)


def _scalar_plane(ax, r, values, title):
    from .convection import plane_grid

    xs, ys, g = plane_grid(r["mesh"], np.where(r["bed"], values, np.nan), axis=2)
    im = ax.pcolormesh(xs / r["d"], (ys - r["y_wall"]) / r["d"], g.T, shading="nearest")
    ax.set(aspect="equal", xlabel="X / d", ylabel="H_y / d", title=title)
    ax.figure.colorbar(im, ax=ax)


def fig16_fields(results, axes):
    for row, r in zip(axes, results):
        _scalar_plane(row[0], r, r["p_c_field"][:, 1], f"Fig. 16 {_label(r)}: p_yc, Z = 0")
        _scalar_plane(row[1], r, r["p_d_field"][:, 1], f"Fig. 16 {_label(r)}: p_yd, Z = 0")


def fig17_fields(results, axes):
    wet = [r for r in results if "Power_t" in r["field_names"]]
    for row, r in zip(axes, wet):
        for ax, name in zip(row, ("Power_t", "Power_d", "Power_b")):
            _scalar_plane(ax, r, r["mean_fields"][:, r["field_names"].index(name)],
                          f"Fig. 17 {_label(r)}: {name} [W], Z = 0")


def fig14_convection(results, axes):
    for row, r in zip(axes, results):
        xs, ys, _ = r["plane_z0"]
        gy, gx = r["direction_gradients"]
        for ax, g, name in zip(row, (gy, gx), ("|d alpha_y / dX|", "|d alpha_x / dY|")):
            im = ax.pcolormesh(xs / r["d"], (ys - r["y_wall"]) / r["d"], g.T, shading="nearest")
            for side, c in r["rolls"].items():
                if c:
                    ax.plot(c["X"] / r["d"], c["H_y_d"], "r+", ms=12)
                    ax.annotate(f"A={c['A']:.2f}", (c["X"] / r["d"], c["H_y_d"]), color="r")
            ax.set(aspect="equal", xlabel="X / d", ylabel="H_y / d", title=f"Fig. 14 {_label(r)}: {name}")
            ax.figure.colorbar(im, ax=ax)


def fig16_momentum(results, ax):
    w = 0.35
    for i, r in enumerate(results):
        x = np.arange(3) + i * w
        ax.bar(x, r["p_c"], w * 0.9, label=f"{_label(r)} p_c")
        ax.bar(x, r["p_d"], w * 0.45, label=f"{_label(r)} p_d", alpha=0.7)
    ax.set_xticks(np.arange(3) + 0.5 * w * (len(results) - 1), ["X", "Y", "Z"])
    ax.set(ylabel="kg / (m^2 s)", title="Fig. 16: momentum transfer p_c and diffusion p_d")


def fig17_power(results, ax):
    for r in results:
        for name, (c, dens) in r.get("power_pdf", {}).items():
            ax.plot(c, dens, label=f"{_label(r)} Power_{name[0]}")
    ax.set(xlabel="power [W]", ylabel="PDF", yscale="log", title="Fig. 17: fluid-force power")


def write_all(results, out_dir: str) -> list[str]:
    """Draw every figure into ``out_dir``; returns the file paths."""
    plt = _plt()
    os.makedirs(out_dir, exist_ok=True)
    n = len(results)
    # (name, rows, cols, what the function takes: one axes, a row of them, or the grid)
    specs = [
        ("fig04_wt", 1, 1, "one", fig04_wt), ("fig05_etk", 1, 3, "row", fig05_etk),
        ("fig06_phase", 1, 2, "row", fig06_phase), ("fig07_height", 1, 2, "row", fig07_height),
        ("fig08_collisions", 1, 3, "row", fig08_collisions), ("fig09_axis_ek", 1, 1, "one", fig09_axes),
        ("fig10_theta", 1, n, "row", fig10_theta), ("fig11_radius", 1, 1, "one", fig11_radius),
        ("fig12_heterogeneity", 1, 2, "row", fig12_heterogeneity), ("fig13_fields", n, 4, "grid", fig13_fields),
        ("fig14_convection", n, 2, "grid", fig14_convection), ("fig16_momentum", 1, 1, "one", fig16_momentum),
        ("fig16_fields", n, 2, "grid", fig16_fields),
    ]
    n_wet = sum("power_pdf" in r for r in results)
    if n_wet:
        specs += [("fig17_power", 1, 1, "one", fig17_power), ("fig17_fields", n_wet, 3, "grid", fig17_fields)]
    paths = []
    for name, rows, cols, kind, fn in specs:
        fig, axes = plt.subplots(rows, cols, figsize=(5 * cols, 4 * rows), squeeze=False)
        fn(results, {"one": axes[0, 0], "row": axes[0], "grid": axes}[kind])
        for ax in axes.ravel():
            if ax.get_legend_handles_labels()[0]:
                ax.legend(fontsize=6)
        fig.tight_layout()
        path = os.path.join(out_dir, name + ".png")
        fig.savefig(path, dpi=110)
        plt.close(fig)
        paths.append(path)
    return paths


__all__ = ["write_all"]
