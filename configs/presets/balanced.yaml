# Accuracy preset "balanced": DEM dt = t_c/20, fluid grid d/5, a fluid step every 8 DEM
# steps (dt_f ~ 1.6e-4 s at Table I materials), float32. Measured cost and error:
# docs/speed_accuracy.md. Analysis: `vigs analyze` defaults (Voronoi d/6).
dt_per_collision: 20
config:
  fluid: {cells_per_diameter: 5, coupling_interval: 8}
  precision: float32
# Measured on the demo scenes (2026-12-14): dry 35 wall s per simulated s, PDFs at the
# noise floor; immersed 149 s/s, but E_TK mean 69 % below the finest reference (d/10 at
# coupling 5; against the coarser d/6 reference at coupling 15 it was within 0.8 %, an
# agreement of two under-resolved settings), force PDF 0.20 from it. For the immersed
# bed's energy use `accurate`.
