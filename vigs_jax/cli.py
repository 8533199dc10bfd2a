"""Command line: ``vigs run | sweep | pack | validate | info | summary | analyze``.

Precision is chosen here, once, from the config before any array is made.
"""
from __future__ import annotations

import argparse
import os
import sys
from pathlib import Path

from .cli_read import cmd_analyze, cmd_info, cmd_summary


def _load(args):
    from . import config

    over = {}
    if getattr(args, "duration", None) is not None:
        over["time"] = {"duration": args.duration}
    if getattr(args, "precision", None):
        over["precision"] = args.precision
    if getattr(args, "packing", None):
        over["initial"] = {"packing": args.packing}
    return config.load(args.config, over or None, preset=getattr(args, "preset", None))


def _out_path(args, cfg_name: str, suffix: str) -> Path:
    from .preflight import check_free, check_writable

    out = Path(args.output) if args.output else Path.cwd() / (Path(cfg_name).stem + suffix)
    if out.is_dir():
        out = out / (Path(cfg_name).stem + suffix)
    if out.exists() and not args.force:
        raise SystemExit(f"vigs: {out} exists; pass --force to overwrite or -o to choose another path")
    check_writable(out)
    check_free(out)
    return out


def cmd_run(args) -> int:
    from ._platform import set_precision

    if args.restart:
        given = [name for name, v in (("CONFIG", args.config), ("--output", args.output),
                                      ("--precision", args.precision), ("--packing", args.packing),
                                      ("--preset", args.preset), ("--force", args.force)) if v]
        if given:  # the stored config and the file itself are used: these would be silently ignored
            raise SystemExit(f"vigs: --restart continues {args.restart} with its stored config in place; "
                             f"{', '.join(given)} cannot be combined with it (only --duration, the new end time)")
        from . import config, io
        from .preflight import check_free
        from .run import check_span
        try:  # validated first: a file that cannot be restarted is one line, not a traceback
            with io.open_run(args.restart, checkpoint=True) as run:
                t_ck, yaml_text = run.checkpoint_time, run.f["vigs_jax"].attrs["config"]
            check_free(args.restart)
            if not os.access(args.restart, os.W_OK):
                raise ValueError(f"{args.restart}: run file is not writable (restart appends to it)")
        except ValueError as e:
            raise SystemExit(f"vigs: {e}") from None
        cfg = config.from_yaml_text(yaml_text, f"{args.restart}: stored config")
        end = cfg.run.duration if args.duration is None else args.duration
        check_span(end, t_ck, cfg.steps_per_series() * cfg.series_per_snapshot() * cfg.time.dt,
                   "--duration (restart target)" if args.duration is not None else
                   "time.duration (stored; pass --duration, the new end time)")
        set_precision(cfg.scene.dtype)
        from .run import restart
        print(f"vigs: restart of {args.restart} from t = {t_ck:g} s to {end:g} s", file=sys.stderr)
        res = restart(args.restart, duration=end, progress=not args.quiet)
    else:
        if args.config is None:
            args.config = "demo"
        cfg = _load(args)
        from .run import check_span
        check_span(cfg.run.duration, 0.0, cfg.steps_per_series() * cfg.series_per_snapshot() * cfg.time.dt)
        from .config.checks import check_insertion
        from .preflight import check_packing
        check_insertion(cfg)
        check_packing(cfg)
        out = _out_path(args, args.config, ".h5")
        set_precision(cfg.scene.dtype)
        from .run import simulate
        print(f"vigs: {cfg.scene.n_particles} spheres, {cfg.run.duration} s of vibration -> {out}", file=sys.stderr)
        note = unresolved_note(cfg)
        if note:
            print(f"vigs: note: {note}", file=sys.stderr)
        res = simulate(cfg, out, progress=not args.quiet)
    print(f"vigs: done, t = {res.t:.4f} s in {res.wall_seconds:.1f} s wall "
          f"({res.replays} list re-allocations) -> {res.path}", file=sys.stderr)
    return 0


