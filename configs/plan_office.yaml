# A floor plan brought from elsewhere: walls extruded from a ROS map_server map. This one is the
# map robot r3 saved in a building_30x30 run (maps/r3.yaml + .pgm); its walls become 2.5 m wall
# boxes, its unknown cells are solid, so the world is the part of the floor r3 had seen.
# Any map_server pair works, or a PNG with plan.resolution_m.
#
#   usar-swarm run configs/plan_office.yaml --until-coverage 0.95 --time-limit 900
run:
  name: plan_office
  seed: 1
  mode: lockstep
  duration_s: 900
world:
  kind: plan
  wall_height_m: 2.5
  plan:
    image: plans/office_floor.yaml
robots:
  count: 3
  model: jackal
  start: bottom_left
comm:
  model: disk_los
  range_m: 10.0
