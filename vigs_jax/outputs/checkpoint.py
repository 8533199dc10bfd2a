"""Generic pytree <-> HDF5 checkpoint, keyed by tree paths.

``save_state(group, state, t)`` stores every array leaf of ANY pytree (arrays,
None, tuples, NamedTuples, dicts, jax-md / flax-style dataclasses) as one dataset
named by its ``jax.tree_util.keystr`` path (``.nbr.idx``, ``.hydro.u[0]``,
``.dem.pos``), so a new State field needs no hand-kept list. Leaves are stored
bit-exactly in their own dtype; their ``weak_type`` is kept as an attribute so a
restored state traces (and promotes) exactly like the saved one.

Two things a tree's leaves do not carry are stored as JSON attributes:

- ``none_paths``: leaves that are None (``pair_roll`` without rolling friction);
  they are leaves here (``is_leaf=x is None``) so a template with an array where
  the file had None (or the reverse) still lines up path by path.
- ``static``: dataclass fields marked static (``metadata['static']`` or
  ``pytree_node=False``) whose values are plain scalars / None / tuples of them.
  These encode capacities (jax-md ``NeighborList.max_occupancy``,
  ``cell_list_capacity``) that live in the treedef, not in the leaves; the loader
  rebuilds those nodes with ``dataclasses.replace``. Non-scalar statics
  (``update_fn``, ``format``) come from the template, built for the same scene.

``load_state(group, template)`` takes a template of the same structure (the
model's ``init_state`` for the same scene) and returns ``(state, t)`` with every
leaf and every scalar static field from the file; leaf shapes come from the file
(list capacities grow during a run). A path set that differs from the
template's raises ValueError naming the paths.
"""
from __future__ import annotations

import dataclasses
import json

import numpy as np

KIND = "vigs_jax-pytree"
PYTREE_VERSION = 1
_SCALARS = (bool, int, float, str, type(None))


def _is_none(x):
    return x is None


def _dsname(key: str) -> str:
    # keystr never contains '/' for attribute/sequence keys; dict keys might
    return (key or "<root>").replace("/", "%2F")


def _is_static(f) -> bool:
    return bool(f.metadata.get("static")) or f.metadata.get("pytree_node", True) is False


def _plain(v):
    """v as a JSON-able scalar/tuple, or raise TypeError (not a restorable static)."""
    if isinstance(v, np.generic):
        v = v.item()
    if isinstance(v, _SCALARS):
        return v
    if isinstance(v, tuple) and all(isinstance(x, _SCALARS + (np.generic,)) for x in v):
        return {"tuple": [x.item() if isinstance(x, np.generic) else x for x in v]}
    raise TypeError


def _statics(node, prefix: str, out: dict) -> None:
    """Collect {dotted path: plain value} of the static scalar dataclass fields under node."""
    if dataclasses.is_dataclass(node) and not isinstance(node, type):
        for f in dataclasses.fields(node):
            v, p = getattr(node, f.name), f"{prefix}.{f.name}"
            if _is_static(f):
                try:
                    out[p] = _plain(v)
                except TypeError:
                    pass  # a function / enum: the template's value is used
            else:
                _statics(v, p, out)
    elif isinstance(node, (tuple, list)):
        for i, c in enumerate(node):
            _statics(c, f"{prefix}[{i}]", out)
    elif isinstance(node, dict):
        for k, c in node.items():
            _statics(c, f"{prefix}[{k!r}]", out)


def _with_statics(node, prefix: str, st: dict):
    """node with the static fields in st replaced (rebuilding the nodes above them)."""
    if dataclasses.is_dataclass(node) and not isinstance(node, type):
        changes = {}
        for f in dataclasses.fields(node):
            v, p = getattr(node, f.name), f"{prefix}.{f.name}"
            if _is_static(f):
                if p in st:
                    s = st[p]
                    changes[f.name] = tuple(s["tuple"]) if isinstance(s, dict) else s
            else:
                nv = _with_statics(v, p, st)
                if nv is not v:
                    changes[f.name] = nv
        return dataclasses.replace(node, **changes) if changes else node
    if isinstance(node, (tuple, list)):
        new = [_with_statics(c, f"{prefix}[{i}]", st) for i, c in enumerate(node)]
        if all(a is b for a, b in zip(new, node)):
            return node
        return type(node)(*new) if hasattr(node, "_fields") else type(node)(new)
    if isinstance(node, dict):
        new = {k: _with_statics(c, f"{prefix}[{k!r}]", st) for k, c in node.items()}
        return node if all(new[k] is node[k] for k in node) else type(node)(new)
    return node


