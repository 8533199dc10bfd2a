"""Physics cross-checks of a typed config: each refusal names the key, the value and the limit.

They run on the host, before any compile: the paper's dt <= t_c/10 rule, the wall
layer's room against the amplitude, random insertion's fill limit, and for an
immersed scene the fluid grid's fit and the explicit viscous and advective limits.
"""
from __future__ import annotations

import math
from collections.abc import Mapping

from .schema import Sections
from .typed import parse
from .typed import require as _require


#: scene.wall.layer_mass choices: m* of a sphere-layer contact is m/2 ('particle') or m ('infinite')
LAYER_MASSES = ("particle", "infinite")


def _sections(cfg) -> Sections:
    """A :class:`Sections` from Sections, a Config or a (merged) mapping such as ``cfg.raw``."""
    if isinstance(cfg, Sections):
        return cfg
    if isinstance(cfg, Mapping):
        return parse(Sections, cfg)
    return cfg.sections


def hertz_collision_time(m_eff: float, r_eff: float, y_eff: float, v: float) -> float:
    """Exact Hertz collision time t_c = 2.868 (m*^2 / (R* Y*^2 v))^(1/5) [s]."""
    return 2.868 * (m_eff**2 / (r_eff * y_eff**2 * v)) ** 0.2


def collision_time_limit(cfg) -> tuple[float, float]:
    """(t_c [s], v [m/s]) for the paper's dt rule: the shorter of the particle-particle and
    particle-wall Hertz collision times at the wall's velocity amplitude 2 pi f a.

    ``cfg``: a Config, its :class:`Sections`, or a config mapping (``cfg.raw``)."""
    s = _sections(cfg)
    m, d = s.material, s.scene.particles.diameter
    mass = m.density * math.pi * d**3 / 6.0
    y_eff = m.youngs_modulus / (2.0 * (1.0 - m.poisson_ratio ** 2))
    v = 2.0 * math.pi * s.vibration.frequency * s.vibration.amplitude
    v = max(v, math.sqrt(2.0 * 9.81 * d))  # a resting bed still sees drop impacts
    t_pp = hertz_collision_time(mass / 2, d / 4, y_eff, v)
    t_pw = hertz_collision_time(mass, d / 2, y_eff, v)
    return min(t_pp, t_pw), v


def fluid_cell_size(cfg) -> float:
    """The fluid cell [m]: d / cells_per_diameter (resolved), or for the unresolved tier the
    cell nearest cell_diameters d that makes the container's height a whole number of cells."""
    s = _sections(cfg)
    d, fl = s.scene.particles.diameter, s.fluid
    if fl.model == "unresolved":
        h = s.scene.container.height
        return h / max(1, round(h / (fl.cell_diameters * d)))
    return d / fl.cells_per_diameter


