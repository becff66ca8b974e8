description: >
  The spurious-feature diagnostic from features (issue 18's redesign): jaco/reach where the expert's body
  and the agent's differ in colour (appearance variant). The discriminator sees [prop_offsets,
  body_appearance], the colour as one bit; the policy and the critic never see the bit. Demonstrations are
  in the RL replay (D4PGfD, paper section 5; replay.demo_fraction 0.25), few of them: N =
  replay.demo_episodes, the same for every method, chosen by configs/experiments/diagnostic_calibration.yaml
  (docs/results.md). TRAIL uses random-policy constraining sets and AES. 9 runs of 13 minutes: under 2 hours
  on 2 CPU cores. The extra arm, TRAIL with early frames (configs/trail.yaml), runs as its own matrix:
  --methods trail --out runs/diagnostic-features-early.
tasks: [jaco/reach]
methods:
  trail: trail_random.yaml
  gail: gail.yaml
  gail_aes: gail_aes.yaml
seeds: 3
budget: 20000steps,13m
set:
  env: {observation: features, episode_length: 50, variant: {appearance: agent}}
  replay: {demo_variant: {appearance: expert}, demo_episodes: 5, holdout_episodes: 25, n_step: 5, min_size: 1000}
  learner:
    feature_keys: [arm_joint_pos, arm_joint_vel, base_force_torque, wrist_force_torque, finger_joint_pos,
                   finger_joint_vel, fingertip_touch, grip_site_pos, pinch_site_pos, task_state, prop_offsets]
    demos_in_rl: true
    discount: 0.95
    v_min: 0.0
    v_max: 150.0
  discriminator: {feature_keys: [prop_offsets, body_appearance]}
