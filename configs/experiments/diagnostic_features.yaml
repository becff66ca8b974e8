description: >
  The fast smoke version of the diagnostic: jaco/reach from low-dimensional features plus one spurious
  feature, body_appearance (1 on the expert's demonstrations, 0 on the agent), seen only by the
  discriminator (discriminator.feature_keys); the policy and critic see every other feature. Demonstrations
  train only the discriminator: with them in the RL replay too, even GAIL solves reach (the critic learns
  from the demonstrations' reward whatever D uses: the paper's oracle effect, supplementary F).
tasks: [jaco/reach]
methods:
  trail: {config: trail.yaml, set: [replay.constraint_frames=2]}
  gail: gail.yaml
  gail_aes: gail_aes.yaml
seeds: 3
budget: 20000steps,12m
set:
  env: {observation: features, episode_length: 50, variant: {appearance: agent}}
  replay: {demo_variant: {appearance: expert}, demo_episodes: 50, holdout_episodes: 25, n_step: 5, min_size: 1000}
  learner:
    feature_keys: [arm_joint_pos, arm_joint_vel, base_force_torque, wrist_force_torque, finger_joint_pos,
                   finger_joint_vel, fingertip_touch, grip_site_pos, pinch_site_pos, task_state, prop_offsets]
    discount: 0.95
    v_min: 0.0
    v_max: 150.0
    num_atoms: 51
    demos_in_rl: false
  discriminator: {feature_keys: [prop_offsets, body_appearance]}
  eval: {episodes: 20, period: 250}
  launch: {checkpoint_period: 5000}
