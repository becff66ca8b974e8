description: >
  The spurious-feature diagnostic (README): jaco/reach from 32x32 pixels where the expert's
  arm is dark and the agent's light (appearance variant), seen by the policy, the critic and the discriminator
  alike. GAIL's discriminator can tell expert from agent by colour on every frame; TRAIL's constraining sets
  (the first K = 2 frames, before the expert has moved: see the expert-progress table) are meant to forbid
  that (on the features diagnostic they did not: docs/results.md).
  Demonstrations train only the discriminator (learner.demos_in_rl false): a prototype with them in the RL
  replay found that the critic attaches their value to the appearance and every method fails (issue 7).
tasks: [jaco/reach]
methods:
  trail: {config: trail.yaml, set: [replay.constraint_frames=2]}
  gail: gail.yaml
  gail_aes: gail_aes.yaml
seeds: 3
budget: 1h
set:
  env: {observation: pixels, image_size: 32, episode_length: 50, variant: {appearance: agent}}
  replay:
    demo_variant: {appearance: expert}
    demo_episodes: 100
    holdout_episodes: 25
    capacity: 300000
    n_step: 5
    min_size: 1000
    samples_per_insert: 8.0
    constraint_batch_size: 32
  learner:
    batch_size: 64
    encoder_channels: [8, 16, 16]
    policy_hidden_sizes: [128, 128]
    critic_hidden_sizes: [128, 128]
    discount: 0.95
    v_min: 0.0
    v_max: 150.0
    num_atoms: 51
    demos_in_rl: false
  discriminator: {encoder_channels: [8, 16, 16], input_size: 32}
  eval: {episodes: 10, period: 500}
  launch: {checkpoint_period: 5000}