def cmd_sweep(args) -> int:
    from ._platform import set_precision, use_every_core

    use_every_core()  # CPU: a device per core, so that the cases' shards run in parallel
    import jax

    from .sweep import load_sweep, run_sweep

    sw = load_sweep(args.sweep)
    out = _out_path(args, args.sweep, ".h5")
    set_precision(sw.configs[0].scene.dtype)
    lead = jax.process_index() == 0
    if lead:
        print(f"vigs: sweep of {sw.n_cases} cases over {', '.join(sw.keys)} in batches of {sw.batch_size}+ on "
              f"{jax.device_count()} device(s), {jax.process_count()} process(es) -> {out}", file=sys.stderr)
    res = run_sweep(sw, out, progress=lead and not args.quiet)
    if lead:
        bad = [s for s in res["status"] if s != "done"]
        print(f"vigs: {sw.n_cases - len(bad)} of {sw.n_cases} cases done -> {out} and "
              f"{Path(out).with_suffix('.csv')}", file=sys.stderr)
        for c, s in enumerate(res["status"]):
            if s != "done":
                print(f"vigs: case {c}: {s}", file=sys.stderr)
    return 0 if all(s == "done" for s in res["status"]) else 3


def cmd_pack(args) -> int:
    from ._platform import set_precision
    from .config.checks import check_insertion

    cfg = _load(args)
    import dataclasses

    sec = cfg.sections  # pack always inserts, whatever initial.packing says
    check_insertion(dataclasses.replace(sec, initial=dataclasses.replace(sec.initial, packing=None)))
    out = _out_path(args, args.config, "_packing.npz")
    set_precision(cfg.scene.dtype)
    import jax
    import jax.numpy as jnp

    from . import io
    from .dem.geometry import random_insertion
    from .dem.model import build
    from .packing import insertion_floor, settle

    dem = build(cfg.scene)
    params = jax.tree_util.tree_map(jnp.asarray, cfg.params)
    sc = cfg.scene
    pos = random_insertion(sc.n_particles, sc.radius, sc.cyl_radius, insertion_floor(sc),
                           cfg.run.fill_fraction, cfg.run.seed)
    state, info = settle(cfg, dem, params, dem.init_state(pos, params), progress=not args.quiet)
    try:
        io.save_packing(out, state.pos, cfg.to_yaml(), info)
    except OSError as e:
        from .errors import OutputError
        raise OutputError(f"{out}: writing the packing failed ({e.strerror or e}); nothing was written") from None
    print(f"vigs: settled packing ({info['time']:.3f} s, E_TK/N = {info['ke_per_particle']:.2e} J) -> {out}",
          file=sys.stderr)
    return 0


