# Section 3.3's social potential on Example 2.1's start (triangle.yaml): three robots, each
# attracted to and repelled by every robot it senses (spacing 1.0 m, cut off at its 2.5 m range)
# plus a weak tether to the virtual leader (leader_gain 0.1), on the sinusoid of Figure 1. Three
# equal pair potentials have one minimum up to rotation, an equilateral triangle; the tether
# pulls it in slightly (sides about 0.996 m). The integration test
# tests/integration/test_local_law_graph.py runs it as a ROS graph and checks that it ends where
# the batch simulator ends.
name: triangle_local
dimension: 2
duration: 30.0
stale_timeout: 1.0
law:
  type: social_potential
  spacing: 1.0                  # [m]
  repulsion_width: 0.5          # [m]
  gain: 1.0
  taper: 0.2
  leader_gain: 0.1
robots:
  - {id: 1, initial_position: [0.4, -0.3], sensing_range: 2.5, alpha: 1.0}
  - {id: 2, initial_position: [0.1, 0.8], sensing_range: 2.5, alpha: 1.0}
  - {id: 3, initial_position: [-0.7, -0.2], sensing_range: 2.5, alpha: 1.0}
formation:
  shape: regular_polygon        # what F and the class are measured against
  side: 1.0
  pairs: all
  weight: 1.0
  leader_weight: 1.0
leader:
  path: {type: sinusoid, origin: [0.0, 0.0], amplitude: 1.0, period: 8.0}
  s0_initial: 0.0
  c0: 0.2
  alpha0: 1.0
reference: {c: 0.5}
robot_model: {type: single_integrator, tracking_gain: 2.0, max_speed: 1.0}
rates: {control_hz: 20.0, leader_hz: 20.0, sensor_hz: 20.0, monitor_hz: 10.0}
