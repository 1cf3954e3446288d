# Section 3.3's inverse approach on Figure 2 (a)'s hexagon: the start and ranges (2.6 m) of
# hexagon_global.yaml, but every robot runs the social potential (formation_core/potentials.py)
# over every robot it senses instead of descending F. Pairs attract beyond the 1.0 m spacing,
# repel below it, and the energy is cut off smoothly at each robot's range. The group stays
# together and collision-free (closest approach about 0.75 m) but does not form the hexagon: six
# robots that all attract each other pack into a pentagon around a centre robot (nearest
# distances 0.81 m and 0.95 m), so the sensing class is global while F grows from 1.42 to about
# 33 m^4. The formation below is what F and the class are measured against; it does not steer.
# config/sweep_hexagon.yaml maps both laws over range and initial spread from this file.
name: hexagon_local
dimension: 2
duration: 40.0                  # [s]
stale_timeout: 1.0              # [s]
law:
  type: social_potential
  spacing: 1.0                  # [m] pair equilibrium = the hexagon's side
  repulsion_width: 0.5          # [m]
  gain: 1.0
  taper: 0.2                    # the cut-off tapers over the last 20 % of each range
  leader_gain: 0.0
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
robot_model: {type: single_integrator, tracking_gain: 2.0, max_speed: 1.0}
rates: {control_hz: 20.0, leader_hz: 20.0, sensor_hz: 20.0, monitor_hz: 10.0}
