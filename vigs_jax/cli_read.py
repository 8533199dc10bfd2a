"""The reading subcommands of ``vigs``: ``info``, ``summary``, ``analyze``.

Each validates its files first (one line naming the file and what is missing) and
reads through :func:`vigs_jax.outputs.live.read_live`, so a file that a live run is
writing can be read: a read that meets one of its writes is retried.
"""
from __future__ import annotations

import sys


def cmd_info(args) -> int:
    from .outputs.live import read_live

    try:  # a running file can be read; a read that meets the writer's flush is retried
        lines = read_live(lambda: _info_lines(args.file), args.file)
    except ValueError as e:
        raise SystemExit(f"vigs: {e}") from None
    print("\n".join(lines))
    return 0


def _info_lines(path) -> list:
    import h5py

    from .outputs import RunFile, h5, schema

    out = []
    # run, sweep or natural-convection file, validated first (ValueError)
    with h5.open_checked(path, (schema.FORMAT, schema.SWEEP_FORMAT, schema.NATCONV_FORMAT), schema.VERSION,
                         "vigs_jax output file") as f:
        m = f["vigs_jax"].attrs
        line = f"{path}: format {m.get('format')} version {m.get('version')} (vigs_jax {m.get('package_version')})"
        if m.get("format") == schema.FORMAT and "particles/spheres/position" in f:
            run = RunFile(f)
            line += f", {run.n_snapshots} snapshots, checkpoint at t = {run.checkpoint_time} s"
        out.append(line)

        def show(name, obj):  # the checkpoint's leaves are internal: summarised by its time above
            if isinstance(obj, h5py.Dataset) and not name.startswith("vigs_jax/checkpoint"):
                out.append(f"  /{name:<44} {str(obj.shape):<18} {obj.dtype}  [{obj.attrs.get('unit', '')}]")
        f.visititems(show)
    return out


def cmd_summary(args) -> int:
    import json

    from .analysis import summarize_run

    from .outputs.live import read_live

    try:
        s = read_live(lambda: summarize_run(args.file, t_from=args.t_from), args.file)
    except ValueError as e:
        raise SystemExit(f"vigs: {e}") from None
    if not args.histogram:
        s.pop("height_histogram_d")
    print(json.dumps(s, indent=1))
    return 0


def cmd_analyze(args) -> int:
    import json
    import os

    from .analysis import figures
    from .analysis.report import analyze_run, key_scalars

    files = [args.file] + ([args.compare] if args.compare else [])
    from .outputs import open_run
    from .outputs.live import read_live

    for fpath in files:  # every file validated up front: a bad --compare fails before the first analysis
        if not os.path.exists(fpath):
            raise SystemExit(f"vigs: {fpath}: no such run file")
        try:  # a running file can be read (outputs/live.py): a read that meets a chunk's write is retried
            read_live(lambda: open_run(fpath, min_snapshots=2).close(), fpath)
        except ValueError as e:
            raise SystemExit(f"vigs: {e}") from None
    for key, value, ok, limit in (("--voronoi-cells", args.voronoi_cells,
                                   args.voronoi_cells is None or args.voronoi_cells >= 2, ">= 2 cells per d"),
                                  ("--voronoi-directions", args.voronoi_directions, args.voronoi_directions >= 64,
                                   ">= 64 rays per cell"),
                                  ("--field-cycles", args.field_cycles, args.field_cycles >= 1, ">= 1"),
                                  ("--c-crit", args.c_crit, 0 <= args.c_crit < 1, "in [0, 1)")):
        if not ok:
            raise SystemExit(f"vigs: {key} = {value} is out of range: must be {limit}")
    say = (lambda m: None) if args.quiet else (lambda m: print(f"vigs: {m}", file=sys.stderr))  # noqa: E731
    results = []
    for fpath in files:
        say(f"analysing {fpath}")
        try:
            results.append(analyze_run(fpath, t_from=args.t_from, field_cycles=args.field_cycles,
                                       voronoi_directions=args.voronoi_directions, c_crit=args.c_crit,
                                       voronoi_spacing_d=None if args.voronoi_cells is None else 1.0 / args.voronoi_cells))
        except ValueError as e:  # e.g. a window with no snapshots
            raise SystemExit(f"vigs: {e}")
    os.makedirs(args.out, exist_ok=True)
    paths = figures.write_all(results, args.out)
    summary = {os.path.basename(r["path"]): key_scalars(r) for r in results}
    out_json = os.path.join(args.out, "summary.json")
    tmp = out_json + ".tmp"
    with open(tmp, "w") as fh:
        json.dump(summary, fh, indent=1, default=float)
    os.replace(tmp, out_json)
    say(f"{len(paths)} figures and {out_json}")
    if not args.quiet:
        print(json.dumps(summary, indent=1, default=float))
    return 0
