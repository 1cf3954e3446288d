# Figure 2 (a) on physical bodies: hexagon_global.yaml's six robots and hexagon (side 1.0, every
# pair, ranges 2.6 m), each robot a differential-drive body in one MuJoCo world (a 2 kg chassis,
# two driven wheels of radius 0.033 m with 0.6 N m motors, a caster, a floor with friction 1). The
# robots steer their bodies as they would a real base: a Twist on cmd_vel from the unicycle
# model's look-ahead law, odometry back (the robot node's external plant). The bodies trail their
# references by about the look-ahead, all in the direction of travel, so F of the bodies' true
# positions still falls to 0 (Corollary 2.1: bounded tracking errors).
name: hexagon_mujoco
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
reference: {c: 0.1}             # [1/s]
robot_model: {type: unicycle, tracking_gain: 1.0, max_speed: 0.5, max_accel: 1.0, look_ahead: 0.2, max_turn_rate: 2.0}
rates: {control_hz: 20.0, leader_hz: 20.0, sensor_hz: 20.0, monitor_hz: 10.0}
world:
  engine: mujoco
  timestep: 0.002               # [s]: 25 physics steps per control period
  base: diff_drive
  chassis: {half_length: 0.10, half_width: 0.08, half_height: 0.03, mass: 2.0}
  wheels: {radius: 0.033, width: 0.02, separation: 0.2, mass: 0.15, max_torque: 0.6, max_speed: 30.0, gain: 0.25,
           friction: 1.0}
  floor_friction: 1.0
