# A heterogeneous team on Figure 2 (a)'s hexagon (hexagon_global.yaml: side 1.0, every pair,
# ranges 2.6 m above the diameter): robots 0 and 1 are single integrators (the top-level model),
# 2 and 3 double integrators, 4 and 5 unicycles with a 0.2 m look-ahead. The coordination is
# model independent: the robots' bodies reach the hexagon (F of the true positions -> 0). The
# references do not all coincide with their bodies: a unicycle's leads its body by the
# look-ahead, so F of the references keeps the residual of those 0.2 m offsets.
name: hexagon_mixed
dimension: 2
duration: 40.0                  # [s]
stale_timeout: 1.0              # [s]
robots:
  - {id: 0, initial_position: [0.79, 0.44], sensing_range: 2.6, alpha: 1.0}
  - {id: 1, initial_position: [0.09, 0.88], sensing_range: 2.6, alpha: 1.0}
  - id: 2
    initial_position: [-0.84, 0.57]
    sensing_range: 2.6
    robot_model: {type: double_integrator, tracking_gain: 2.0, max_speed: 1.0, damping: 4.0, max_accel: 2.0}
  - id: 3
    initial_position: [-0.96, -0.63]
    sensing_range: 2.6
    robot_model: {type: double_integrator, tracking_gain: 2.0, max_speed: 1.0, damping: 4.0, max_accel: 2.0}
  - id: 4
    initial_position: [-0.07, -0.95]
    sensing_range: 2.6
    initial_heading: 0.0        # [rad], along the leader's path
    robot_model: {type: unicycle, tracking_gain: 1.0, max_speed: 0.5, max_accel: 1.0, look_ahead: 0.2,
                  max_turn_rate: 2.0}
  - id: 5
    initial_position: [0.88, -0.6]
    sensing_range: 2.6
    initial_heading: 1.5708     # [rad], facing +y: it has to turn onto the path
    robot_model: {type: unicycle, tracking_gain: 1.0, max_speed: 0.5, max_accel: 1.0, look_ahead: 0.2,
                  max_turn_rate: 2.0}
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
