"""A LIGGGHTS-PUBLIC input deck of a vigs dry scene (e.g. ``configs/paper_vdgs.yaml``).

``write_deck(config, packing, duration, out_dir)`` writes ``in.vdgs`` and ``data.vdgs``
into ``out_dir``: the same scene as ``vigs run CONFIG --packing PACKING --duration D``,
formula for formula (docs/layer_contact.md, shared/docs/physics.md §2,
vigs_jax/dem/{layer,walls,contact,forces,integrator}.py):

- free spheres: atom type 1, the packing's positions (``position`` of the .npz), at rest;
- the vibrating layer: atom type 2 at vigs' own sites (``dem.geometry.wall_layer_sites``
  at the mean height ``scene.wall.height``), moved by ``fix move wiggle 0 a 0 1/f``
  (y = y0 + a sin(2 pi f t), the exact form, like ``dem/layer.py``; x and z held, omega
  stays 0); the data file gives it the start velocity v_y = 2 pi f a that vigs uses when
  it evaluates the forces of the initial state; layer atoms keep their mass, so a
  sphere-layer pair has m* = m/2 (vigs ``scene.wall.layer_mass: particle``);
  layer-layer pairs are excluded (vigs has none: the layer is rigid);
- ``pair_style gran model hertz tangential history rolling_friction cdt`` with vigs'
  ``tangential_damping`` / ``limitForce`` switches, one material for spheres, layer and
  walls; primitive ``fix wall/gran`` walls (ycylinder R, yplane 0, yplane H) acting on the
  free spheres only (m* = m, R* = R), like ``dem/walls.py``;
- ``fix nve/sphere`` and ``fix gravity`` on the free spheres, ``neighbor SKIN bin`` with
  ``delay 0`` (vigs rebuilds when a sphere moved more than skin/2, checked every step);
- E_TK = sum 1/2 m |v|^2 over the free spheres (``compute ke``) every ``etk_interval``
  to ``etk.txt`` (columns: step, E_TK [J]); thermo every ``thermo_interval``; no dump
  unless ``dump_final``.

Run: ``lmp_serial -in in.vdgs`` from ``out_dir`` (paths in the deck are relative).
``read_etk(out_dir)`` returns (t [s], E_TK [J]).
"""
from __future__ import annotations

import math
from pathlib import Path

import numpy as np

DECK_NAME = "in.vdgs"
DATA_NAME = "data.vdgs"
ETK_NAME = "etk.txt"


def _num(x) -> str:
    """Shortest round-trip decimal of a float (numpy scalars included)."""
    return repr(float(x))


def _onoff(b: bool) -> str:
    return "on" if b else "off"


def _load_config(config_path_or_name):
    from vigs_jax.config import load

    return load(str(config_path_or_name))


def _packing_positions(packing) -> np.ndarray:
    from vigs_jax.io import load_packing

    return np.asarray(load_packing(packing), dtype=np.float64)


def layer_sites(cfg) -> np.ndarray:
    """(Nw, 3) layer centres at zero displacement [m], exactly as vigs builds them."""
    from vigs_jax.dem.geometry import wall_layer_sites

    sc = cfg.scene
    if not sc.wall_layer:
        return np.zeros((0, 3))
    xz = wall_layer_sites(sc.cyl_radius, sc.diameter)
    return np.stack([xz[:, 0], np.full(len(xz), sc.wall_height), xz[:, 1]], axis=1)


def scene_facts(cfg) -> dict:
    """The numbers the deck is made of (also what the benchmark records)."""
    sc, m, vib = cfg.scene, cfg.material, cfg.vibration
    g = np.asarray(cfg.gravity_vector, dtype=float)
    return dict(n_particles=sc.n_particles, diameter=2 * sc.radius, cyl_radius=sc.cyl_radius,
                cyl_height=sc.cyl_height, wall_layer=sc.wall_layer, wall_height=sc.wall_height,
                skin=sc.skin, rolling_model=sc.rolling_model, limit_force=sc.limit_force,
                tangential_damping=sc.tangential_damping, layer_mass=sc.layer_mass,
                density=m.density, youngs_modulus=m.youngs_modulus, poisson_ratio=m.poisson_ratio,
                restitution=m.restitution, friction=m.friction, rolling_friction=m.rolling_friction,
                amplitude=vib.amplitude, frequency=vib.frequency, ramp_cycles=vib.ramp_cycles,
                gravity=g.tolist(), dt=float(cfg.time.dt))


