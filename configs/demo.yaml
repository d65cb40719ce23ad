# The default demo (`make run`): a small cluttered world, three Jackals from the bottom-left
# corner, one simulated minute in lockstep (reproducible from the seed).
run:
  name: demo
  seed: 7
  mode: lockstep
  duration_s: 60
world:
  size_m: [16, 16]
  obstacles:
    density: 0.06
robots:
  count: 3
  model: jackal
  start: bottom_left
