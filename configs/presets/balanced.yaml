# Accuracy preset "balanced": DEM dt = t_c/20, fluid grid d/5, a fluid step every 8 DEM
# steps (dt_f ~ 1.6e-4 s at Table I materials), float32. Measured cost and error:
# docs/speed_accuracy.md. Analysis: `vigs analyze` defaults (Voronoi d/6).
dt_per_collision: 20
config:
  fluid: {cells_per_diameter: 5, coupling_interval: 8}
  precision: float32
# Measured on the demo scenes: dry 35 wall s per simulated s, PDFs at the noise floor;
# immersed 305 s/s, E_TK mean within 0.8 % of the d/6 reference, force PDF 0.17 (floor 0.06).
