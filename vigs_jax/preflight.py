"""Checks the command line makes before any compile (docs/reliability.md).

Each raises ``SystemExit`` with one line naming the file: the output's folder,
a live writer holding the output, and a saved packing that must match the scene.
(Config values and whether the spheres fit are the config's own checks,
config/checks.py.)
"""
from __future__ import annotations

import os
from pathlib import Path


def check_free(path) -> None:
    """Before any compile: no live run holds ``path`` (its writer's lock, outputs/lock.py)."""
    from .outputs import lock

    try:
        lock.check_free(path)
    except lock.FileBusy as e:
        raise SystemExit(f"vigs: {e}") from None


def check_writable(out: Path) -> None:
    """Before any compile: the output's folder exists and can be written (SystemExit naming it)."""
    parent = out.parent if str(out.parent) else Path(".")
    if not parent.exists():
        raise SystemExit(f"vigs: output folder {parent} does not exist (create it, or choose another -o)")
    if not parent.is_dir():
        raise SystemExit(f"vigs: output folder {parent} is not a folder")
    if not os.access(parent, os.W_OK | os.X_OK):
        raise SystemExit(f"vigs: output folder {parent} is not writable (choose another -o)")
    if out.exists() and (out.is_dir() or not os.access(out, os.W_OK)):
        raise SystemExit(f"vigs: output file {out} is not writable")


def check_packing(cfg) -> None:
    """Before any compile: initial.packing (or --packing) opens and holds scene.particles.count
    spheres inside the container (SystemExit naming the file)."""
    import numpy as np

    from . import io

    p = cfg.run.packing
    if not p:
        return
    try:
        pos = np.asarray(io.load_packing(p))
    except ValueError as e:
        raise SystemExit(f"vigs: --packing / initial.packing: {e}") from None
    sc = cfg.scene
    if pos.ndim != 2 or pos.shape[1] != 3:
        raise SystemExit(f"vigs: {p}: a packing holds positions (N, 3), this file has shape {pos.shape}")
    if pos.shape[0] != sc.n_particles:
        raise SystemExit(f"vigs: {p}: packing holds {pos.shape[0]} spheres, scene.particles.count is "
                         f"{sc.n_particles} (make it with `vigs pack` for this scene)")
    r_xz = np.hypot(pos[:, 0], pos[:, 2]).max() if len(pos) else 0.0
    if (not np.all(np.isfinite(pos)) or r_xz > sc.cyl_radius or pos[:, 1].min() < 0
            or pos[:, 1].max() > sc.cyl_height):
        raise SystemExit(f"vigs: {p}: packing does not lie inside this scene's container (radius "
                         f"{sc.cyl_radius:g} m, height {sc.cyl_height:g} m): made for another scene")
