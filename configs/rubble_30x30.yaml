# A collapsed structure's debris field, 30 x 30 m: slabs resting on debris, fallen beams,
# masonry chunks and rubble piles heaped together over a quarter of the floor, with passages
# of 0.85 m between heaps (the Jackal is 0.67 m across).
#
#   usar-swarm run configs/rubble_30x30.yaml --until-coverage 0.95 --time-limit 1200
run:
  name: rubble30
  seed: 1
  mode: lockstep
  duration_s: 1200
world:
  kind: rubble
  size_m: [30, 30]
  rubble:
    density: 0.25
    passage_width_m: 0.85
robots:
  count: 3
  model: jackal
  start: bottom_left
comm:
  model: disk_los
  range_m: 5.0
