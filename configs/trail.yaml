# TRAIL (paper section 4): constraining sets from the first K = 10 frames of expert and agent episodes,
# and actor early stopping by the discriminator's score.
base: base.yaml
learner:
  method: trail
replay:
  constraint_source: early
  constraint_frames: 10
actor:
  early_stopping: adaptive
