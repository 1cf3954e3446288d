# Robots that must pass through each other: the hexagon of hexagon_global.yaml with robots 0 and 3
# started on each other's vertices. F depends only on distances, and no isometry maps this start
# onto the target (it would fix robots 1, 2, 4 and 5), so robots 0 and 3 have to cross the centre
# head-on. With `safety` their bodies stay at least D = 0.3 m apart at every tick: the barrier
# holds the pair, the keep-right rule breaks the symmetric deadlock (formation_core.safety), and
# the team still forms. Without `safety` they pass closer than D.
name: hexagon_swap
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
robot_model: {type: single_integrator, tracking_gain: 2.0, max_speed: 1.0}
rates: {control_hz: 20.0, leader_hz: 20.0, sensor_hz: 20.0, monitor_hz: 10.0}
safety: {radius: 0.3, gain: 5.0}  # D [m], gamma [1/s]
