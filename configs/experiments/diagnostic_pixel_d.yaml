description: >
  The pixel-D probe of the features diagnostic (issue 30, part 4): the same task, demonstrations, budget B and
  settings as configs/experiments/diagnostic_features.yaml, but the discriminator looks at the 24x24 front camera
  (encoder (8, 16, 16), the default augmentation) instead of [prop_offsets, body_appearance], while the policy and
  the critic stay on features (learner.camera_keys: []). The body's colour is then a visual feature, as in the
  paper. One seed of TRAIL-Random, TRAIL-early (K = 2) and GAIL+AES, reported whatever it shows.
tasks: [jaco/reach]
methods:
  trail_random: trail_random.yaml
  trail_early: trail.yaml
  gail_aes: gail_aes.yaml
seeds: 1
budget: 40000steps,6h  # B: the calibration's positive control fixed it (docs/results.md); wall: a safety, over
                       # twice the 68-81 minutes the archived runs took on 2 cores (results/diagnostic_pixel_d)
set:
  env: {observation: features+pixels, image_size: 24, episode_length: 50, variant: {appearance: agent}}
  replay: {demo_variant: {appearance: expert}, demo_episodes: 5, holdout_episodes: 25, n_step: 5, min_size: 1000}
  learner:
    feature_keys: [arm_joint_pos, arm_joint_vel, base_force_torque, wrist_force_torque, finger_joint_pos,
                   finger_joint_vel, fingertip_touch, grip_site_pos, pinch_site_pos, task_state, prop_offsets]
    camera_keys: []
    demos_in_rl: true
    discount: 0.95
    v_min: 0.0
    v_max: 150.0
  discriminator: {feature_keys: null, input_size: 24, encoder_channels: [8, 16, 16]}