def _check_supported(f: dict) -> None:
    if f["layer_mass"] != "particle":
        raise ValueError("scene.wall.layer_mass = 'infinite' has no LIGGGHTS equivalent "
                         "(atoms under fix move keep their mass: m* = m/2)")
    if f["ramp_cycles"]:
        raise ValueError("vibration.ramp_cycles > 0: fix move wiggle has no amplitude ramp")
    if f["rolling_model"] not in ("cdt", "epsd2", "none"):
        raise ValueError(f"rolling model {f['rolling_model']!r}")


def write_data(path, pos: np.ndarray, sites: np.ndarray, f: dict) -> None:
    """LIGGGHTS data file (atom_style granular): free spheres type 1, layer type 2."""
    n, nw = len(pos), len(sites)
    d, rho = f["diameter"], f["density"]
    r_box = f["cyl_radius"] + d
    y_lo = min(0.0, float(sites[:, 1].min()) - f["amplitude"] - d if nw else 0.0) - d
    y_hi = f["cyl_height"] + d
    v0 = 2 * math.pi * f["frequency"] * f["amplitude"]  # layer velocity at t = 0 (vigs' initial forces)
    lines = [f"LIGGGHTS data file of a vigs scene: {n} free spheres (type 1), {nw} layer spheres (type 2)",
             "", f"{n + nw} atoms", f"{2 if nw else 1} atom types", "",
             f"{-r_box:.6f} {r_box:.6f} xlo xhi", f"{y_lo:.6f} {y_hi:.6f} ylo yhi",
             f"{-r_box:.6f} {r_box:.6f} zlo zhi", "", "Atoms", ""]
    for k, p in enumerate(pos):
        lines.append(f"{k + 1} 1 {_num(d)} {_num(rho)} {_num(p[0])} {_num(p[1])} {_num(p[2])}")
    for k, p in enumerate(sites):
        lines.append(f"{n + k + 1} 2 {_num(d)} {_num(rho)} {_num(p[0])} {_num(p[1])} {_num(p[2])}")
    lines += ["", "Velocities", ""]
    for k in range(n):
        lines.append(f"{k + 1} 0 0 0 0 0 0")
    for k in range(nw):
        lines.append(f"{n + k + 1} 0 {_num(v0)} 0 0 0 0")
    Path(path).write_text("\n".join(lines) + "\n")


