description: >
  Constraining-set size (paper Figure 16): TRAIL with the first K = 1, 5, 10, 20 or 50 frames of every
  expert and agent episode as its constraining sets, on lift distracted.
tasks: [jaco/lift_distracted]
methods:
  trail_k1: {config: trail.yaml, set: [replay.constraint_frames=1]}
  trail_k5: {config: trail.yaml, set: [replay.constraint_frames=5]}
  trail_k10: {config: trail.yaml, set: [replay.constraint_frames=10]}
  trail_k20: {config: trail.yaml, set: [replay.constraint_frames=20]}
  trail_k50: {config: trail.yaml, set: [replay.constraint_frames=50]}
seeds: 3
budget: 2h
