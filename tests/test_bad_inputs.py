"""A catalogue of bad inputs through the real CLI entry point (docs/reliability.md).

Every case runs ``vigs_jax.cli.main([...])`` in-process (none of them may compile:
each is refused before the first jit, which is also checked) and asserts the exit
code, a message naming the key or the file, no traceback text, and that the
working folder is left exactly as it was (no stub file, no changed file).
The cases of issue 17 are marked ``#17``. Runs in ~10 s.
"""
from __future__ import annotations

import os
import signal

import h5py
import numpy as np
import pytest
import yaml

from vigs_jax import config
from vigs_jax.cli import main
from helpers import TINY_BED

TINY = TINY_BED
NATCONV = {"grid": {"dx": 0.0125}}


def _write_run(path, n_snap=3, checkpoint_t=0.04, n=30, cfg_dict=TINY):
    """A synthetic, valid run file (the real writer, numpy rows, no simulation)."""
    from vigs_jax.models import build
    from vigs_jax.outputs import RunWriter

    cfg = config.from_dict(cfg_dict)
    w = RunWriter(path, cfg, build(cfg.scene))
    w.write_initial(np.zeros((n, 3)))
    z = np.zeros((n_snap, n, 3))
    w.append_snapshots(np.arange(n_snap) / 400.0, np.zeros(n_snap), {"pos": z, "vel": z, "omega": z, "force": z})
    if checkpoint_t is not None:
        g = w.f.create_group("vigs_jax/checkpoint")
        g.attrs["time"] = checkpoint_t
    w.close()


@pytest.fixture(scope="module")
def files(tmp_path_factory):
    d = tmp_path_factory.mktemp("inputs")
    f = {}
    f["run"] = d / "run.h5"
    _write_run(f["run"], n_snap=17)
    f["short"] = d / "short.h5"
    _write_run(f["short"], n_snap=1)
    f["nock"] = d / "nock.h5"
    _write_run(f["nock"], checkpoint_t=None)
    f["empty"] = d / "empty.h5"
    f["empty"].write_bytes(b"")
    f["text"] = d / "text.h5"
    f["text"].write_text("not an HDF5 file\n" * 20)
    f["trunc"] = d / "trunc.h5"
    f["trunc"].write_bytes(f["run"].read_bytes()[:3000])
    f["foreign"] = d / "foreign.h5"
    with h5py.File(f["foreign"], "w") as h:
        h["data"] = np.arange(10)
    f["dir"] = d / "a_folder.h5"
    f["dir"].mkdir()
    f["npz_wrong_n"] = d / "p7.npz"
    np.savez(f["npz_wrong_n"], position=np.zeros((7, 3)))
    f["npz_nopos"] = d / "nopos.npz"
    np.savez(f["npz_nopos"], other=np.zeros(3))
    f["npz_bad"] = d / "bad.npz"
    f["npz_bad"].write_text("garbage")
    f["npz_outside"] = d / "out.npz"
    np.savez(f["npz_outside"], position=np.full((30, 3), 5.0))
    f["npz_shape"] = d / "shape.npz"
    np.savez(f["npz_shape"], position=np.zeros((30, 2)))
    f["ok_yaml"] = d / "ok.yaml"
    f["ok_yaml"].write_text(yaml.safe_dump(TINY))
    return f


@pytest.fixture(autouse=True)
def _keep_signal_handlers():
    old = {s: signal.getsignal(s) for s in (signal.SIGINT, signal.SIGTERM)}
    yield
    for s, h in old.items():
        signal.signal(s, h)


def _tree(root):
    out = {}
    for dirpath, dirs, names in os.walk(root):
        for n in dirs + names:
            p = os.path.join(dirpath, n)
            st = os.stat(p)
            out[os.path.relpath(p, root)] = (st.st_size, st.st_mtime_ns) if os.path.isfile(p) else "dir"
    return out


def _cli(argv, capsys):
    """(exit code, stderr + stdout) of main(argv); any other exception fails the test."""
    try:
        code = main(argv)
    except SystemExit as e:
        if isinstance(e.code, str):
            print(e.code, file=__import__("sys").stderr)
            code = 1
        else:
            code = e.code
    out = capsys.readouterr()
    return code, out.err + out.out


