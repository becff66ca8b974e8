# GAIL: the same discriminator without constraining sets, full-length actor episodes.
base: base.yaml
learner:
  method: gail
replay:
  constraint_batch_size: 0
actor:
  early_stopping: none
