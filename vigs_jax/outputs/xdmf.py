"""XDMF index of the fluid fields of a run file, for ParaView / VisIt.

Design: a temporal collection whose entries are APPENDED, one per field snapshot.
The file always ends with a fixed closing tail (``_TAIL``); appending snapshot k
truncates that tail and writes entry k plus the tail in one ``write`` (a few
hundred bytes), so the cost per snapshot is O(1) instead of rewriting the whole
XML (O(F) per snapshot, O(F^2) per run), and the index is a complete document
after every append, on any exit.

Each entry is a HyperSlab into the growing dataset ``/fields/<q>/value`` of shape
(F, nz, ny, nx[, 3]): start (k, 0, 0, 0[, 0]), count (1, nz, ny, nx[, 3]), and a
source DataItem declared with k + 1 rows, the dataset's shape when the entry was
written; rows never change once written, so that declared source always holds
the slab, and the last entry's source equals the dataset's shape. A restart that
drops rows (``truncate_after``) rewrites the index once from the file.
"""
from __future__ import annotations

import os

import numpy as np

from .schema import FIELDS

_HEAD = ('<?xml version="1.0" ?>\n<Xdmf Version="3.0"><Domain>'
         '<Grid Name="fluid" GridType="Collection" CollectionType="Temporal">\n')
_TAIL = "</Grid></Domain></Xdmf>\n"


def xdmf_path(h5_path) -> str:
    return os.path.splitext(str(h5_path))[0] + ".xdmf"


def _entry(f, h5name: str, k: int) -> str:
    g = f["vigs_jax/static/grid"]
    nx, ny, nz = (int(v) for v in g.attrs["shape"])
    dx = float(g.attrs["dx"])
    ox, oy, oz = (float(v) + 0.5 * dx for v in g.attrs["origin"])  # cell centres
    t = float(f["fields/velocity/time"][k])
    out = [f'<Grid Name="t{k}" GridType="Uniform"><Time Value="{t:.9g}"/>'
           # XDMF lists dimensions, origin and spacing slowest axis first: (z, y, x)
           f'<Topology TopologyType="3DCoRectMesh" Dimensions="{nz} {ny} {nx}"/>'
           f'<Geometry GeometryType="ORIGIN_DXDYDZ"><DataItem Dimensions="3" Format="XML">{oz} {oy} {ox}</DataItem>'
           f'<DataItem Dimensions="3" Format="XML">{dx} {dx} {dx}</DataItem></Geometry>']
    for name in FIELDS:
        ds = f[f"fields/{name}/value"]
        tail = tuple(ds.shape[1:])
        kind = "Vector" if len(tail) == 4 else "Scalar"
        rank = 1 + len(tail)
        prec = 8 if ds.dtype == np.float64 else 4
        dims = " ".join(map(str, tail))
        slab = " ".join([str(k)] + ["0"] * len(tail)) + " " + " ".join(["1"] * rank) + " 1 " + dims
        out.append(f'<Attribute Name="{name}" AttributeType="{kind}" Center="Node">'
                   f'<DataItem ItemType="HyperSlab" Dimensions="{dims}" Type="HyperSlab">'
                   f'<DataItem Dimensions="3 {rank}" Format="XML">{slab}</DataItem>'
                   f'<DataItem Dimensions="{k + 1} {dims}" NumberType="Float" Precision="{prec}" Format="HDF">'
                   f'{h5name}:/fields/{name}/value</DataItem></DataItem></Attribute>')
    return "".join(out) + "</Grid>\n"


def write_xdmf(path, f) -> str:
    """(Re)write PATH.xdmf from every field snapshot in the open run file ``f``."""
    out = xdmf_path(path)
    h5 = os.path.basename(str(path))
    n = f["fields/velocity/time"].shape[0]
    text = _HEAD + "".join(_entry(f, h5, k) for k in range(n)) + _TAIL
    tmp = out + ".tmp"
    with open(tmp, "w") as fh:
        fh.write(text)
    os.replace(tmp, out)  # atomic: a Ctrl-C never leaves a half-written index
    return out


def append_xdmf(path, f, check: bool = True) -> str:
    """Add the last field snapshot of ``f`` to PATH.xdmf (O(1)); rewrites it if it is
    missing, has no closing tail, or (``check``: counted, O(F) read, done by the
    writer once per opening) does not hold exactly the snapshots before the last."""
    out = xdmf_path(path)
    k = f["fields/velocity/time"].shape[0] - 1
    tail = _TAIL.encode()
    try:
        with open(out, "r+b") as fh:
            fh.seek(-len(tail), os.SEEK_END)
            if fh.read() != tail:
                raise ValueError
            fh.seek(0)
            if check and fh.read().count(b'<Grid Name="t') != k:
                raise ValueError
            fh.seek(-len(tail), os.SEEK_END)
            fh.truncate()
            fh.write(_entry(f, os.path.basename(str(path)), k).encode() + tail)  # one write
    except (OSError, ValueError):
        return write_xdmf(path, f)
    return out
