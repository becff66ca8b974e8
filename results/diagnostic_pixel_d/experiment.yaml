name: diagnostic_pixel_d
description: 'The pixel-D probe of the features diagnostic (issue 30, part 4): the
  same task, demonstrations, budget B and settings as configs/experiments/diagnostic_features.yaml,
  but the discriminator looks at the 24x24 front camera (encoder (8, 16, 16), the
  default augmentation) instead of [prop_offsets, body_appearance], while the policy
  and the critic stay on features (learner.camera_keys: []). The body''s colour is
  then a visual feature, as in the paper. One seed of TRAIL-Random, TRAIL-early (K
  = 2) and GAIL+AES, reported whatever it shows.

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
  gail_aes:
    config: gail_aes.yaml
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
