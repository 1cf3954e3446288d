# Figure 2 (a): global formation keeping. Six robots, regular hexagon of side 1.0 (every pair in
# F, weight 1, no leader terms), start near the hexagon, and every sensing range (2.6 m) above
# the hexagon's diameter (2.0 m). The start satisfies Section 3.1's certificate
# (certificate.global_keeping_certificate: F(0) = 1.42 m^4, smallest margin 0.22 m with a 0.05 m
# tracking bound), so every pair stays sensed both ways and F -> 0.
name: hexagon_global
dimension: 2
duration: 40.0                  # [s]
stale_timeout: 1.0              # [s]
robots:
  - {id: 0, initial_position: [0.79, 0.44], sensing_range: 2.6, alpha: 1.0}
  - {id: 1, initial_position: [0.09, 0.88], sensing_range: 2.6, alpha: 1.0}
  - {id: 2, initial_position: [-0.84, 0.57], sensing_range: 2.6, alpha: 1.0}
  - {id: 3, initial_position: [-0.96, -0.63], sensing_range: 2.6, alpha: 1.0}
  - {id: 4, initial_position: [-0.07, -0.95], sensing_range: 2.6, alpha: 1.0}
  - {id: 5, initial_position: [0.88, -0.6], sensing_range: 2.6, alpha: 1.0}
formation:
  shape: regular_polygon
  side: 1.0                     # [m]
  pairs: all
  weight: 1.0
  leader_weight: 0.0
leader:
  path: {type: straight_line, start: [0.0, 0.0], direction: [1.0, 0.0]}
  s0_initial: 0.0
  c0: 0.1                       # [m/s]
  alpha0: 1.0                   # [1/m]
reference: {c: 0.1}             # [1/s]; c / control_hz stays below 1 / R of the hexagon's F
robot_model: {type: single_integrator, tracking_gain: 2.0, max_speed: 1.0}
rates: {control_hz: 20.0, leader_hz: 20.0, sensor_hz: 20.0, monitor_hz: 10.0}
