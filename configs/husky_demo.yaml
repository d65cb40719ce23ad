# Any URDF drives given its joints and sensor mount: the Husky from pybullet_data.
run:
  name: husky
  seed: 2
  mode: lockstep
  duration_s: 30
world:
  size_m: [20, 20]
robots:
  count: 2
  model: husky
  start: middle
  spacing_m: 1.6
