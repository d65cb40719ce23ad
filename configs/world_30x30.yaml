# The seed thesis' 30x30 m validation world (section 5.1.3): walls at +-15 m, random
# obstacles of real sizes with robot-wide gaps, the 5 m line-of-sight radio.
run:
  name: world30
  seed: 1
  mode: fast
  duration_s: 300
world:
  size_m: [30, 30]
  obstacles:
    density: 0.06
robots:
  count: 3
  model: jackal
  start: bottom_left
comm:
  model: disk_los
  range_m: 5.0
