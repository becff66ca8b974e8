name: diagnostic_remedies
description: 'Issue 40''s loop runs: the features diagnostic (configs/experiments/diagnostic_features.yaml,
  the same settings, budget and seeds) for TRAIL-Random with the fidelity fixes (the
  paper''s row: paired random-policy sets) and the screen''s choice C3 (configs/trail_demo_branches.yaml),
  beside GAIL and GAIL+AES, whose config digests are unchanged by the fixes, so their
  records come from results/diagnostic_features. Acceptance, as registered in issue
  30: a TRAIL arm''s final success >= 0.8 with no seed below 0.6 and reliance >= 0.5
  on every seed (held-out demonstrations for C3, whose sets hold demonstration states),
  while GAIL and GAIL+AES stay <= 0.3 (no seed above 0.4).

  '
tasks:
- jaco/reach
methods:
  trail_random:
    config: trail_random.yaml
    set: []
  trail_demo_branches:
    config: trail_demo_branches.yaml
    set: []
  gail:
    config: gail.yaml
    set: []
  gail_aes:
    config: gail_aes.yaml
    set: []
seeds:
- 0
- 1
- 2
budget: 40000steps,5400s
set:
- env.observation="features"
- env.episode_length=50
- env.variant.appearance="agent"
- replay.demo_variant.appearance="expert"
- replay.demo_episodes=5
- replay.holdout_episodes=25
- replay.n_step=5
- replay.min_size=1000
- learner.feature_keys=["arm_joint_pos", "arm_joint_vel", "base_force_torque", "wrist_force_torque",
  "finger_joint_pos", "finger_joint_vel", "fingertip_touch", "grip_site_pos", "pinch_site_pos",
  "task_state", "prop_offsets"]
- learner.demos_in_rl=true
- learner.discount=0.95
- learner.v_min=0.0
- learner.v_max=150.0
- discriminator.feature_keys=["prop_offsets", "body_appearance"]
parallel: 1
backend: local
