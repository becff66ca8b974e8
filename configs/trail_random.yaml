# TRAIL-Random (paper Figure 8): constraining sets from a random policy run in the expert's and the agent's
# setting instead of early frames.
base: trail.yaml
replay:
  constraint_source: random
  random_episodes: 10
