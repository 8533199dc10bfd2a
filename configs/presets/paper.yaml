# Accuracy preset "paper": the paper's Table I numerics - DEM dt = t_c/40 (1e-5 s at
# Table I materials and vibration), fluid grid d/8, a fluid step every 15 DEM steps,
# float32. Measured cost and error: docs/speed_accuracy.md.
dt_per_collision: 40
config:
  fluid: {cells_per_diameter: 8, coupling_interval: 15}
  precision: float32
# Measured: on the paper scene (R = 7.5 cm) d/8 with 15 steps per fluid step runs; on the
# reduced demo_vigs scene (R = 4 cm) it exceeds fluid.max_cfl at t = 0.05 s and the guard
# stops it (docs/speed_accuracy.md). On that scene coupling 15 also underestimates the
# bed's energy about 2x (1.8-2.3x at d/4-d/6) against coupling 5 at the same grid: use
# `accurate` there.
