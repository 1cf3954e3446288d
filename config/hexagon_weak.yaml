# Figure 2 (b): one weakly connected component. The hexagon of hexagon_global.yaml, but only
# robot 0 has a long sensor (2.6 m, above the 2.0 m diameter); robots 1-5 see 1.2 m, less than
# the hexagon's diagonal sqrt(3) m, so they only ever sense their two ring neighbours. Robot 0
# sees everyone, one way: the digraph is asymmetric and stays one weak component (the ring
# alone is sensed both ways), but the diagonal pairs among robots 1-5 are sensed by nobody.
# Robot 0 is the only one working on its diagonals, and the group settles in a distorted
# hexagon (ring sides 1.0 m, F about 0.36 m^4 from 0.67 m^4): global formation keeping fails.
name: hexagon_weak
dimension: 2
duration: 40.0                  # [s]
stale_timeout: 1.0              # [s]
robots:
  - {id: 0, initial_position: [0.9, 0.55], sensing_range: 2.6, alpha: 1.0}
  - {id: 1, initial_position: [-0.05, 1.05], sensing_range: 1.2, alpha: 1.0}
  - {id: 2, initial_position: [-0.8, 0.45], sensing_range: 1.2, alpha: 1.0}
  - {id: 3, initial_position: [-0.9, -0.55], sensing_range: 1.2, alpha: 1.0}
  - {id: 4, initial_position: [0.05, -0.95], sensing_range: 1.2, alpha: 1.0}
  - {id: 5, initial_position: [0.85, -0.45], sensing_range: 1.2, alpha: 1.0}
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
