# A 30x30 m world with hills: the steepest slope is 30 degrees, steeper than the Jackal's
# 20 degree limit, so some cells are not traversable.
run:
  name: slopes30
  seed: 3
world:
  size_m: [30, 30]
  obstacles:
    density: 0.05
  terrain:
    max_slope_deg: 30
    feature_size_m: 5.0
robots:
  count: 2
