# Default scene of `vigs run`: a reduced dry bed (Table I materials and vibration,
# 300 spheres in a 4 cm-radius cylinder). Finishes in about 2 minutes on 2 cores
# and fluidises within the first few cycles.
scene:
  particles: {count: 300, diameter: 0.01}
  container: {radius: 0.04, height: 0.2}
  wall: {enabled: true, height: 0.02}
vibration: {amplitude: 0.01, frequency: 50.0}
time: {dt: 1.0e-5, duration: 1.0}
output: {snapshot_rate: 400.0, series_interval: 1.0e-4, chunk_snapshots: 20}
initial: {seed: 0, fill_fraction: 0.3, settle_ke: 1.0e-8, settle_max_time: 1.0}
precision: float32