def _yaml(tmp, name, data=None, text=None):
    p = tmp / name
    p.write_text(text if text is not None else yaml.safe_dump(data))
    return str(p)


def _tiny(**over):
    return config.deep_update(TINY, over)


# Each case: (id, argv builder (tmp, files) -> argv, expected exit code, words the message must contain).
# {run} etc. in argv are replaced by the fixture files; a yaml is written from a dict.
def _y(data):
    return ("yaml", data)


def _t(text):
    return ("text", text)


R = "vigs_jax run file"
CASES = [
    # ---- readers of run files (#17 item 4): info, summary, analyze, --compare, --restart, --packing
    *[(f"{cmd}-{kind}", [cmd, "{%s}" % kind] + extra, code, ["{%s}" % kind] + words)
      for cmd, extra, code in (("info", [], 1), ("summary", [], 1), ("analyze", ["--out", "{tmp}/an"], 1))
      for kind, words in (("empty", ["empty file"]), ("text", ["not a readable HDF5 file"]),
                          ("trunc", ["truncated"]), ("foreign", ["foreign HDF5"]),
                          ("dir", ["a folder"]))],
    ("info-missing", ["info", "{tmp}/nothing.h5"], 1, ["nothing.h5", "no such file"]),
    ("summary-missing", ["summary", "{tmp}/nothing.h5"], 1, ["nothing.h5", "no such file"]),
    ("summary-nock-ok-file-short", ["summary", "{short}", "--from", "5"], 1, ["short.h5"]),
    ("analyze-missing", ["analyze", "{tmp}/nothing.h5", "--out", "{tmp}/an"], 1, ["nothing.h5"]),
    ("analyze-short", ["analyze", "{short}", "--out", "{tmp}/an"], 1, ["short.h5", "at least 2"]),
    ("analyze-compare-empty #17", ["analyze", "{run}", "--compare", "{empty}", "--out", "{tmp}/an"], 1,
     ["empty.h5", "empty file"]),
    ("analyze-compare-foreign #17", ["analyze", "{run}", "--compare", "{foreign}", "--out", "{tmp}/an"], 1,
     ["foreign.h5"]),
    ("analyze-compare-missing", ["analyze", "{run}", "--compare", "{tmp}/none.h5", "--out", "{tmp}/an"], 1,
     ["none.h5"]),
    ("analyze-voronoi-cells", ["analyze", "{run}", "--voronoi-cells", "1", "--out", "{tmp}/an"], 1,
     ["--voronoi-cells", ">= 2"]),
    ("analyze-voronoi-dirs", ["analyze", "{run}", "--voronoi-directions", "10", "--out", "{tmp}/an"], 1,
     ["--voronoi-directions", ">= 64"]),
    ("analyze-field-cycles", ["analyze", "{run}", "--field-cycles", "0", "--out", "{tmp}/an"], 1,
     ["--field-cycles", ">= 1"]),
    ("analyze-c-crit", ["analyze", "{run}", "--c-crit", "1.5", "--out", "{tmp}/an"], 1, ["--c-crit", "[0, 1)"]),
    *[(f"restart-{kind} #17", ["run", "--restart", "{%s}" % kind], 1, ["{%s}" % kind] + words)
      for kind, words in (("empty", ["empty file"]), ("text", ["not a readable"]), ("trunc", ["truncated"]),
                          ("foreign", ["foreign"]), ("nock", ["no checkpoint"]), ("dir", ["a folder"]))],
    ("restart-missing", ["run", "--restart", "{tmp}/none.h5"], 1, ["none.h5", "no such file"]),
    ("restart-target-before-checkpoint #17", ["run", "--restart", "{run}", "--duration", "0.02"], 2,
     ["--duration", "0.02", "checkpoint", "0.0425"]),
    ("restart-target-at-checkpoint #17", ["run", "--restart", "{run}", "--duration", "0.04"], 2,
     ["--duration", "0.0425"]),
    ("restart-stored-duration-done #17", ["run", "--restart", "{run}"], 2, ["time.duration", "pass --duration"]),
    ("restart-ignored-config #17", ["run", "{ok_yaml}", "--restart", "{run}"], 1, ["CONFIG", "--restart"]),
    ("restart-ignored-precision #17", ["run", "--restart", "{run}", "--precision", "float32"], 1,
     ["--precision"]),
    ("restart-ignored-packing #17", ["run", "--restart", "{run}", "--packing", "{npz_wrong_n}"], 1, ["--packing"]),
    ("restart-ignored-output", ["run", "--restart", "{run}", "-o", "{tmp}/x.h5"], 1, ["--output"]),
    ("restart-ignored-preset", ["run", "--restart", "{run}", "--preset", "fast"], 1, ["--preset"]),
    *[(f"packing-{kind} #17", ["run", "{ok_yaml}", "-o", "{tmp}/o.h5", "--packing", "{%s}" % kind], code,
       ["{%s}" % kind] + words)
      for kind, code, words in (("npz_wrong_n", 1, ["7 spheres", "scene.particles.count"]),
                                ("npz_nopos", 1, ["no 'position'"]), ("npz_bad", 1, ["not a readable"]),
                                ("npz_outside", 1, ["inside"]), ("npz_shape", 1, ["(N, 3)"]),
                                ("empty", 1, ["empty file"]), ("foreign", 1, ["foreign"]),
                                ("text", 1, ["not a readable"]))],
    ("packing-missing-npz", ["run", "{ok_yaml}", "-o", "{tmp}/o.h5", "--packing", "{tmp}/none.npz"], 1,
     ["none.npz"]),
    # ---- config files (#17 item 5)
    ("yaml-syntax #17", ["validate", _t("scene: {particles: [1, 2\n")], 2, ["line", "column", ".yaml"]),
    ("yaml-python-tag #17", ["validate", _t("scene: !!python/object/apply:os.system ['true']\n")], 2,
     ["plain YAML"]),
    ("yaml-top-level-list #17", ["validate", _t("- 1\n- 2\n")], 2, ["mapping", "list"]),
    ("yaml-empty #17", ["run", _t(""), "-o", "{tmp}/o.h5"], 2, ["empty config"]),
    ("yaml-empty-validate #17", ["validate", _t("# nothing\n")], 2, ["empty config"]),
    ("yaml-directory #17", ["run", "{tmp}", "-o", "{tmp}/o.h5"], 2, ["directory"]),
    ("yaml-directory-pack #17", ["pack", "{tmp}", "-o", "{tmp}/o.npz"], 2, ["directory"]),
    ("yaml-missing", ["validate", "{tmp}/none.yaml"], 2, ["none.yaml", "not found"]),
    ("yaml-unknown-key", ["validate", _y(_tiny(material={"colour": 1}))], 2, ["material.colour", "unknown"]),
    ("yaml-string-number", ["validate", _y(_tiny(time={"dt": "fast"}))], 2, ["time.dt"]),
    ("yaml-restitution", ["validate", _y(_tiny(material={"restitution": 1.5}))], 2,
     ["material.restitution", "1.5"]),
    ("yaml-negative-count", ["run", _y(_tiny(scene={"particles": {"count": -3}})), "-o", "{tmp}/o.h5"], 2,
     ["scene.particles.count", "-3"]),
    ("yaml-dt-too-large", ["validate", _y(_tiny(time={"dt": 1e-3}))], 2, ["time.dt", "t_c/10"]),
    ("yaml-fill-fraction", ["validate", _y(_tiny(initial={"fill_fraction": 0.5}))], 2,
     ["initial.fill_fraction", "0.35"]),
    ("yaml-wall-height", ["validate", _y(_tiny(scene={"wall": {"height": 0.001}}))], 2, ["scene.wall.height"]),
    ("yaml-snapshot-rate", ["validate", _y(_tiny(output={"snapshot_rate": 0}))], 2, ["output.snapshot_rate"]),
    ("yaml-precision", ["validate", _y(_tiny(precision="float16"))], 2, ["precision"]),
    ("yaml-layer-mass", ["validate", _y(_tiny(scene={"wall": {"layer_mass": "heavy"}}))], 2,
     ["scene.wall.layer_mass", "heavy", "infinite"]),
    ("yaml-nan-gravity", ["validate", _t(yaml.safe_dump(TINY) + "gravity: [0, .nan, 0]\n")], 2, ["gravity"]),
    ("preset-unknown", ["validate", "{ok_yaml}", "--preset", "turbo"], 2, ["turbo"]),
    # ---- checks made before a compile (#17 item 5)
    ("too-many-spheres #17", ["validate", _y(_tiny(scene={"particles": {"count": 1000000}}))], 2,
     ["scene.particles.count", "random close packing"]),
    ("too-many-spheres-run #17", ["run", _y(_tiny(scene={"particles": {"count": 1000000}})), "-o", "{tmp}/o.h5"],
     2, ["scene.particles.count", "random close packing"]),
    ("insertion-column #17", ["validate", _y(_tiny(scene={"particles": {"count": 100}}))], 2,
     ["scene.container.height", "initial.fill_fraction"]),
    ("insertion-column-fill", ["run", _y(_tiny(initial={"fill_fraction": 0.1})), "-o", "{tmp}/o.h5"], 2,
     ["scene.container.height", "0.1"]),
    ("output-folder-missing #17", ["run", "{ok_yaml}", "-o", "{tmp}/no/such/dir/o.h5"], 1,
     ["no/such/dir", "does not exist"]),
    ("output-folder-readonly #17", ["run", "{ok_yaml}", "-o", "{tmp}/ro/o.h5"], 1, ["ro", "not writable"]),
    ("output-is-a-file-parent", ["run", "{ok_yaml}", "-o", "{ok_yaml}/o.h5"], 1, ["not a folder"]),
    ("output-exists", ["run", "{ok_yaml}", "-o", "{run}"], 1, ["run.h5", "exists", "--force"]),
    ("pack-output-folder-missing", ["pack", "{ok_yaml}", "-o", "{tmp}/none/p.npz"], 1, ["does not exist"]),
    # ---- silent no-ops (#17 item 6)
    ("duration-below-snapshot #17", ["run", "{ok_yaml}", "-o", "{tmp}/o.h5", "--duration", "0.001"], 2,
     ["time.duration", "0.001", "0.0025"]),
    ("duration-zero", ["run", "{ok_yaml}", "-o", "{tmp}/o.h5", "--duration", "0"], 2, ["time.duration"]),
    ("duration-negative", ["run", "{ok_yaml}", "-o", "{tmp}/o.h5", "--duration", "-1"], 2, ["time.duration"]),
    ("natconv-dx-zero #17", ["natconv", "natconv_ra4.8e3", "--dx", "0", "-o", "{tmp}/n.h5"], 2, ["grid.dx", "0"]),
    ("natconv-dx-negative", ["natconv", "natconv_ra4.8e3", "--dx", "-0.01", "-o", "{tmp}/n.h5"], 2,
     ["grid.dx"]),
    ("natconv-dx-not-fraction", ["natconv", "natconv_ra4.8e3", "--dx", "0.003", "-o", "{tmp}/n.h5"], 2,
     ["grid.dx", "whole fraction"]),
    ("natconv-heated-from-above #17", ["natconv", _y({"temperature": {"bottom": 303.15, "top": 305.15}}),
                                       "-o", "{tmp}/n.h5"], 2, ["temperature.top", "heated from below"]),
    ("natconv-water-prandtl #17", ["natconv", _y({"fluid": {"density": 998.0, "viscosity": 1.0e-3,
                                                           "diffusivity": 1.43e-7}}), "-o", "{tmp}/n.h5"], 2,
     ["fluid.viscosity", "Stokes", "Ra/Pr"]),
    ("natconv-missing", ["natconv", "{tmp}/none.yaml", "-o", "{tmp}/n.h5"], 2, ["none.yaml"]),
    ("ib-forcing-unknown #16", ["validate", _y(_tiny(fluid={"enabled": True, "cells_per_diameter": 4,
                                                            "ib_forcing": "sharp"}))], 2,
     ["fluid.ib_forcing", "sharp", "consistent"]),
    ("fluid-substeps-above-interval #16", ["validate", _y(_tiny(fluid={"enabled": True, "cells_per_diameter": 4,
                                                                       "coupling_interval": 5, "substeps": 6}))], 2,
     ["fluid.substeps", "6", "coupling_interval = 5"]),
    ("advection-substeps-zero #16", ["validate", _y(_tiny(fluid={"enabled": True, "cells_per_diameter": 4,
                                                                 "advection_substeps": 0}))], 2,
     ["fluid.advection_substeps", "0"]),
    ("advection-cfl-too-small #16", ["validate", _y(_tiny(fluid={"enabled": True, "cells_per_diameter": 4,
                                                                "advection_substeps": 8, "advection_cfl": 0.01}))], 2,
     ["fluid.advection_cfl", "0.01", "[0.05, 1]"]),
    ("fluid-layer-unknown #16", ["validate", _y(_tiny(fluid={"enabled": True, "cells_per_diameter": 4,
                                                              "layer": "sponge"}))], 2,
     ["fluid.layer", "sponge", "'porous'"]),
    ("fluid-layer-porous-needs-implicit #16", ["validate", _y(_tiny(fluid={"enabled": True, "cells_per_diameter": 4,
                                                                           "layer": "porous"}))], 2,
     ["fluid.ib_forcing", "cfdem", "'implicit'"]),
    ("force-timing-unknown #16", ["validate", _y(_tiny(fluid={"enabled": True, "cells_per_diameter": 4,
                                                              "force_timing": "middle"}))], 2,
     ["fluid.force_timing", "middle", "'start'"]),
    ("natconv-output-folder-missing", ["natconv", "natconv_ra4.8e3", "-o", "{tmp}/none/n.h5"], 1,
     ["does not exist"]),
    ("natconv-bad-key", ["natconv", _y({"grid": {"dy": 1}}), "-o", "{tmp}/n.h5"], 2, ["grid.dy"]),
    ("sweep-missing", ["sweep", "{tmp}/none.yaml", "-o", "{tmp}/s.h5"], 2, ["none.yaml"]),
    ("sweep-syntax", ["sweep", _t("base: [\n"), "-o", "{tmp}/s.h5"], 2, ["line"]),
    ("sweep-num-processes-zero", ["sweep", "sweep_demo", "--num-processes", "0"], 1, ["--num-processes", ">= 1"]),
    ("sweep-process-id", ["sweep", "sweep_demo", "--num-processes", "2", "--process-id", "2",
                          "--coordinator", "h:1"], 1, ["--process-id", "0..1"]),
    ("sweep-no-coordinator", ["sweep", "sweep_demo", "--num-processes", "2"], 1, ["--coordinator"]),
]


