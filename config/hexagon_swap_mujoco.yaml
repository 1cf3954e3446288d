# hexagon_swap.yaml on physical bodies: robots 0 and 3 start on each other's vertices and must
# cross the centre head-on, as differential-drive bodies in one MuJoCo world (hexagon_mujoco.yaml's
# bodies). With `safety` each robot filters its command to its body on what it senses
# (formation_core.external_base.filtered_base_command), and the bodies never touch; without it
# they collide (`formation batch` counts the periods in contact, `world.contact_periods`).
name: hexagon_swap_mujoco
dimension: 2
duration: 40.0                  # [s]
stale_timeout: 1.0              # [s]
robots:
  - {id: 0, initial_position: [-1.0, 0.0], sensing_range: 2.6, alpha: 1.0}
  - {id: 1, initial_position: [0.5, 0.8660254], sensing_range: 2.6, alpha: 1.0}
  - {id: 2, initial_position: [-0.5, 0.8660254], sensing_range: 2.6, alpha: 1.0}
  - {id: 3, initial_position: [1.0, 0.0], sensing_range: 2.6, alpha: 1.0}
  - {id: 4, initial_position: [-0.5, -0.8660254], sensing_range: 2.6, alpha: 1.0}
  - {id: 5, initial_position: [0.5, -0.8660254], sensing_range: 2.6, alpha: 1.0}
formation:
  shape: regular_polygon
  side: 1.0                     # [m]
  pairs: all
  weight: 1.0
  leader_weight: 0.0
leader:
  path: {type: straight_line, start: [0.0, 0.0], direction: [1.0, 0.0]}
  s0_initial: 0.0
  c0: 0.05                      # [m/s]
  alpha0: 1.0                   # [1/m]
reference: {c: 0.5}             # [1/s]
robot_model: {type: unicycle, tracking_gain: 1.0, max_speed: 0.5, max_accel: 1.0, look_ahead: 0.2, max_turn_rate: 2.0}
rates: {control_hz: 20.0, leader_hz: 20.0, sensor_hz: 20.0, monitor_hz: 10.0}
safety: {radius: 0.4, gain: 2.0}  # D [m] (the bodies' circles touch at 0.30 m), gamma [1/s] <= max_accel / max_speed
world:
  engine: mujoco
  timestep: 0.002               # [s]
  base: diff_drive
