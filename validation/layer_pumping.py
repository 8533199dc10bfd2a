"""The vibrating layer alone in liquid: the fluid's response against the fluid step (issue 16, item 1).

The immersed demo scene's layer (configs/demo_vigs.yaml: R = 4 cm, Table I's vibration
with its 2-cycle ramp) with one free sphere left near the lid (gravity off, so it stays
out of the way) and the liquid driven by the layer's spheres alone. Recorded every
coupling interval: the fluid's kinetic energy and CFL number. The bed's energy depends on
how the layer pumps liquid through its holes; if that pumping depends on dt_f, the bed's
time-step error has its source here and not in the free spheres' coupling (one sphere's
fall and rebound are converged in dt_f with the consistent blend, docs/coupling_factors.md).

    python validation/layer_pumping.py [--cpd 4] [--points ...] [--t-end 0.2] [--json OUT]
"""
from __future__ import annotations

import argparse
import os
import sys
import time

sys.path.insert(0, os.path.dirname(__file__))
from _points import run_points  # noqa: E402

POINTS = {
    "c15": {},
    "c5": {"fluid": {"coupling_interval": 5}},
    "c5_dt5e-6": {"fluid": {"coupling_interval": 5}, "time": {"dt": 5e-6}},
    "cons_c15": {"fluid": {"ib_forcing": "consistent"}},
    "cons_c5": {"fluid": {"ib_forcing": "consistent", "coupling_interval": 5}},
    "cons_c5_dt5e-6": {"fluid": {"ib_forcing": "consistent", "coupling_interval": 5}, "time": {"dt": 5e-6}},
    "cons_c5_dt2.5e-6": {"fluid": {"ib_forcing": "consistent", "coupling_interval": 5}, "time": {"dt": 2.5e-6}},
}
for _n in (2, 3, 6, 8):  # correction + projection passes (multi-direct forcing)
    for _k in ("c15", "c5", "c5_dt5e-6", "cons_c15", "cons_c5", "cons_c5_dt5e-6", "cons_c5_dt2.5e-6"):
        _o = POINTS[_k]
        POINTS[f"ib{_n}_{_k}"] = {**_o, "fluid": {**_o.get("fluid", {}), "ib_iterations": _n}}
for _k in ("cons_c15", "cons_c5", "cons_c5_dt5e-6"):  # the implicit correction (fluid/ib_implicit.py)
    _o = POINTS[_k]
    POINTS[_k.replace("cons", "imp")] = {**_o, "fluid": {**_o.get("fluid", {}), "ib_forcing": "implicit"}}
for _k in ("imp_c15", "imp_c5"):  # fewer PCG iterations of the implicit correction's solve
    _o = POINTS[_k]
    POINTS[_k.replace("imp", "imp3")] = {**_o, "fluid": {**_o["fluid"], "ib_solver_iterations": 3}}
for _k in list(POINTS):  # the advection sub-cycled 4x (the TVD cap at CFL 2 instead of 0.5)
    _o = POINTS[_k]
    POINTS[f"adv4_{_k}"] = {**_o, "fluid": {**_o.get("fluid", {}), "advection_substeps": 4}}


def spaced_layer(spacing: float) -> None:
    """Probe only: the layer's hexagonal lattice (and rim ring) at ``spacing`` diameters instead of 1
    (touching spheres, open area ~9 % of the plane: sub-cell throats). At 1.4 the open area is ~54 %,
    the narrowest throat 0.4 d (1.6 cells at d/4, 3.2 at d/8), and a free sphere still cannot pass
    (the lattice hollow admits 2 (1.4) / sqrt(3) - 1 = 0.62 d)."""
    from vigs_jax.dem import geometry, model

    base = geometry.wall_layer_sites
    model.wall_layer_sites = lambda radius, d: base(radius + (spacing - 1.0) * d / 2, spacing * d) \
        if spacing != 1.0 else base(radius, d)


def pumping(cpd: int, name: str, t_end: float = 0.2, window=(0.1, 0.2), spacing: float = 1.0) -> dict:
    import jax
    import numpy as np

    spaced_layer(spacing)

    from vigs_jax import build, config, runner
    from vigs_jax.dem import model

    over = config.deep_update({"scene": {"particles": {"count": 1}}, "gravity": 0.0,
                               "fluid": {"cells_per_diameter": cpd, "max_cfl": 5.0}}, POINTS[name])
    cfg = config.load("demo_vigs", over)
    m = build(cfg.scene)
    p = runner.device_params(cfg.params)
    s = m.init_state(np.array([[0.0, 0.17, 0.0]]), p)
    n_c = cfg.scene.fluid.coupling_interval
    dt_f = float(cfg.params.dt) * n_c
    k = int(round(t_end / dt_f))

    @jax.jit
    def run(s):
        def one(x, _):
            x = m.advance(x, p, n_c)
            return x, (m.fluid_kinetic_energy(x, p), x.fluid.cfl)
        return jax.lax.scan(one, s, None, length=k)

    t0 = time.perf_counter()
    _, (ke, cfl) = run(s)
    ke, cfl = np.asarray(ke, np.float64), np.asarray(cfl, np.float64)
    t = (np.arange(k) + 1) * dt_f
    w = (t >= window[0]) & (t < window[1])
    return {"point": name, "cpd": cpd, "dt_f": dt_f, "layer_spacing_d": spacing,
            "layer_spheres": len(model.wall_layer_sites(cfg.scene.cyl_radius, cfg.scene.diameter)),
            "fluid_ke_mean_J": float(ke[w].mean()),
            "fluid_ke_max_J": float(ke[w].max()), "cfl_max": float(cfl[w].max()),
            "wall_s": time.perf_counter() - t0, "window": list(window)}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--cpd", type=int, nargs="+", default=[4])
    ap.add_argument("--points", nargs="+", default=list(POINTS))
    ap.add_argument("--t-end", type=float, default=0.2)
    ap.add_argument("--json", default=None)
    ap.add_argument("--spacing", type=float, default=1.0, help="the layer's lattice spacing in diameters (probe)")
    args = ap.parse_args(argv)
    run_points(lambda c, n: pumping(c, n, args.t_end, spacing=args.spacing), args.cpd, args.points, args.json)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
