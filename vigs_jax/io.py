"""Compatibility module: the output layer lives in :mod:`vigs_jax.outputs` (layout,
schema, writers, checkpoint, the ``open_run`` reader). This keeps ``vigs_jax.io``
imports working and holds the packing files (.npz from ``vigs pack``)."""
from __future__ import annotations

import numpy as np

from .outputs import (FORMAT, VERSION, RunFile, RunWriter, load_checkpoint, load_state, open_run,  # noqa: F401
                      read_config_yaml, read_fields, save_state, truncate_after, write_xdmf)


def load_packing(path) -> np.ndarray:
    """Settled positions (N, 3) [m] from a packing file (.npz from `vigs pack`) or a run file."""
    import os
    import zipfile

    p = str(path)
    if p.endswith(".npz"):
        if not os.path.isfile(p):
            raise ValueError(f"{p}: no such packing file")
        try:
            with np.load(p, allow_pickle=False) as z:
                pos = z["position"] if "position" in z else None
        except (OSError, EOFError, ValueError, zipfile.BadZipFile) as e:
            raise ValueError(f"{p}: not a readable .npz packing file ({str(e).splitlines()[0][:80]})") from None
        if pos is None:
            raise ValueError(f"{p}: not a vigs packing file (no 'position' array; made by `vigs pack`)")
        return pos
    with open_run(p) as run:
        pos = run.static.get("initial_position")
    if pos is None:
        raise ValueError(f"{p}: run file has no /vigs_jax/initial/position (settling did not finish)")
    return pos


def save_packing(path, pos, cfg_yaml: str, settle_info: dict) -> None:
    """A packing file: position (N, 3) [m], the config YAML and the settling info.

    Written to a side file and renamed into place: a full disk leaves no partial file
    (the OSError propagates; the CLI reports it as an output error)."""
    import os

    p = str(path)
    if not p.endswith(".npz"):  # what np.savez(path) did
        p += ".npz"
    tmp = p + ".part"
    try:
        with open(tmp, "wb") as fh:
            np.savez(fh, position=np.asarray(pos), config=cfg_yaml,
                     **{k: np.asarray(v) for k, v in settle_info.items()})
        os.replace(tmp, p)
    except BaseException:
        try:
            os.remove(tmp)
        except OSError:
            pass
        raise
