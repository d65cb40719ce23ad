# Three Jackals that share no frame: each starts at the origin of its own frame, turned its own
# way, and aligns its teammates' maps by registration over the radio (README, "Robots without
# a shared frame"). A 3 m mapping range makes exploring take driving. Run with
#   usar-swarm run configs/own_frames.yaml --until-coverage 0.95 --profile training
run:
  name: own_frames
  seed: 7
  mode: lockstep
  duration_s: 200
world:
  size_m: [16, 16]
  obstacles:
    density: 0.06
sensors:
  lidar:
    horizontal_resolution: 900
agent:
  mapping:
    max_range_m: 3.0
    no_return_range_m: 3.0
robots:
  count: 3
  start: explicit
  poses: [[-6.5, -5.0, 0.5], [-5.0, -6.5, 2.4], [-4.5, -4.5, -2.0]]
  shared_frame: false