def validate(s) -> None:
    """Reject non-physical values with the key, the value and the limit (``s``: Sections,
    a Config or a config mapping)."""
    s = _sections(s)
    sc, m, vib, t, o, ini = s.scene, s.material, s.vibration, s.time, s.output, s.initial
    p, c, w, nb = sc.particles, sc.container, sc.wall, sc.neighbor
    d = p.diameter
    _require(p.count >= 1, "scene.particles.count", p.count, ">= 1")
    _require(d > 0, "scene.particles.diameter", d, "> 0")
    _require(c.radius > d, "scene.container.radius", c.radius, f"> diameter ({d})")
    _require(c.height > 2 * d, "scene.container.height", c.height, f"> 2 diameters ({2 * d})")
    _require(nb.skin > 0, "scene.neighbor.skin", nb.skin, "> 0")
    _require(nb.skin <= d, "scene.neighbor.skin", nb.skin, f"<= diameter ({d})")
    _require(nb.capacity_multiplier >= 1.0, "scene.neighbor.capacity_multiplier", nb.capacity_multiplier, ">= 1")
    _require(0 < sc.max_overlap <= 0.5, "scene.max_overlap", sc.max_overlap, "in (0, 0.5] (fraction of d)")
    _require(m.density > 0, "material.density", m.density, "> 0")
    _require(m.youngs_modulus > 0, "material.youngs_modulus", m.youngs_modulus, "> 0")
    _require(0 <= m.poisson_ratio < 0.5, "material.poisson_ratio", m.poisson_ratio, "in [0, 0.5)")
    _require(0 < m.restitution <= 1, "material.restitution", m.restitution, "in (0, 1]")
    _require(m.friction >= 0, "material.friction", m.friction, ">= 0")
    _require(m.rolling_friction >= 0, "material.rolling_friction", m.rolling_friction, ">= 0")
    _require(vib.amplitude >= 0, "vibration.amplitude", vib.amplitude, ">= 0")
    _require(vib.frequency >= 0, "vibration.frequency", vib.frequency, ">= 0")
    _require(vib.ramp_cycles >= 0, "vibration.ramp_cycles", vib.ramp_cycles, ">= 0")
    # Literal already refuses a bad YAML value; this catches Sections built in code (dataclasses do not check)
    _require(w.layer_mass in LAYER_MASSES, "scene.wall.layer_mass", w.layer_mass,
             "'particle' (m* = m/2 for sphere-layer contacts, as LIGGGHTS) or 'infinite' (m* = m)")
    if w.enabled:
        lo = vib.amplitude + d / 2
        _require(w.height >= lo, "scene.wall.height", w.height,
                 f">= amplitude + d/2 = {lo:g} (the layer must not pass through the bottom lid)")
        hi = c.height - vib.amplitude - 1.5 * d
        _require(w.height <= hi, "scene.wall.height", w.height, f"<= {hi:g} (room for the bed above it)")
    _require(t.dt > 0, "time.dt", t.dt, "> 0")
    _require(t.duration >= 0, "time.duration", t.duration, ">= 0")
    tc, v = collision_time_limit(s)
    _require(t.dt <= tc / 10, "time.dt", t.dt,
             f"<= t_c/10 = {tc / 10:.4g} s (Hertz collision time t_c = {tc:.4g} s at impact speed {v:.3g} m/s)")
    _require(o.snapshot_rate > 0, "output.snapshot_rate", o.snapshot_rate, "> 0")
    _require(o.series_interval > 0, "output.series_interval", o.series_interval, "> 0")
    _require(o.chunk_snapshots >= 1, "output.chunk_snapshots", o.chunk_snapshots, ">= 1")
    _require(0 < ini.fill_fraction <= 0.35, "initial.fill_fraction", ini.fill_fraction,
             "in (0, 0.35] (random sequential insertion jams near 0.38)")
    _require(ini.settle_ke > 0, "initial.settle_ke", ini.settle_ke, "> 0")
    _require(ini.settle_max_time >= 0, "initial.settle_max_time", ini.settle_max_time, ">= 0")
    check_fit(s)
    # gravity's finiteness is the type check's (typed.coerce refuses inf / nan leaves)
    if s.fluid.enabled:
        validate_fluid(s)


#: random close packing of equal spheres: no bed is denser than this
RCP = 0.64


def check_fit(s: Sections) -> None:
    """Before any compile: do N spheres fit above the layer (random close packing bound)?
    Part of :func:`validate`: no bed of these spheres fits in this container."""
    sc, vib = s.scene, s.vibration
    n, d, R, H = sc.particles.count, sc.particles.diameter, sc.container.radius, sc.container.height
    v_spheres = n * math.pi * d**3 / 6.0
    above = sc.wall.height + vib.amplitude + d / 2 if sc.wall.enabled else 0.0   # the layer's highest reach
    v_free = math.pi * R**2 * max(H - above, 0.0)
    _require(v_spheres <= RCP * v_free, "scene.particles.count", n,
             f"<= {int(RCP * v_free / (math.pi * d**3 / 6.0))}: {n} spheres of d = {d:g} m need "
             f"{v_spheres:.3g} m^3, more than random close packing ({RCP}) of the {v_free:.3g} m^3 above the "
             f"layer in scene.container (radius {R:g} m, height {H:g} m)")


def check_insertion(cfg) -> None:
    """Before any compile (and before inserting): does random insertion's column at
    initial.fill_fraction fit below the lid? The column of ``dem.geometry.random_insertion``
    above ``packing.insertion_floor``. Not part of :func:`validate` (a scene whose spheres are
    placed by hand never inserts); ``vigs validate``, ``run`` and ``pack`` call it, and
    ``packing.initial_state`` before inserting. ``cfg``: a Config, Sections or mapping."""
    s = _sections(cfg)
    sc, ini = s.scene, s.initial
    if ini.packing:
        return   # a saved packing is not inserted
    n, d, R, H = sc.particles.count, sc.particles.diameter, sc.container.radius, sc.container.height
    r = d / 2
    v_spheres = n * math.pi * d**3 / 6.0
    floor = sc.wall.height + r + 0.1 * d if sc.wall.enabled else 0.0
    column = v_spheres / (ini.fill_fraction * math.pi * R**2) + 2 * r
    top = floor + r + column + r
    _require(top <= H * (1 + 1e-9), "scene.container.height", H,
             f">= {top:.4g} m, the top of random insertion's column of {n} spheres at initial.fill_fraction = "
             f"{ini.fill_fraction} (raise initial.fill_fraction up to 0.35, or the height, or use a saved "
             "initial.packing)")


