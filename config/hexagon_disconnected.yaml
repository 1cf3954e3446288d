# Figure 2 (c): disconnected components. The hexagon of hexagon_global.yaml, but robots 0, 1, 2
# start about 6 m from robots 3, 4, 5, farther apart than any sensing range (2.6 m). No robot
# ever senses the other group, so each group settles into its own part of the hexagon (three
# consecutive vertices), the cross-group terms of F are never reduced, and the sensing digraph
# keeps two weak components.
name: hexagon_disconnected
dimension: 2
duration: 40.0                  # [s]
stale_timeout: 1.0              # [s]
robots:
  - {id: 0, initial_position: [-2.4, 0.6], sensing_range: 2.6, alpha: 1.0}
  - {id: 1, initial_position: [-3.3, 0.9], sensing_range: 2.6, alpha: 1.0}
  - {id: 2, initial_position: [-3.7, -0.2], sensing_range: 2.6, alpha: 1.0}
  - {id: 3, initial_position: [3.1, -0.7], sensing_range: 2.6, alpha: 1.0}
  - {id: 4, initial_position: [3.9, 0.1], sensing_range: 2.6, alpha: 1.0}
  - {id: 5, initial_position: [3.4, 0.9], sensing_range: 2.6, alpha: 1.0}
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
reference: {c: 0.1}             # [1/s]
robot_model: {type: single_integrator, tracking_gain: 2.0, max_speed: 1.0}
rates: {control_hz: 20.0, leader_hz: 20.0, sensor_hz: 20.0, monitor_hz: 10.0}