def cmd_validate(args) -> int:
    from .config import collision_time_limit
    from .config.checks import check_insertion
    from .dem.rebound import layer_line
    cfg = _load(args)
    check_insertion(cfg)
    tc, v = collision_time_limit(cfg)
    print(f"{args.config}: ok — {cfg.scene.n_particles} spheres, dt = {float(cfg.params.dt):g} s = t_c/{tc / float(cfg.params.dt):.1f} "
          f"(t_c = {tc:.3g} s at {v:.3g} m/s)")
    fl = cfg.scene.fluid
    if fl is not None:
        dt_f = float(cfg.params.dt) * fl.coupling_interval
        warm = ", each from the last step's correction" if fl.ib_solver_warm_start else ""
        ib_text = (f"IB '{fl.ib_forcing}' ({fl.ib_solver_iterations} PCG iterations{warm})" if fl.ib_forcing == "implicit"
                   else f"IB '{fl.ib_forcing}', {fl.ib_iterations} pass(es)")
        adv = (f"up to {fl.advection_substeps} advective sub-steps at CFL {fl.advection_cfl:g} each"
               if fl.advection_cfl > 0 else f"{fl.advection_substeps} advective sub-step(s)")
        if fl.model == "unresolved":
            print(f"  immersed, unresolved (volume-averaged, model A): grid {'x'.join(map(str, fl.shape))} cells of "
                  f"{fl.dx:g} m ({fl.dx / cfg.scene.diameter:.3g} d), dt_f = {dt_f:g} s ({fl.coupling_interval} DEM "
                  f"steps), drag '{fl.drag}', CFL guard {fl.max_cfl:g}")
            note = unresolved_note(cfg)
            if note:
                print(f"  note: {note}")
        else:
            print(f"  immersed: grid {'x'.join(map(str, fl.shape))} cells of {fl.dx:g} m (d/{cfg.fluid.cells_per_diameter}), "
                  f"dt_f = {dt_f:g} s ({fl.coupling_interval} DEM steps), {ib_text}, {adv}, "
                  f"CFL guard {fl.max_cfl:g} per sub-step")
        if fl.layer == "porous":
            print(f"  layer as a porous slab: porosity {fl.layer_porosity:.3f}, Ergun D = {fl.layer_darcy:.3g} 1/m^2, "
                  f"F = {fl.layer_forch:.3g} 1/m (fluid/porous.py)")
    print(layer_line(cfg) or "  no vibrating layer")
    return 0


def unresolved_note(cfg) -> str | None:
    """The unresolved tier's closure-range line for ``cfg`` (None: dry, resolved, or in range)."""
    import math

    fl = cfg.scene.fluid
    if fl is None or fl.model != "unresolved":
        return None
    from .fluid.drag import range_note

    speed = 2.0 * math.pi * float(cfg.params.frequency) * float(cfg.params.amplitude)
    return range_note(fl.drag, cfg.scene.diameter, float(cfg.params.viscosity), speed)


