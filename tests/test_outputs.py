"""Output layer: generic pytree checkpoint, schema, H5MD layout, reader checks, XDMF."""
import xml.etree.ElementTree as ET
from typing import Any, NamedTuple

import h5py
import jax
import jax.numpy as jnp
import numpy as np
import pytest

from vigs_jax import config, outputs
from vigs_jax.outputs import open_run, save_state, load_state, truncate_after
from vigs_jax.outputs.checkpoint import _statics

from helpers import dem_for, setup, tiny_config


from jax_md import dataclasses as jmd


@jmd.dataclass
class Box:
    x: Any
    cap: Any = jmd.static_field()


class Inner(NamedTuple):
    a: Any
    b: Any


def _toy():
    from jax_md import partition, space

    disp, _ = space.free()
    pos = jnp.asarray([[0.1, 0.1], [0.2, 0.15], [0.8, 0.9]])
    nfn = partition.neighbor_list(disp, 1.0, 0.3, format=partition.OrderedSparse)
    nbr = nfn.allocate(pos)
    tree = {"nbr": nbr, "inner": Inner(jnp.arange(5, dtype=jnp.int32), None),
            "u": (jnp.ones((2, 3)), jnp.zeros(4, jnp.bool_), jnp.asarray(2.0)), "none": None, "n": 3,
            "box": Box(jnp.zeros(2), 5)}
    return tree, nfn, pos


def _same_leaves(a, b):
    la = jax.tree_util.tree_flatten_with_path(a, is_leaf=lambda x: x is None)[0]
    lb = jax.tree_util.tree_flatten_with_path(b, is_leaf=lambda x: x is None)[0]
    assert [jax.tree_util.keystr(p) for p, _ in la] == [jax.tree_util.keystr(p) for p, _ in lb]
    for (p, x), (_, y) in zip(la, lb):
        if x is None:
            assert y is None, jax.tree_util.keystr(p)
            continue
        xa, ya = np.asarray(x), np.asarray(y)
        assert xa.dtype == ya.dtype and xa.shape == ya.shape and np.array_equal(xa, ya), jax.tree_util.keystr(p)
        assert getattr(x, "weak_type", False) == getattr(y, "weak_type", False), jax.tree_util.keystr(p)
    sa, sb = {}, {}
    _statics(a, "", sa)
    _statics(b, "", sb)
    assert sa == sb


def test_toy_pytree_round_trips_capacities_none_and_shapes(tmp_path):
    tree, nfn, pos = _toy()
    # grow the list as a run would: a bigger capacity, a None leaf now an array
    big = nfn.allocate(pos, extra_capacity=4)
    saved = dict(tree, nbr=big, box=Box(jnp.ones(3), None),
                 inner=Inner(tree["inner"].a, jnp.full((2,), 7.0)))
    assert saved["nbr"].idx.shape != tree["nbr"].idx.shape
    with h5py.File(tmp_path / "t.h5", "w") as f:
        save_state(f.create_group("ck"), saved, 0.25)
    with h5py.File(tmp_path / "t.h5", "r") as f:
        assert f["ck/['nbr'].idx"].attrs["path"] == "['nbr'].idx"   # keyed by tree path
        back, t = load_state(f["ck"], tree)                   # template: the small original
    assert t == 0.25 and back["n"] == 3 and back["none"] is None
    assert back["nbr"].max_occupancy == big.max_occupancy != tree["nbr"].max_occupancy
    assert back["nbr"].cell_list_capacity == big.cell_list_capacity and back["box"].cap is None
    assert back["nbr"].update_fn is tree["nbr"].update_fn   # functions: the template's
    _same_leaves(back, saved)
    # the restored list still updates
    assert back["nbr"].update(pos).idx.shape == big.idx.shape


def test_mismatched_template_names_the_paths(tmp_path):
    tree, _, _ = _toy()
    with h5py.File(tmp_path / "t.h5", "w") as f:
        save_state(f.create_group("ck"), tree, 0.0)
    with h5py.File(tmp_path / "t.h5", "r") as f, pytest.raises(ValueError, match=r"\['extra'\]"):
        load_state(f["ck"], dict(tree, extra=jnp.zeros(1)))


