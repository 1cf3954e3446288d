# Example 2.1 and Figure 1: three robots keep a unit equilateral triangle whose mid-point is the
# virtual leader, while the leader follows a sinusoid. F has the three side terms and the three
# robot-to-leader terms (a_i0^2 = 1/3), every one with weight 1. Sensing ranges cover the whole
# formation, so the sensing digraph is complete (global) throughout.
name: triangle
dimension: 2
duration: 40.0                  # [s]
stale_timeout: 1.0              # [s]
robots:                         # perturbed start around the leader at the origin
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
robot_model: {type: single_integrator, tracking_gain: 2.0, max_speed: 1.0}
rates: {control_hz: 20.0, leader_hz: 20.0, sensor_hz: 20.0, monitor_hz: 10.0}
