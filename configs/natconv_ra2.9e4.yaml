# Wang, Wei & An (2023), Table II: natural convection matched to the dry bed (VDGS), Ra = 2.9e4.
# The beds' cylinder (R = 0.075 m, H = 0.2 m, axis along Y), heated from below.
# Ra = g beta dT L^3 / (nu kappa) with L = 0.15 m: 2.86e4; Pr = nu / kappa = 3.5e4 (Stokes flow).
name: natconv_ra2.9e4
container: {radius: 0.075, height: 0.2}
fluid:
  density: 995.3          # kg/m^3
  viscosity: 5.0          # dynamic, Pa s
  expansion: 3.1e-4       # 1/K
  diffusivity: 1.43e-7    # thermal, m^2/s
temperature: {bottom: 305.15, top: 303.15, side: 303.15}   # K
gravity: 9.81
length_scale: 0.15        # m, L of Ra
grid: {dx: 0.005}         # 31 x 40 x 31 cells (docs/natural_convection.md: grid check)
solver: {ib_passes: 2, cfl: 0.4, safety: 0.9}
steady: {tolerance: 1.0e-4, max_time: 5.0e+6, check_steps: 500}
analysis: {diameter: 0.01}   # m, the beds' d_p: centre positions are reported in d
precision: float64