def test_dry_and_immersed_states_round_trip_bit_identically(tmp_path):
    for over in ({}, {"fluid": {"enabled": True, "cells_per_diameter": 2}}):
        d = tiny_config(**over, scene={"container": {"radius": 0.02, "height": 0.04}})
        cfg, dem, params, st = setup(d, [[0.0, 0.02, 0.0]], capacity_factor=2.0)
        d0 = dem.particles(st)
        st = dem.with_particles(st, d0.set(step=d0.step + 5))   # dry: the State; immersed: CoupledState.dem
        with h5py.File(tmp_path / "s.h5", "w") as f:
            save_state(f.create_group("ck"), st, 1.0)
        tmpl = dem.init_state(np.asarray([[0.0, 0.02, 0.0]]), params)
        with h5py.File(tmp_path / "s.h5", "r") as f:
            back, _ = load_state(f["ck"], tmpl)
        _same_leaves(back, st)


def test_schema_names_one_quantity_once():
    from vigs_jax.outputs import schema
    assert schema.name_of("force", "particles") == "contact_force"
    assert schema.name_of("wall_y", "observables") == "wall_displacement"
    for g in ("particles", "observables", "fields", "static"):
        for q in schema.BY_GROUP[g].values():
            assert q.unit and q.description


def _fake_run(tmp_path, over=None, name="r.h5", n_chunks=2):
    d = tiny_config(**(over or {}), scene={"container": {"radius": 0.02, "height": 0.04}})
    cfg = config.from_dict(d)
    dem = dem_for(cfg.scene)
    w = outputs.RunWriter(tmp_path / name, cfg, dem)
    w.write_initial(np.zeros((1, 3)))
    grid = getattr(dem, "grid", None)
    for c in range(n_chunks):
        t = 0.01 * (2 * c + np.arange(1, 3))
        w.append_snapshots(t, np.sin(t), {k: np.full((2, 1, 3), c, float) for k in
                                          ("pos", "vel", "omega", "force", "fluid_force", "fluid_torque")})
        w.append_series(t, {"ke": t, "ke_rot": t, "counts": np.ones((2, 5), int), "fluid_ke": t, "cfl": t})
        if grid is not None:
            w.append_fields(t[-1], {"velocity": np.zeros(grid.shape + (3,)), "pressure": np.zeros(grid.shape),
                                    "alpha": np.ones(grid.shape)})
        w.write_checkpoint({"x": jnp.arange(3) + c}, t[-1])
        w.flush()
    w.close()
    return tmp_path / name, cfg


def test_h5md_layout_reader_and_truncation(tmp_path):
    path, cfg = _fake_run(tmp_path)
    with h5py.File(path, "r") as f:
        assert list(f["h5md"].attrs["version"]) == [1, 1] and f["h5md/creator"].attrs["name"] == "vigs_jax"
        assert f["particles/spheres/position/value"].shape == (4, 1, 3)
        assert f["particles/spheres/position/value"].attrs["unit"] == "m"
        assert f["particles/spheres/velocity/time"] == f["particles/spheres/position/time"]  # one clock
        assert list(f["particles/spheres/box"].attrs["boundary"]) == [b"none"] * 3
        assert f["observables/kinetic_energy/step"][0] == round(0.01 / 1e-6)
        assert f["vigs_jax"].attrs["version"] == outputs.VERSION
    with open_run(path, min_snapshots=4, checkpoint=True) as run:
        assert run.config.to_dict() == cfg.to_dict() and run.checkpoint_time == pytest.approx(0.04)
        np.testing.assert_allclose(run.times, [0.01, 0.02, 0.03, 0.04])
        assert run.snapshots("contact_force", -1).shape == (1, 3)
        np.testing.assert_allclose(run.snapshots("wall_displacement"), np.sin(run.times))
        assert run.series("new_contacts")[1].shape == (4, 5) and run.static["mass"] > 0
    with h5py.File(path, "a") as f:
        truncate_after(f, 0.02)
    with open_run(path) as run:
        assert run.n_snapshots == 2 and run.series("kinetic_energy")[0].shape == (2,)
        assert run.snapshots("wall_displacement").shape == (2,)


