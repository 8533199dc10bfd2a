# Demo sweep of `vigs sweep`: amplitude x frequency on the 300-sphere demo bed
# (configs/demo.yaml), 2 x 2 = 4 cases of 0.3 s each, run as one vmapped batch.
#   vigs sweep configs/sweep_demo.yaml -o sweep_demo.h5   # also writes sweep_demo.csv
# A few minutes on 2 CPU cores (time measured in README.md). For CPU sweeps,
# XLA_FLAGS=--xla_force_host_platform_device_count=<cores> splits the batch over the cores.
base: demo
overrides: {time: {duration: 0.3}}
grid:
  vibration.amplitude: [0.006, 0.010]
  vibration.frequency: [40.0, 50.0]
batch_size: 4
window_from: 0.15
store_particles: false
