# Wang, Wei & An (2023), Table I, dry vibrated bed (VDGS), as run with LIGGGHTS.
# Axis of the cylinder along Y (gravity -Y); bottom lid at y = 0.
scene:
  particles: {count: 800, diameter: 0.01}
  container: {radius: 0.075, height: 0.2}     # sealed, static, no-slip
  wall: {enabled: true, height: 0.02}         # permeable layer of spheres, mean centre 2 d
  neighbor: {skin: 0.003, capacity_multiplier: 1.3}   # 0.3 d: fastest measured (BENCHMARKS.md)
  rolling_model: cdt                          # LIGGGHTS rolling_friction cdt
  limit_force: false                          # LIGGGHTS default
  tangential_damping: true                    # LIGGGHTS default
  count_split_height: 0.05                    # 5 d, paper Fig. 8
material:                                     # same for spheres, layer and walls
  density: 2500.0
  youngs_modulus: 5.0e+7
  poisson_ratio: 0.45
  restitution: 0.95
  friction: 0.5
  rolling_friction: 0.03
vibration: {amplitude: 0.01, frequency: 50.0} # Gamma = a (2 pi f)^2 / g = 100.6
gravity: 9.81
time: {dt: 1.0e-5, duration: 3.0}             # dt = t_c/40 at 3.14 m/s
output:
  snapshot_rate: 400.0                        # Hz, as in the paper
  series_interval: 1.0e-4                     # s, E_TK and collision counts
  chunk_snapshots: 20
initial: {seed: 0, fill_fraction: 0.25, settle_ke: 1.0e-8, settle_max_time: 1.5}
precision: float32
