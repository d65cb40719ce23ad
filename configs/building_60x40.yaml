# A larger, non-square floor (60 x 40 m): a grid of corridors, more rooms, the same rules as
# building_30x30.yaml.
#
#   usar-swarm run configs/building_60x40.yaml --until-coverage 0.95 --time-limit 2400
run:
  name: building60x40
  seed: 1
  mode: lockstep
  duration_s: 2400
world:
  kind: building
  size_m: [60, 40]
  wall_height_m: 2.5
  building:
    room_size_m: [3.5, 8.0]
    corridor_width_m: 2.0
    corridor_spacing_m: 16.0
    door_width_m: 1.4
    door_closed_share: 0.25
    collapse_share: 0.2
    clutter: 0.08
robots:
  count: 4
  model: jackal
  start: bottom_left
comm:
  model: disk_los
  range_m: 10.0
agent:
  slam:  # small rooms and corridors: finer ICP points, corridors held along their free axis only
    fine_source_on_few_points: true
    degenerate_policy: hold