# the immersed-boundary blends (fluid/ib_step.py); the last two are diagnostics
FORCINGS = ("cfdem", "consistent", "implicit", "cfdem_full", "consistent_body")


def validate_fluid(s: Sections) -> None:
    """Fluid limits: grid fits the container, explicit viscous and advective stability."""
    fl, c = s.fluid, s.scene.container
    _require(fl.model in ("resolved", "unresolved"), "fluid.model", fl.model,
             "'resolved' (immersed boundaries) or 'unresolved' (volume-averaged CFD-DEM)")
    if fl.model == "unresolved":
        validate_unresolved(s)
    else:
        _require(fl.added_mass == 0.0, "fluid.added_mass", fl.added_mass,
                 "0 with fluid.model 'resolved' (the resolved liquid carries its added mass itself)")
    _require(fl.density > 0, "fluid.density", fl.density, "> 0")
    _require(fl.viscosity > 0, "fluid.viscosity", fl.viscosity, "> 0 (kinematic, m^2/s)")
    _require(fl.cells_per_diameter >= 2, "fluid.cells_per_diameter", fl.cells_per_diameter, ">= 2")
    _require(fl.coupling_interval >= 1, "fluid.coupling_interval", fl.coupling_interval, ">= 1")
    _require(1 <= fl.ib_iterations <= 8, "fluid.ib_iterations", fl.ib_iterations, "in [1, 8]")
    _require(fl.ib_forcing in FORCINGS, "fluid.ib_forcing", fl.ib_forcing,
             "one of " + ", ".join(repr(f) for f in FORCINGS) + " (docs/ib_time_consistency.md)")
    _require(0.001 <= fl.ib_sigma_ref <= 1.0, "fluid.ib_sigma_ref", fl.ib_sigma_ref,
             "in [0.001, 1] (calibrated: 0.035, docs/ib_time_consistency.md)")
    _require(1 <= fl.ib_solver_iterations <= 100, "fluid.ib_solver_iterations", fl.ib_solver_iterations,
             "in [1, 100] (PCG iterations of ib_forcing 'implicit')")
    if fl.ib_forcing == "implicit":
        _require(fl.ib_iterations == 1, "fluid.ib_iterations", fl.ib_iterations,
                 "1 with ib_forcing 'implicit' (it solves the correction with the pressure in one pass)")
        _require(not fl.ddt_voidfraction, "fluid.ddt_voidfraction", fl.ddt_voidfraction,
                 "false with ib_forcing 'implicit'")
    _require(fl.ib_forcing == "implicit" or not fl.ib_solver_warm_start, "fluid.ib_solver_warm_start",
             fl.ib_solver_warm_start, "false unless fluid.ib_forcing is 'implicit' (the only iterative correction)")
    _require(fl.layer in ("spheres", "porous"), "fluid.layer", fl.layer,
             "'spheres' (resolved) or 'porous' (a Darcy-Forchheimer slab, fluid/porous.py)")
    if fl.layer == "porous":
        _require(s.scene.wall.enabled, "fluid.layer", fl.layer, "'spheres' unless scene.wall.enabled (no layer)")
        _require(fl.ib_forcing == "implicit", "fluid.ib_forcing", fl.ib_forcing,
                 "'implicit' with fluid.layer 'porous' (the slab's resistance is solved with the pressure)")
    _require(len(fl.layer_ergun) == 2 and all(0 < k < 1e4 for k in fl.layer_ergun), "fluid.layer_ergun",
             fl.layer_ergun, "two constants (A, B) in (0, 1e4) (Ergun: 150, 1.75)")
    _require(fl.force_timing in ("start", "end"), "fluid.force_timing", fl.force_timing,
             "'start' (cfdemSolverIB) or 'end' (fluid/ib_step.py)")
    _require(1 <= fl.advection_substeps <= 64, "fluid.advection_substeps", fl.advection_substeps, "in [1, 64]")
    _require(fl.advection_cfl == 0 or 0.05 <= fl.advection_cfl <= 1.0, "fluid.advection_cfl", fl.advection_cfl,
             "0 (a fixed count) or in [0.05, 1] (the CFL of one adaptive advective sub-step)")
    _require(1 <= fl.substeps <= fl.coupling_interval, "fluid.substeps", fl.substeps,
             f"in [1, fluid.coupling_interval = {fl.coupling_interval}]")
    _require(0 < fl.max_cfl <= 5.0, "fluid.max_cfl", fl.max_cfl,
             "in (0, 5] (the advecting velocity is capped at CFL 0.5, fluid/navier_stokes.py)")
    _require(fl.field_rate >= 0, "fluid.field_rate", fl.field_rate, ">= 0")
    dx = fluid_cell_size(s)
    ny = c.height / dx
    if fl.model == "resolved":
        _require(abs(ny - round(ny)) < 1e-6 * ny, "scene.container.height", c.height,
                 f"a multiple of the fluid cell d/cells_per_diameter = {dx:g} m (the lids are cell faces)")
    dt_f = s.time.dt * fl.coupling_interval / fl.substeps
    visc = fl.viscosity * dt_f / dx**2
    _require(visc <= 1.0 / 6.0, "fluid.coupling_interval", fl.coupling_interval,
             f"such that nu dt_f / dx^2 <= 1/6 (explicit viscous limit; now {visc:.3g} at dt_f = {dt_f:g} s, "
             f"dx = {dx:g} m)")
    v = 2.0 * math.pi * s.vibration.frequency * s.vibration.amplitude
    cfl = v * dt_f / dx
    _require(cfl <= 0.5, "fluid.coupling_interval", fl.coupling_interval,
             f"such that the layer's CFL 2 pi f a dt_f / dx <= 0.5 (the explicit TVD bound; now {cfl:.3g}: "
             f"lower it or time.dt, or coarsen the grid)")


