# The paper scene (paper_vigs.yaml) with the vibrating layer as what the paper calls it, "a
# permeable vibrating wall allowing only liquid passage": a slab of the layer's thickness and
# porosity moving with it, Darcy-Forchheimer resistance with Ergun's coefficients, solved with
# the pressure (fluid/porous.py, docs/coupling_factors.md "The layer as a porous slab").
# Resolved, the touching layer's throats are ~1 cell at d/8 and the liquid it displaces passes
# them at 20-150 m/s (the implicit correction's converged answer; the guard stops it).
scene:
  particles: {count: 800, diameter: 0.01}
  container: {radius: 0.075, height: 0.2}
  wall: {enabled: true, height: 0.02}
  neighbor: {skin: 0.003, capacity_multiplier: 1.3}
  rolling_model: cdt
  count_split_height: 0.05
material:
  density: 2500.0
  youngs_modulus: 5.0e+7
  poisson_ratio: 0.45
  restitution: 0.95
  friction: 0.5
  rolling_friction: 0.03
vibration: {amplitude: 0.01, frequency: 50.0, ramp_cycles: 2.0}
gravity: 9.81
time: {dt: 1.0e-5, duration: 3.0}
output:
  snapshot_rate: 400.0
  series_interval: 1.0e-4
  chunk_snapshots: 20
initial: {seed: 0, fill_fraction: 0.25, settle_ke: 1.0e-8, settle_max_time: 1.5}
fluid:
  enabled: true
  density: 1000.0
  viscosity: 1.0e-6
  cells_per_diameter: 8                       # dx = d/8 = 1.25 mm
  coupling_interval: 15                       # dt_f = 1.5e-4 s (Table I)
  layer: porous
  layer_ergun: [150.0, 1.75]                  # Ergun; the resolved touching layer's Stokes term is ~4x
  ib_forcing: implicit                        # the slab and the side wall solved with the pressure
  ib_solver_iterations: 3
  ib_solver_warm_start: true                  # from the last step's correction: 0.3 % rms velocity error, 4.4 % cold
  advection_substeps: 16                      # at most; ceil(CFL / 0.15) each step: at Table I's step E_TK
  advection_cfl: 0.15                         # 12 % above dt_f = 5e-5 s, 29 % with CFL 0.5 (docs/coupling_factors.md)
  max_cfl: 1.0                                # per advective sub-step
  field_rate: 50.0
precision: float32