def test_fields_xdmf_dimensions_match_the_datasets(tmp_path):
    path, _ = _fake_run(tmp_path, {"fluid": {"enabled": True, "cells_per_diameter": 2}}, n_chunks=3)
    root = ET.parse(str(path).replace(".h5", ".xdmf")).getroot()
    grids = [g for g in root.iter("Grid") if g.get("GridType") == "Uniform"]
    with h5py.File(path, "r") as f:
        F = f["fields/velocity/value"].shape[0]
        assert len(grids) == F == 3
        np.testing.assert_allclose([float(g.find("Time").get("Value")) for g in grids], f["fields/velocity/time"][()])
        for k, g in enumerate(grids):
            topo = [int(x) for x in g.find("Topology").get("Dimensions").split()]
            for att in g.iter("Attribute"):
                slab = att.find("DataItem")
                sel, src = slab.findall("DataItem")
                ds = f[src.text.split(":", 1)[1]]
                assert topo == list(ds.shape[1:4])
                dims = [int(x) for x in slab.get("Dimensions").split()]
                assert dims == list(ds.shape[1:])
                start, stride, count = np.asarray(sel.text.split(), int).reshape(3, -1)
                assert start[0] == k and list(count) == [1] + dims and all(stride == 1)
                sdims = [int(x) for x in src.get("Dimensions").split()]
                assert sdims[1:] == list(ds.shape[1:]) and k < sdims[0] <= ds.shape[0]
                assert (sdims[0] == ds.shape[0]) == (k == F - 1)


@pytest.mark.parametrize("kind", ["missing", "empty", "text", "truncated", "foreign", "v1", "short"])
def test_bad_inputs_give_one_line_naming_the_file(tmp_path, kind):
    path, _ = _fake_run(tmp_path)
    bad = tmp_path / "bad.h5"
    if kind == "empty":
        bad.write_bytes(b"")
    elif kind == "text":
        bad.write_text("E_TK,t\n1,2\n")
    elif kind == "truncated":
        bad.write_bytes(path.read_bytes()[:2000])
    elif kind == "foreign":
        with h5py.File(bad, "w") as f:
            f["x"] = 1
    elif kind == "v1":
        with h5py.File(bad, "w") as f:
            f.attrs["format"], f.attrs["version"] = "vigs_jax-run", "0.1.0"
            f["particles/position"] = np.zeros((1, 1, 3))
    elif kind == "short":
        bad = path
    with pytest.raises(ValueError) as e:
        open_run(bad, min_snapshots=10)
    msg = str(e.value)
    assert str(bad) in msg and "\n" not in msg
    if kind == "v1":
        assert "version 1" in msg and f"version {outputs.VERSION}" in msg


def test_every_reader_checks_its_input(tmp_path):
    from vigs_jax import io, natconv
    from vigs_jax.cli import main
    from vigs_jax.sweep import read_summary

    path, cfg = _fake_run(tmp_path)
    with pytest.raises(ValueError, match=r"r\.h5: format 'vigs_jax-run', not a vigs_jax sweep file"):
        read_summary(path)
    with pytest.raises(ValueError, match=r"not a vigs_jax natural-convection file"):
        natconv.read(path)
    text = tmp_path / "t.h5"
    text.write_text("not hdf5")
    for args in (["info", str(text)], ["summary", str(text)], ["run", "--restart", str(text)]):
        with pytest.raises(SystemExit, match=r"t\.h5: not a readable HDF5 file"):
            main(args)
    with h5py.File(path, "a") as f:
        del f["vigs_jax/checkpoint"]
    with pytest.raises(ValueError, match="no checkpoint to restart from"):
        io.load_checkpoint(path, None, None)
    with pytest.raises(ValueError, match="no checkpoint"):
        open_run(path, checkpoint=True)
    with pytest.raises(ValueError, match="holds 4 snapshot"):
        open_run(path, min_snapshots=5)