def save_state(group, state, t: float) -> None:
    """Write every leaf of the pytree ``state`` (time t [s]) into the empty h5py ``group``."""
    import jax

    leaves, treedef = jax.tree_util.tree_flatten_with_path(state, is_leaf=_is_none)
    nones, paths = [], []
    for path, leaf in leaves:
        key = jax.tree_util.keystr(path)
        paths.append(key)
        if leaf is None:
            nones.append(key)
            continue
        pyscalar = isinstance(leaf, (bool, int, float, complex))
        ds = group.create_dataset(_dsname(key), data=np.asarray(leaf))
        ds.attrs["path"] = key
        ds.attrs["weak_type"] = bool(getattr(leaf, "weak_type", False))
        ds.attrs["python_scalar"] = pyscalar
    st = {}
    _statics(state, "", st)
    group.attrs.update(kind=KIND, pytree_version=PYTREE_VERSION, time=float(t), paths=json.dumps(paths),
                       none_paths=json.dumps(nones), static=json.dumps(st),
                       treedef=str(treedef)[:2000])  # for a human reading the file only (attrs share 64 KiB)


def _restore_leaf(ds, tmpl):
    import jax.numpy as jnp

    a = ds[()]
    if ds.attrs.get("python_scalar", False):
        return type(tmpl)(a.item()) if isinstance(tmpl, (bool, int, float, complex)) else a.item()
    x = jnp.asarray(a)
    if ds.attrs.get("weak_type", False):
        try:  # no public API makes a weakly typed array; this private one is stable since 2020
            from jax._src.lax.lax import _convert_element_type
            x = _convert_element_type(x, x.dtype, weak_type=True)
        except Exception:  # pragma: no cover - a jax without it: strong type, same values
            pass
    return x


def load_state(group, template):
    """(state, t): the pytree saved in ``group``, on the structure of ``template``.

    Every leaf comes from the file (its shape and dtype too); None leaves and scalar
    static dataclass fields (capacities) are restored; functions and other
    non-scalar statics are the template's.
    """
    import jax

    name = getattr(group, "name", "checkpoint")
    if group.attrs.get("kind") != KIND:
        raise ValueError(f"{getattr(group.file, 'filename', '?')}: {name} is not a pytree checkpoint "
                         f"(kind {group.attrs.get('kind')!r}, need {KIND!r})")
    saved = json.loads(group.attrs["paths"])
    nones = set(json.loads(group.attrs["none_paths"]))
    leaves, treedef = jax.tree_util.tree_flatten_with_path(template, is_leaf=_is_none)
    keys = [jax.tree_util.keystr(p) for p, _ in leaves]
    # a None leaf the file predates (a field added since, unused by this model: e.g. Hydro.phi_ib
    # without a warm start) is restored as None, so older run files still restart
    absent = {k for k, (_, leaf) in zip(keys, leaves) if leaf is None and k not in saved}
    nones |= absent
    if [k for k in keys if k not in absent] != saved:
        missing = [k for k in keys if k not in saved and k not in absent]
        extra = [k for k in saved if k not in keys]
        raise ValueError(f"{group.file.filename}: checkpoint {name} does not match the model's state: "
                         f"paths missing from the file {missing or 'none'}, in the file only {extra or 'none'}"
                         + ("" if missing or extra else " (same paths, different order)"))
    new = [None if k in nones else _restore_leaf(group[_dsname(k)], leaf) for k, (_, leaf) in zip(keys, leaves)]
    state = jax.tree_util.tree_unflatten(treedef, new)
    state = _with_statics(state, "", json.loads(group.attrs["static"]))
    return state, float(group.attrs["time"])


__all__ = ["load_state", "save_state"]
