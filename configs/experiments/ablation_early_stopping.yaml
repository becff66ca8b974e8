description: >
  Actor early stopping (paper section 6.5, Figure 9, supplementary E): the adaptive median rule against a
  fixed stop at step 50 and full episodes, for GAIL and TRAIL, on lift, box and stack. The report's AES
  table gives the stop-step distribution of each.
tasks: [jaco/lift, jaco/box, jaco/stack]
methods:
  gail: gail.yaml
  gail_aes: gail_aes.yaml
  gail_fixed50: {config: gail.yaml, set: [actor.early_stopping=fixed, actor.fixed_stop_step=50]}
  trail: trail.yaml
  trail_fixed50: {config: trail.yaml, set: [actor.early_stopping=fixed, actor.fixed_stop_step=50]}
  trail_no_aes: {config: trail.yaml, set: [actor.early_stopping=none]}
seeds: 3
budget: 2h
