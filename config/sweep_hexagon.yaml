# When does Figure 2's hexagon survive limited sensing? Both coordination laws over the sensing
# range (uniform, as a multiple of the hexagon's 2.0 m diameter) and the initial spread (Gaussian
# start noise around the target hexagon, std as a multiple of the diameter), 3 seeds per cell:
# 11 x 7 x 2 laws x 3 seeds = 462 cases of 30 s (about 80 s of CPU in all; see config/README.md).
# Run: ./formation sweep config/sweep_hexagon.yaml --out runs/sweep_hexagon
# Writes results.csv (one row per case) and phase_diagram.png/.svg. Schema: config/README.md.
name: sweep_hexagon
scenarios:
  hexagon: hexagon_local.yaml     # formation, leader, rates and robot model; law, start, ranges are swept
laws:
  gradient: {type: gradient}      # Sec. 2: descend the sensed terms of F
  local:                          # Sec. 3.3: social potential cut off at each range
    type: social_potential
    spacing: 1.0
    repulsion_width: 0.5
    gain: 1.0
    taper: 0.2
sampling: grid
delta_over_size: [0.25, 0.45, 0.55, 0.65, 0.75, 0.85, 0.95, 1.05, 1.15, 1.3, 1.5]
spread: [0.02, 0.05, 0.1, 0.2, 0.3, 0.45, 0.6]
seeds: 3
seed: 20240617
start: target
duration: 30.0                    # [s] per case
perfect_tracking: true            # Theorem 2.1's setting, where Sec. 3.1's certificate is exact
tracking_bound: 0.0               # [m]
converge_threshold: 1.0e-3