def validate_unresolved(s: Sections) -> None:
    """The unresolved tier's own ranges: cells large enough to average over (>= 2 d; the
    closures are laws of a suspension, not of one sphere's wake), a container of at least 4
    cells across and high (the staircase wall and the layer need room), a known closure,
    and none of the resolved keys that mean nothing here."""
    from ..fluid.drag import CLOSURES

    fl, c, d = s.fluid, s.scene.container, s.scene.particles.diameter
    _require(fl.drag in CLOSURES, "fluid.drag", fl.drag, f"one of {', '.join(CLOSURES)} (fluid/drag.py)")
    _require(0.0 <= fl.added_mass <= 1.0, "fluid.added_mass", fl.added_mass,
             "in [0, 1] (C_a; 0.5 for an isolated sphere)")
    _require(2.0 <= fl.cell_diameters <= 8.0, "fluid.cell_diameters", fl.cell_diameters,
             "in [2, 8] particle diameters (below 2 d a cell averages over too few spheres for a "
             "closure: use fluid.model 'resolved')")
    dx = fluid_cell_size(s)
    _require(dx >= 1.9 * d, "fluid.cell_diameters", fl.cell_diameters,
             f"a cell of >= 1.9 d after rounding to the container's height (now {dx / d:.3g} d)")
    across = math.ceil(2.0 * c.radius / dx - 1e-6)
    _require(across >= 4 and round(c.height / dx) >= 4, "fluid.cell_diameters", fl.cell_diameters,
             f"cells that give at least 4 x 4 over the container (diameter x height); cells of {dx:g} m give "
             f"{across} x {round(c.height / dx)} (the advection stencil reads 3 cells beyond each one)")
    _require(fl.layer == "spheres", "fluid.layer", fl.layer,
             "'spheres' with fluid.model 'unresolved' (the layer's spheres enter its volume fraction)")
    _require(fl.ib_forcing == "cfdem" and fl.ib_iterations == 1 and fl.substeps == 1 and fl.advection_substeps == 1
             and not fl.ddt_voidfraction and not fl.ib_solver_warm_start, "fluid.model", fl.model,
             "'resolved' for the immersed-boundary keys (ib_forcing, ib_iterations, substeps, "
             "advection_substeps, ddt_voidfraction, ib_solver_warm_start)")
