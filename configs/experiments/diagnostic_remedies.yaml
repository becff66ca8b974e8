description: >
  Issue 40's loop runs: the features diagnostic (configs/experiments/diagnostic_features.yaml, the same settings,
  budget and seeds) for TRAIL-Random with the fidelity fixes (the paper's row: paired random-policy sets) and the
  screen's choice C3 (configs/trail_demo_branches.yaml), beside GAIL and GAIL+AES, whose config digests are
  unchanged by the fixes, so their records come from results/diagnostic_features. Acceptance, as registered in
  issue 30: a TRAIL arm's final success >= 0.8 with no seed below 0.6 and reliance >= 0.5 on every seed (held-out
  demonstrations for C3, whose sets hold demonstration states), while GAIL and GAIL+AES stay <= 0.3 (no seed
  above 0.4).
tasks: [jaco/reach]
methods:
  trail_random: trail_random.yaml
  trail_demo_branches: trail_demo_branches.yaml
  gail: gail.yaml
  gail_aes: gail_aes.yaml
seeds: 3
budget: 40000steps,90m  # B: the calibration's positive control fixed it (docs/results.md); wall: a safety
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
