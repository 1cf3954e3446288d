# triangle.yaml (Example 2.1) with an imperfect sensor: Gaussian noise on every sensed position
# (std 0.02 m + 0.01 m per metre of range, per axis), detections that fail more often with range
# (p = 0.95 at 0 m falling to 0.6 at the 5 m range: about 0.88 at the triangle's 1 m sides) and a
# 0.1 s latency. Seeded: the same seed gives the same sensing events in the batch simulator.
name: triangle_noisy
dimension: 2
duration: 40.0                  # [s]
stale_timeout: 1.0              # [s]
robots:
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
sensing:
  noise_std: 0.02               # [m] per axis
  noise_std_per_m: 0.01         # [m/m]
  p_near: 0.95
  p_far: 0.6
  latency: 0.1                  # [s]
  seed: 7
rates: {control_hz: 20.0, leader_hz: 20.0, sensor_hz: 20.0, monitor_hz: 10.0}