def _expand(item, tmp, files, counter):
    if isinstance(item, tuple):
        counter[0] += 1
        kind, payload = item
        return _yaml(tmp, f"c{counter[0]}.yaml", text=payload) if kind == "text" else \
            _yaml(tmp, f"c{counter[0]}.yaml", data=payload)
    s = item.replace("{tmp}", str(tmp))
    for k, p in files.items():
        s = s.replace("{%s}" % k, str(p))
    return s


@pytest.mark.parametrize("case", CASES, ids=[c[0] for c in CASES])
def test_bad_input(case, files, tmp_path, capsys, monkeypatch):
    from vigs_jax import runner

    name, argv, code, words = case
    if "readonly" in name and os.geteuid() == 0:
        pytest.skip("root writes into a read-only folder")
    monkeypatch.chdir(tmp_path)
    ro = tmp_path / "ro"
    ro.mkdir()
    os.chmod(ro, 0o555)
    n = [0]
    argv = [_expand(a, tmp_path, files, n) for a in argv]
    words = [_expand(w, tmp_path, files, [0]) if w.startswith("{") else w for w in words]
    before_tmp, before_files = _tree(tmp_path), _tree(files["run"].parent)
    compiled0 = runner._chunk._cache_size()
    try:
        got, text = _cli(argv, capsys)
    finally:
        os.chmod(ro, 0o755)
    assert got == code, (name, got, text)
    assert "Traceback" not in text, text
    for w in words:
        assert w in text, (name, w, text)
    assert runner._chunk._cache_size() == compiled0, "refused only after a compile"
    assert _tree(tmp_path) == before_tmp, "a file was left behind or changed"
    assert _tree(files["run"].parent) == before_files, "an input file was changed"


def test_numbers_in_every_yaml_spelling(tmp_path, capsys):
    p = _yaml(tmp_path, "n.yaml", text=yaml.safe_dump(TINY).replace("1.0e-05", "1e-5")
              + "material: {youngs_modulus: 5.0e7, poisson_ratio: .3}\n")
    assert "1e-5" in open(p).read()
    code, text = _cli(["validate", p], capsys)
    assert code == 0 and "ok" in text, text


def test_catalogue_is_large_enough():
    assert len(CASES) >= 40 + 20
