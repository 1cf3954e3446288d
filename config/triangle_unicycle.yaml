# Example 2.1 (Figure 1) with differential-drive robots: the triangle of triangle.yaml, every
# robot a unicycle tracking its reference through a look-ahead point 0.2 m ahead of its body
# (Corollary 2.1's look-ahead: rho_i settles at 0.2 m). Each robot places the neighbours it senses
# around its own reference (formation_core.simulate.place_relative), so the references reach the
# triangle exactly and the bodies trail them by the look-ahead, all facing the same way.
name: triangle_unicycle
dimension: 2
duration: 40.0                  # [s]
stale_timeout: 1.0              # [s]
robots:                         # the start of triangle.yaml; headings default to the path's direction at s0(0)
  - {id: 1, initial_position: [0.4, -0.3], sensing_range: 5.0, alpha: 1.0}
  - {id: 2, initial_position: [0.1, 0.8], sensing_range: 5.0, alpha: 1.0}
  - {id: 3, initial_position: [-0.7, -0.2], sensing_range: 5.0, alpha: 1.0}
formation:
  shape: regular_polygon
  side: 1.0                     # [m]
  pairs: all
  weight: 1.0
  leader_weight: 1.0            # a_i0 = 1 / sqrt(3) [m]
leader:
  path: {type: sinusoid, origin: [0.0, 0.0], amplitude: 1.0, period: 8.0}
  s0_initial: 0.0
  c0: 0.2                       # [m/s]
  alpha0: 1.0                   # [1/m]
reference: {c: 0.5}             # [1/s]
robot_model:
  type: unicycle
  tracking_gain: 1.0            # [1/s], gain of the look-ahead point
  max_speed: 0.5                # [m/s]
  max_accel: 1.0                # [m/s^2], forward speed rate
  look_ahead: 0.2               # [m]
  max_turn_rate: 2.0            # [rad/s]
rates: {control_hz: 20.0, leader_hz: 20.0, sensor_hz: 20.0, monitor_hz: 10.0}
