name: diagnostic_features
description: 'The spurious-feature diagnostic from features (issues 18 and 30): jaco/reach
  where the expert''s body and the agent''s differ in colour (appearance variant).
  The discriminator sees [prop_offsets, body_appearance], the colour as one bit; the
  policy and the critic never see the bit. N = 5 demonstrations are in the RL replay
  (D4PGfD, paper section 5; replay.demo_fraction 0.25), the same for every method,
  and every run has the budget B the calibration fixed (configs/experiments/diagnostic_calibration.yaml,
  docs/results.md). TRAIL-Random with AES is the primary arm; TRAIL-early uses the
  first K = 2 frames (5% of the 50 steps, the paper''s proportion). GAIL+AES and TRAIL
  differ only in the constraining sets. Acceptance, pre-registered: TRAIL-Random final
  >= max(0.8, BC + 0.2) with no seed below 0.6, and reliance ratio >= 0.5; GAIL and
  GAIL+AES final <= 0.3 with no seed above 0.4, and reliance ratio <= 0.05.

  '
tasks:
- jaco/reach
methods:
  trail_random:
    config: trail_random.yaml
    set: []
  trail_early:
    config: trail.yaml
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
