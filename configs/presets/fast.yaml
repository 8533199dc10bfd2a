# Accuracy preset "fast": apply with `vigs run CONFIG --preset fast` (or `preset: fast` in a sweep).
# DEM dt = t_c/10 (the validated limit, rounded down to divide the series interval:
# 0.83 t_c/10 at Table I), fluid grid d/3, a fluid step every 5 DEM steps
# (dt_f ~ 1.7e-4 s at Table I materials), float32. Measured cost and error against the
# finest settings: docs/speed_accuracy.md. Analysis: `vigs analyze --voronoi-directions 256`.
dt_per_collision: 10
config:
  fluid: {cells_per_diameter: 3, coupling_interval: 5}
  precision: float32
# Measured on the demo scenes (2026-12-14): dry 38 wall s per simulated s, PDFs at the
# noise floor; immersed 105 s/s, E_TK mean 85 % off the finest reference (d/10 at coupling
# 5), force PDF 0.23 from it: for exploring only.