def cmd_natconv(args) -> int:
    from . import natconv
    from ._platform import set_precision

    over = {}
    if args.dx is not None:  # 0 is a value (refused by the config check), not "not given"
        over["grid"] = {"dx": args.dx}
    cfg = natconv.load(args.config, over)
    out = _out_path(args, args.config, ".h5")
    set_precision(cfg.precision)
    nums = natconv.numbers(cfg)
    print(f"vigs: natural convection, Ra = {nums['Ra']:.3g}, Pr = {nums['Pr']:.3g} (Stokes flow), "
          f"dx = {cfg.grid.dx:g} m -> {out}", file=sys.stderr)
    res = natconv.run(cfg, out, progress=not args.quiet)
    print(f"vigs: {res['status']} after {res['time_s']:.4g} s ({res['steps']} steps, {res['wall_s']:.1f} s wall); "
          f"residuals r_T = {res['residual_T']:.2e}, r_u = {res['residual_u']:.2e}", file=sys.stderr)
    d = cfg.analysis.diameter
    for side, c in natconv.convection(res).items():
        if c is not None:
            print(f"vigs: {side} roll centre H_y = {c['H_y'] / d:.2f} d above the heated lid, R_xz = "
                  f"{c['R_xz'] / d:.2f} d, A = {c['A']:.3e} 1/s", file=sys.stderr)
    return 0 if res["steady"] else 3


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(
        prog="vigs", description="Vibration-driven granular beds in JAX.",
        epilog="Compiled programs are kept in jax's persistent compilation cache (default "
               "~/.cache/vigs_jax/xla, about 4 MB per scene), so a second run of a scene skips its "
               "compiles: VIGS_COMPILE_CACHE=off turns it off, VIGS_COMPILE_CACHE=DIR moves it.")
    sub = ap.add_subparsers(dest="cmd")
    r = sub.add_parser("run", help="settle a bed and vibrate it, writing an HDF5 file",
                       epilog="Compiled programs are cached on disk (VIGS_COMPILE_CACHE: unset = "
                              "~/.cache/vigs_jax/xla, 'off' = no cache, or a folder).")
    r.add_argument("config", nargs="?", default=None, help="YAML file or bundled name (default: demo)")
    r.add_argument("-o", "--output", help="output file or folder (default: ./<config>.h5)")
    r.add_argument("--duration", type=float, help="override time.duration [s]")
    r.add_argument("--precision", choices=("float32", "float64"))
    r.add_argument("--packing", help="reuse a settled packing (.npz or run file)")
    r.add_argument("--preset", help="accuracy preset: fast | balanced | paper | accurate | unresolved "
                                    "(docs/speed_accuracy.md; unresolved: the volume-averaged CFD-DEM tier on an "
                                    "immersed scene, docs/unresolved.md). "
                                    "Dry scenes: the first four at the noise floor of the finest setting. Immersed scenes: "
                                    "none is converged in the fluid step (the layer's pumping changes 3.5x from "
                                    "dt_f = 1.5e-4 to 5e-5 s at d/8, docs/coupling_factors.md); fast and balanced "
                                    "measured 85 %% and 69 %% below the E_TK of the finest reference (d/10, 5 DEM "
                                    "steps per fluid step)")
    r.add_argument("--restart", metavar="RUN.h5", help="continue a run from its checkpoint")
    r.add_argument("--force", action="store_true", help="overwrite an existing output file")
    r.add_argument("-q", "--quiet", action="store_true", help="no progress bar")
    r.set_defaults(fn=cmd_run)
    w = sub.add_parser("sweep", help="run a grid of cases as one vmapped, sharded computation (HDF5 + CSV)")
    w.add_argument("sweep", help="sweep YAML (base config + grid of swept keys)")
    w.add_argument("-o", "--output", help="output .h5 (default ./<sweep>.h5; the CSV goes next to it)")
    w.add_argument("--force", action="store_true", help="overwrite an existing output file")
    w.add_argument("-q", "--quiet", action="store_true")
    w.add_argument("--coordinator", help="multi-host: HOST:PORT of process 0 (jax.distributed.initialize)")
    w.add_argument("--num-processes", type=int, default=1, help="multi-host: number of processes")
    w.add_argument("--process-id", type=int, default=0, help="multi-host: this process's rank")
    w.set_defaults(fn=cmd_sweep)
    p = sub.add_parser("pack", help="make and save a settled packing")
    p.add_argument("config", nargs="?", default="demo")
    p.add_argument("-o", "--output")
    p.add_argument("--force", action="store_true")
    p.add_argument("-q", "--quiet", action="store_true")
    p.set_defaults(fn=cmd_pack)
    v = sub.add_parser("validate", help="check a config without running it")
    v.add_argument("config")
    v.add_argument("--preset", help="accuracy preset applied on top of the config")
    v.set_defaults(fn=cmd_validate)
    n = sub.add_parser("natconv", help="Boussinesq natural convection in the cylinder to steady state (Table II)")
    n.add_argument("config", help="YAML file or bundled name (natconv_ra2.9e4, natconv_ra4.8e3)")
    n.add_argument("-o", "--output", help="output .h5 (default ./<config>.h5)")
    n.add_argument("--dx", type=float, help="override grid.dx [m]")
    n.add_argument("--force", action="store_true", help="overwrite an existing output file")
    n.add_argument("-q", "--quiet", action="store_true")
    n.set_defaults(fn=cmd_natconv)
    i = sub.add_parser("info", help="list the datasets of a run file")
    i.add_argument("file")
    i.set_defaults(fn=cmd_info)
    m = sub.add_parser("summary", help="E_TK/(m a^2 f^2) per cycle, spectral peak and bed heights (JSON)")
    m.add_argument("file")
    m.add_argument("--from", dest="t_from", type=float, help="start of the window [s] (default: last second)")
    m.add_argument("--histogram", action="store_true", help="include the height histogram")
    m.set_defaults(fn=cmd_summary)
    a = sub.add_parser("analyze", help="the paper's analyses and figures (Figs. 4-17) and a JSON of key scalars")
    a.add_argument("file")
    a.add_argument("--compare", metavar="OTHER.h5", help="a second run drawn on the same figures")
    a.add_argument("--out", default="analysis", help="output folder (default ./analysis)")
    a.add_argument("--from", dest="t_from", type=float, help="start of the window [s] (default: last 200 cycles)")
    a.add_argument("--field-cycles", type=int, default=40, help="cycles of VWGI fields (default 40)")
    a.add_argument("--voronoi-directions", type=int, default=512,
                   help="rays per Voronoi cell of the default ray-cast estimator (default 512)")
    a.add_argument("--voronoi-cells", type=float, default=None,
                   help="use the lattice Voronoi estimator with this many cells per d instead (e.g. 6)")
    a.add_argument("--c-crit", type=float, default=0.1,
                   help="critical time-averaged volume fraction (VWGI, Eq. 14) of the bed mask (default 0.1)")
    a.add_argument("-q", "--quiet", action="store_true")
    a.set_defaults(fn=cmd_analyze)
    args = ap.parse_args(argv)
    if not getattr(args, "fn", None):
        ap.print_help()
        return 2
    if args.cmd == "sweep":  # multi-host options that would be ignored or fail inside jax
        if args.num_processes < 1:
            raise SystemExit(f"vigs: --num-processes = {args.num_processes} must be >= 1")
        if not 0 <= args.process_id < args.num_processes:
            raise SystemExit(f"vigs: --process-id = {args.process_id} must be in 0..{args.num_processes - 1} "
                             f"(--num-processes = {args.num_processes})")
        if args.num_processes > 1 and not args.coordinator:
            raise SystemExit(f"vigs: --num-processes = {args.num_processes} needs --coordinator HOST:PORT")
    if args.cmd == "sweep" and (args.num_processes > 1 or args.coordinator):
        # before anything touches a jax backend (importing the DEM does): every
        # process joins one global device mesh
        import jax

        jax.distributed.initialize(args.coordinator, num_processes=args.num_processes, process_id=args.process_id)
    from .config import ConfigError
    from .errors import OutputError, SimulationError
    from .outputs.lock import FileBusy

    guarded = args.cmd in ("run", "sweep", "pack", "natconv")
    if guarded:
        from .outputs import signals

        signals.install()  # SIGINT / SIGTERM: an exception between writes, never inside one
    try:
        code = args.fn(args)
        if guarded and argv is None:  # done, files closed: a late signal ends teardown quietly
            signals.finished()
        return code
    except ConfigError as e:
        print(f"vigs: config error: {e}", file=sys.stderr)
        return 2
    except SimulationError as e:
        print(f"vigs: {e}", file=sys.stderr)
        return 3
    except FileBusy as e:  # a live run holds the file (raced past the check before the compile)
        print(f"vigs: {e}", file=sys.stderr)
        return 1
    except OutputError as e:  # a full disk, a file-size limit, an I/O error: the file is rolled back
        print(f"vigs: output error: {e}", file=sys.stderr)
        if argv is None:  # HDF5 may hold a failed handle: no interpreter teardown
            _hard_exit(4)
        return 4
    except KeyboardInterrupt as e:
        if guarded:
            signals.clear()
        code = getattr(e, "exit_code", 130)
        what = "terminated (SIGTERM)" if code == 143 else "interrupted"
        print(f"\nvigs: {what}; the output file holds every complete chunk (none is left if it stopped "
              "before the first snapshot)", file=sys.stderr)
        if argv is None:  # the command line: end here, without interpreter teardown (module signals)
            _hard_exit(code)
        return code


def _hard_exit(code: int):
    """Flush and leave with ``code`` at once (files are already closed by the writers' finally
    blocks): tearing down the interpreter with XLA's threads alive can crash after a signal."""
    import os

    for s in (sys.stdout, sys.stderr):
        try:
            s.flush()
        except Exception:
            pass
    os._exit(code)


if __name__ == "__main__":
    sys.exit(main())