def deck_text(f: dict, duration: float, n_wall: int, etk_interval: float = 1e-3,
              thermo_interval: float = 0.05, dump_final: bool = False, source: str = "") -> str:
    dt = f["dt"]
    steps = int(round(duration / dt))
    every_etk = max(1, int(round(etk_interval / dt)))
    every_thermo = max(1, int(round(thermo_interval / dt)))
    types = 2 if n_wall else 1
    model = "model hertz tangential history"
    if f["rolling_model"] != "none":
        model += f" rolling_friction {f['rolling_model']}"
    opts = f"tangential_damping {_onoff(f['tangential_damping'])} limitForce {_onoff(f['limit_force'])}"
    g = np.asarray(f["gravity"], dtype=float)
    gmag = float(np.linalg.norm(g))
    gdir = g / gmag if gmag > 0 else np.array([0.0, -1.0, 0.0])

    def per_type(v):
        return " ".join([repr(float(v))] * types)

    def per_pair(v):
        return f"{types} " + " ".join([repr(float(v))] * (types * types))

    period = 1.0 / f["frequency"]
    L = [f"# LIGGGHTS-PUBLIC peer of the vigs scene {source} (benchmarks/liggghts/deck.py)",
         f"# {f['n_particles']} free spheres d = {f['diameter']} m, {n_wall} layer spheres at mean y = "
         f"{f['wall_height']} m, cylinder R = {f['cyl_radius']} m H = {f['cyl_height']} m (axis Y, gravity -Y)",
         f"# vibration y = y0 + {f['amplitude']} sin(2 pi {f['frequency']} t), dt = {dt}, {steps} steps = {duration} s",
         "atom_style      granular",
         "atom_modify     map array",
         "boundary        f f f",
         "newton          off",
         "communicate     single vel yes",
         "units           si",
         f"read_data       {DATA_NAME}",
         f"neighbor        {_num(f['skin'])} bin",
         "neigh_modify    delay 0" + (" exclude type 2 2" if n_wall else ""),
         "",
         "# one material for spheres, layer and walls (Table I)",
         f"fix m1 all property/global youngsModulus peratomtype {per_type(f['youngs_modulus'])}",
         f"fix m2 all property/global poissonsRatio peratomtype {per_type(f['poisson_ratio'])}",
         f"fix m3 all property/global coefficientRestitution peratomtypepair {per_pair(f['restitution'])}",
         f"fix m4 all property/global coefficientFriction peratomtypepair {per_pair(f['friction'])}"]
    if f["rolling_model"] != "none":
        L.append(f"fix m5 all property/global coefficientRollingFriction peratomtypepair "
                 f"{per_pair(f['rolling_friction'])}")
    L += ["",
          f"pair_style      gran {model} {opts}",
          "pair_coeff      * *",
          f"timestep        {_num(dt)}",
          "",
          "group           free type 1"]
    if n_wall:
        L.append("group           layer type 2")
    L += [f"fix grav free gravity {_num(gmag)} vector {_num(gdir[0])} {_num(gdir[1])} {_num(gdir[2])}",
          "# primitive walls on the free spheres only (vigs dem/walls.py: side, bottom lid, top lid)",
          f"fix side free wall/gran {model} primitive type 1 ycylinder {_num(f['cyl_radius'])} 0.0 0.0 {opts}",
          f"fix bot  free wall/gran {model} primitive type 1 yplane 0.0 {opts}",
          f"fix top  free wall/gran {model} primitive type 1 yplane {_num(f['cyl_height'])} {opts}",
          "fix integr free nve/sphere"]
    if n_wall:
        L.append("# exact wiggle: y = y0 + a sin(2 pi t / period), v = a (2 pi / period) cos(...), x and z held")
        L.append(f"fix wig layer move wiggle 0.0 {_num(f['amplitude'])} 0.0 {_num(period)}")
    L += ["",
          "# E_TK of the free spheres, every etk_interval (columns: step, E_TK [J])",
          "compute etk free ke",
          f"fix etkout free ave/time {every_etk} 1 {every_etk} c_etk file {ETK_NAME}",
          "thermo_style    custom step time atoms c_etk cpu",
          f"thermo          {every_thermo}",
          "thermo_modify   lost error norm no",
          "",
          f"run             {steps}"]
    if dump_final:
        L += ["write_dump all custom final.dump id type x y z vx vy vz omegax omegay omegaz"]
    return "\n".join(L) + "\n"


def write_deck(config_path_or_name, packing_npz, duration: float, out_dir, *, etk_interval: float = 1e-3,
               thermo_interval: float = 0.05, dump_final: bool = False) -> str:
    """Write ``in.vdgs`` + ``data.vdgs`` of the scene into ``out_dir``; returns the deck's path."""
    cfg = _load_config(config_path_or_name)
    f = scene_facts(cfg)
    _check_supported(f)
    pos = _packing_positions(packing_npz)
    if pos.shape != (f["n_particles"], 3):
        raise ValueError(f"{packing_npz}: {pos.shape[0]} spheres, the scene has {f['n_particles']}")
    sites = layer_sites(cfg)
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    write_data(out / DATA_NAME, pos, sites, f)
    deck = out / DECK_NAME
    deck.write_text(deck_text(f, duration, len(sites), etk_interval, thermo_interval, dump_final,
                              source=str(config_path_or_name)))
    return str(deck)


def read_etk(out_dir, dt: float = 1e-5):
    """(t [s], E_TK [J]) from the deck's ``etk.txt`` (fix ave/time: step, value)."""
    rows = [ln.split() for ln in Path(out_dir, ETK_NAME).read_text().splitlines()
            if ln.strip() and not ln.lstrip().startswith("#")]
    a = np.array(rows, dtype=float).reshape(-1, 2)
    return a[:, 0] * dt, a[:, 1]


def main(argv=None) -> int:
    import argparse

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("config")
    ap.add_argument("--packing", required=True)
    ap.add_argument("--duration", type=float, required=True)
    ap.add_argument("-o", "--out-dir", required=True)
    ap.add_argument("--dump-final", action="store_true")
    a = ap.parse_args(argv)
    print(write_deck(a.config, a.packing, a.duration, a.out_dir, dump_final=a.dump_final))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
