description: >
  Issue 40's pixel-D run: the best TRAIL arm of its features loop (C3, configs/trail_demo_branches.yaml; mean final
  success 0.28, results/diagnostic_remedies) on the pixel-D probe's settings, copied unchanged from
  configs/experiments/diagnostic_pixel_d.yaml: D looks at the 24x24 front camera (encoder (8, 16, 16), the default
  augmentation), the policy and the critic stay on features. One seed, reported whatever it shows; the probe's
  own runs (TRAIL-Random, TRAIL-early, GAIL+AES) stay in results/diagnostic_pixel_d. Reliance is judged on
  held-out demonstrations, as C3's constraining sets hold demonstration states.
tasks: [jaco/reach]
methods:
  trail_demo_branches: trail_demo_branches.yaml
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
