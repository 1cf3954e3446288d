# Robots that must spread out through each other: nine robots packed 0.4 m apart in a 3 x 3 block,
# labels shuffled (seed 3), whose target is the 3 x 3 grid of 1 m. Most robots must pass others to
# reach their own cell. With `safety` (D = 0.25 m) no two come closer than D at any tick and the team
# still forms (F of the references 378 -> 7e-28 m^4); without it the closest approach is 0.03 m.
name: dense_spread
dimension: 2
duration: 40.0                  # [s]
stale_timeout: 1.0              # [s]
robots:
  - {id: 0, initial_position: [0.0, 0.4], sensing_range: 4.0, alpha: 1.0}
  - {id: 1, initial_position: [-0.4, -0.4], sensing_range: 4.0, alpha: 1.0}
  - {id: 2, initial_position: [0.4, -0.4], sensing_range: 4.0, alpha: 1.0}
  - {id: 3, initial_position: [0.0, -0.4], sensing_range: 4.0, alpha: 1.0}
  - {id: 4, initial_position: [0.0, 0.0], sensing_range: 4.0, alpha: 1.0}
  - {id: 5, initial_position: [-0.4, 0.4], sensing_range: 4.0, alpha: 1.0}
  - {id: 6, initial_position: [0.4, 0.0], sensing_range: 4.0, alpha: 1.0}
  - {id: 7, initial_position: [-0.4, 0.0], sensing_range: 4.0, alpha: 1.0}
  - {id: 8, initial_position: [0.4, 0.4], sensing_range: 4.0, alpha: 1.0}
formation:
  shape: positions
  targets:                      # [m; leader frame]
    0: [-1.0, -1.0]
    1: [0.0, -1.0]
    2: [1.0, -1.0]
    3: [-1.0, 0.0]
    4: [0.0, 0.0]
    5: [1.0, 0.0]
    6: [-1.0, 1.0]
    7: [0.0, 1.0]
    8: [1.0, 1.0]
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
