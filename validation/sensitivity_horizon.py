"""How gradients of time averages behave with the horizon in a chaotic bed (issue 5, item 2).

1. Horizon study: from one vibrating state of the demo bed (300 spheres, float64),
   M copies with positions perturbed by 1e-7 d; for each horizon T the reverse-mode
   d<E_TK>_T/da of every copy (vmapped), and one central finite difference (step
   1e-7 a) for the unperturbed copy. Reported: mean, spread (std) and median |g|
   over the copies, the coefficient of variation, and |grad/FD - 1|.
2. Long-time average: the ensemble estimator (gradients over a short horizon from
   M states spaced along the trajectory) against the slope of <E_TK> over long
   runs at a (1 -+ 5 %), measured with `vigs sweep` (standard error from cycle means).

    python validation/sensitivity_horizon.py [--json docs/sensitivity.json] [--long 2.0]
"""
from __future__ import annotations

import argparse
import json
import os
import sys
import time


def main(argv=None) -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("--json", default="docs/sensitivity.json")
    ap.add_argument("--horizons", type=int, nargs="*", default=[100, 300, 1000, 3000, 10000],
                    help="part 1 horizons (none: keep the rows already in --json)")
    ap.add_argument("--members", type=int, default=8)
    ap.add_argument("--long", type=float, default=2.0, help="duration of the long runs [s] (0: skip part 2)")
    a = ap.parse_args(argv)

    import vigs_jax  # noqa: F401
    from vigs_jax._platform import set_precision

    set_precision("float64")
    import jax
    import jax.numpy as jnp
    import numpy as np

    from vigs_jax import config
    from vigs_jax import build
    from vigs_jax.run import simulate
    from vigs_jax.sensitivity import _compiled, _default_chunk, ensemble_sensitivity

    cfg = config.load("demo", {"precision": "float64"})
    dem = build(cfg.scene)
    p = jax.tree_util.tree_map(jnp.asarray, cfg.params)
    warm = simulate(cfg, None, progress=False, duration=0.3)
    s0 = dem.reallocate(warm.state, p, factor=1.5)   # slack: gradients cannot replay an overflow per member
    d = cfg.scene.diameter
    rng = np.random.default_rng(1)
    members = [s0] + [s0.set(pos=s0.pos + jnp.asarray(rng.normal(scale=1e-7 * d, size=s0.pos.shape)))
                      for _ in range(a.members - 1)]
    batch = dem.stack(members)
    out = {"scene": "demo (300 spheres), float64, state after 0.3 s of vibration", "horizon": []}
    if not a.horizons and os.path.exists(a.json):
        with open(a.json) as fh:
            out = json.load(fh)
    for n in a.horizons:
        t = time.perf_counter()
        ens = ensemble_sensitivity(dem, batch, p, ("amplitude",), "etk", n)
        wall = time.perf_counter() - t
        g = ens["samples"]["amplitude"]
        val = _compiled(dem, "etk", n, _default_chunk(n), ("amplitude",), "value")
        a0 = p.amplitude
        h = 1e-7 * float(a0)
        fd = (float(val({"amplitude": a0 + h}, s0, p)[0]) - float(val({"amplitude": a0 - h}, s0, p)[0])) / (2 * h)
        row = {"steps": n, "cycles": n * float(p.dt) * float(p.frequency), "mean": float(g.mean()),
               "std": float(g.std(ddof=1)), "median_abs": float(np.median(np.abs(g))),
               "cv": float(g.std(ddof=1) / abs(g.mean())), "fd_member0": fd, "grad_member0": float(g[0]),
               "fd_rel_err": abs(float(g[0]) / fd - 1), "wall_s": wall, "errors": int(np.max(ens["errors"]))}
        print(json.dumps(row), flush=True)
        out["horizon"].append(row)

    if a.long > 0:
        # 2. ensemble estimator from states spaced along the trajectory, against long-run slopes
        spacing = 2.0 / float(p.frequency)          # 2 cycles apart
        states, s = [], s0
        for _ in range(a.members):
            s = simulate(cfg, None, state=s, t0=0.0, progress=False, duration=spacing, dem=dem).state
            states.append(s)
        n_short = 1000
        from vigs_jax.dem.state import Capacities

        caps = [dem.capacities(x) for x in states]
        top = Capacities(*(None if c[0] is None else int(1.5 * max(c)) for c in zip(*caps)))
        states = [dem.resize(x, p, top) for x in states]
        ens = ensemble_sensitivity(dem, dem.stack(states), p, ("amplitude",), "etk", n_short)
        from vigs_jax.sweep import load_sweep, run_sweep

        amp = float(p.amplitude)
        sw = load_sweep({"base": "demo", "overrides": {"time": {"duration": a.long}, "precision": "float32"},
                         "grid": {"vibration.amplitude": [0.95 * amp, amp, 1.05 * amp]},
                         "window_from": 0.5, "store_particles": False})
        path = "/tmp/sensitivity_long.h5"
        run_sweep(sw, path, progress=False)
        from vigs_jax.analysis.series import cycle_means
        from vigs_jax.outputs import open_sweep

        with open_sweep(path) as f:   # (S,) s, (S, cases) J
            ts, ke = f["observables/kinetic_energy/time"][()], f["observables/kinetic_energy/value"][()]
        means, errs = [], []
        for c in range(3):
            _, cm = cycle_means(ts, ke[:, c], float(p.frequency), 0.5)
            means.append(cm.mean())
            errs.append(cm.std(ddof=1) / np.sqrt(len(cm)))
        slope = (means[2] - means[0]) / (0.1 * amp)
        slope_err = np.hypot(errs[2], errs[0]) / (0.1 * amp)
        out["long_time"] = {"ensemble_steps": n_short, "ensemble_members": a.members,
                            "ensemble_mean": ens["mean"]["amplitude"], "ensemble_stderr": ens["stderr"]["amplitude"],
                            "ensemble_samples": [float(x) for x in ens["samples"]["amplitude"]],
                            "long_run_s": a.long, "long_run_means_J": [float(m) for m in means],
                            "long_run_stderr_J": [float(e) for e in errs],
                            "fd_slope": float(slope), "fd_slope_stderr": float(slope_err)}
        print(json.dumps(out["long_time"]), flush=True)
    os.makedirs(os.path.dirname(a.json) or ".", exist_ok=True)
    with open(a.json, "w") as fh:
        json.dump(out, fh, indent=1)
    return 0


if __name__ == "__main__":
    sys.exit(main())
