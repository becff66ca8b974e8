description: >
  Calibration of the features diagnostic (configs/experiments/diagnostic_features.yaml, issue 18): the same
  task, budget and settings, run with the controls that fix its number of demonstrations N
  (replay.demo_episodes). With N demonstrations in the RL replay, the oracle reward (1 on demonstration
  frames, 0 on agent frames: a D that tells them apart by anything, the colour included) must not solve the
  task (<= 0.2), nor behaviour cloning (<= 0.3), while GAIL+AES without the appearance variant, whose D has
  no colour to read, must (>= 0.8 at 20k steps). docs/results.md records the calibration.
tasks: [jaco/reach]
methods:
  oracle: oracle.yaml
  bc: bc.yaml
  gail_aes_clean:
    config: gail_aes.yaml
    set: [env.variant.appearance=null, replay.demo_variant.appearance=null, "discriminator.feature_keys=[prop_offsets]"]
seeds: 1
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
