# A mixed team of physical bodies on Figure 2 (a)'s hexagon (hexagon_mujoco.yaml): robots 0, 2 and
# 4 are differential-drive bodies steered by the unicycle model's look-ahead law, robots 1, 3 and
# 5 holonomic bodies (a chassis driven in x, y and yaw by force-limited servos) steered by the
# single integrator's saturated velocity. One MuJoCo world holds them all, and F of the bodies'
# true positions falls as for one kind alone (Corollary 2.1: any dynamics with bounded tracking
# errors).
name: hexagon_mujoco_mixed
dimension: 2
duration: 40.0                  # [s]
stale_timeout: 1.0              # [s]
robots:
  - {id: 0, initial_position: [0.79, 0.44], sensing_range: 2.6, alpha: 1.0}
  - id: 1
    initial_position: [0.09, 0.88]
    sensing_range: 2.6
    robot_model: {type: single_integrator, tracking_gain: 2.0, max_speed: 0.5}
  - {id: 2, initial_position: [-0.84, 0.57], sensing_range: 2.6, alpha: 1.0}
  - id: 3
    initial_position: [-0.96, -0.63]
    sensing_range: 2.6
    robot_model: {type: single_integrator, tracking_gain: 2.0, max_speed: 0.5}
  - {id: 4, initial_position: [-0.07, -0.95], sensing_range: 2.6, alpha: 1.0}
  - id: 5
    initial_position: [0.88, -0.6]
    sensing_range: 2.6
    robot_model: {type: single_integrator, tracking_gain: 2.0, max_speed: 0.5}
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
robot_model: {type: unicycle, tracking_gain: 1.0, max_speed: 0.5, max_accel: 1.0, look_ahead: 0.2, max_turn_rate: 2.0}
rates: {control_hz: 20.0, leader_hz: 20.0, sensor_hz: 20.0, monitor_hz: 10.0}
world:
  engine: mujoco
  timestep: 0.002               # [s]
  base: diff_drive
  bases:                        # robot id: its body
    1: holonomic
    3: holonomic
    5: holonomic
  holonomic: {max_force: 20.0, max_torque: 2.0, gain: 40.0, yaw_gain: 2.0}
