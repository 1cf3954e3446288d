# A swarm of 30: a 6 x 5 block of 0.5 m with shuffled labels (seed 3) forms a ring of 30 (side
# 0.6 m, every pair in F). With `safety` (D = 0.25 m) the closest approach over the run is D
# (0.2500 m) and F of the references falls from 1.5e5 to 1e-25 m^4; without it two robots come 0.01 m apart.
name: swarm_30
dimension: 2
duration: 40.0                  # [s]
stale_timeout: 1.0              # [s]
robots:
  - {id: 0, initial_position: [0.75, 1.0], sensing_range: 8.0, alpha: 1.0}
  - {id: 1, initial_position: [-0.25, 0.0], sensing_range: 8.0, alpha: 1.0}
  - {id: 2, initial_position: [-1.25, 0.0], sensing_range: 8.0, alpha: 1.0}
  - {id: 3, initial_position: [1.25, 1.0], sensing_range: 8.0, alpha: 1.0}
  - {id: 4, initial_position: [-1.25, 1.0], sensing_range: 8.0, alpha: 1.0}
  - {id: 5, initial_position: [1.25, 0.0], sensing_range: 8.0, alpha: 1.0}
  - {id: 6, initial_position: [0.25, -1.0], sensing_range: 8.0, alpha: 1.0}
  - {id: 7, initial_position: [-0.25, 0.5], sensing_range: 8.0, alpha: 1.0}
  - {id: 8, initial_position: [1.25, -0.5], sensing_range: 8.0, alpha: 1.0}
  - {id: 9, initial_position: [1.25, -1.0], sensing_range: 8.0, alpha: 1.0}
  - {id: 10, initial_position: [0.75, -1.0], sensing_range: 8.0, alpha: 1.0}
  - {id: 11, initial_position: [-0.75, 0.5], sensing_range: 8.0, alpha: 1.0}
  - {id: 12, initial_position: [-1.25, -1.0], sensing_range: 8.0, alpha: 1.0}
  - {id: 13, initial_position: [0.75, 0.5], sensing_range: 8.0, alpha: 1.0}
  - {id: 14, initial_position: [0.75, -0.5], sensing_range: 8.0, alpha: 1.0}
  - {id: 15, initial_position: [-0.75, 1.0], sensing_range: 8.0, alpha: 1.0}
  - {id: 16, initial_position: [0.25, 0.0], sensing_range: 8.0, alpha: 1.0}
  - {id: 17, initial_position: [1.25, 0.5], sensing_range: 8.0, alpha: 1.0}
  - {id: 18, initial_position: [0.75, 0.0], sensing_range: 8.0, alpha: 1.0}
  - {id: 19, initial_position: [0.25, 0.5], sensing_range: 8.0, alpha: 1.0}
  - {id: 20, initial_position: [-0.75, 0.0], sensing_range: 8.0, alpha: 1.0}
  - {id: 21, initial_position: [-0.25, -0.5], sensing_range: 8.0, alpha: 1.0}
  - {id: 22, initial_position: [0.25, -0.5], sensing_range: 8.0, alpha: 1.0}
  - {id: 23, initial_position: [-1.25, 0.5], sensing_range: 8.0, alpha: 1.0}
  - {id: 24, initial_position: [-1.25, -0.5], sensing_range: 8.0, alpha: 1.0}
  - {id: 25, initial_position: [-0.75, -1.0], sensing_range: 8.0, alpha: 1.0}
  - {id: 26, initial_position: [-0.25, 1.0], sensing_range: 8.0, alpha: 1.0}
  - {id: 27, initial_position: [-0.25, -1.0], sensing_range: 8.0, alpha: 1.0}
  - {id: 28, initial_position: [0.25, 1.0], sensing_range: 8.0, alpha: 1.0}
  - {id: 29, initial_position: [-0.75, -0.5], sensing_range: 8.0, alpha: 1.0}
formation:
  shape: regular_polygon
  side: 0.6
  pairs: all
  weight: 1.0
  leader_weight: 0.0
leader:
  path: {type: straight_line, start: [0.0, 0.0], direction: [1.0, 0.0]}
  s0_initial: 0.0
  c0: 0.05                      # [m/s]
  alpha0: 1.0                   # [1/m]
reference: {c: 0.5}             # [1/s]
robot_model: {type: single_integrator, tracking_gain: 2.0, max_speed: 1.0}
rates: {control_hz: 20.0, leader_hz: 20.0, sensor_hz: 20.0, monitor_hz: 10.0}
safety: {radius: 0.25, gain: 5.0}  # D [m], gamma [1/s]
