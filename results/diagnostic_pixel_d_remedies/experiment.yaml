name: diagnostic_pixel_d_remedies
description: 'Issue 40''s pixel-D run: the best TRAIL arm of its features loop (C3,
  configs/trail_demo_branches.yaml; mean final success 0.28, results/diagnostic_remedies)
  on the pixel-D probe''s settings, copied unchanged from configs/experiments/diagnostic_pixel_d.yaml:
  D looks at the 24x24 front camera (encoder (8, 16, 16), the default augmentation),
  the policy and the critic stay on features. One seed, reported whatever it shows;
  the probe''s own runs (TRAIL-Random, TRAIL-early, GAIL+AES) stay in results/diagnostic_pixel_d.
  Reliance is judged on held-out demonstrations, as C3''s constraining sets hold demonstration
  states.

  '
tasks:
- jaco/reach
methods:
  trail_demo_branches:
    config: trail_demo_branches.yaml
    set: []
seeds:
- 0
budget: 40000steps,21600s
set:
- env.observation="features+pixels"
- env.image_size=24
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
- learner.camera_keys=[]
- learner.demos_in_rl=true
- learner.discount=0.95
- learner.v_min=0.0
- learner.v_max=150.0
- discriminator.feature_keys=null
- discriminator.input_size=24
- discriminator.encoder_channels=[8, 16, 16]
parallel: 1
backend: local
