# The seed thesis' 20x20 m validation world (section 5.1.3): walls at +-10 m, random
# obstacles of real sizes with robot-wide gaps, the 5 m line-of-sight radio.
run:
  name: world20
  seed: 1
  mode: fast
  duration_s: 300
world:
  size_m: [20, 20]
  obstacles:
    density: 0.06
robots:
  count: 3
  model: jackal
  start: bottom_left
comm:
  model: disk_los
  range_m: 5.0
