# One floor of an office block after an earthquake, 30 x 30 m: rooms of 3.5-7 m off corridors
# 2 m wide, interior walls 15 cm thick and 2.5 m high with 1.4 m doorways, a fifth of the
# doors shut, some walls between rooms broken through with their debris on the floor, and
# furniture and rubble in the rooms. Walls block the lidar and the radio (disk + line of sight).
#
#   usar-swarm run configs/building_30x30.yaml --until-coverage 0.95 --time-limit 900
run:
  name: building30
  seed: 1
  mode: lockstep
  duration_s: 900
world:
  kind: building
  size_m: [30, 30]
  wall_height_m: 2.5
  building:
    room_size_m: [3.5, 7.0]
    corridor_width_m: 2.0
    corridor_spacing_m: 14.0
    door_width_m: 1.4
    door_closed_share: 0.2
    collapse_share: 0.15
    clutter: 0.06
robots:
  count: 3
  model: jackal
  start: bottom_left
comm:
  model: disk_los
  range_m: 10.0
agent:
  slam:  # small rooms and corridors: finer ICP points, corridors held along their free axis only
    fine_source_on_few_points: true
    degenerate_policy: hold
