# The reduced configuration CI runs: 2 actors, small images, narrow networks, a short budget.
env:
  image_size: 32
learner:
  batch_size: 32
  encoder_channels: [8, 16, 16]
  policy_hidden_sizes: [64, 64]
  critic_hidden_sizes: [64, 64]
discriminator:
  encoder_channels: [8, 16, 16]
  input_size: 32
replay:
  constraint_batch_size: 16
launch:
  actors: 2
  max_learner_steps: 10
  max_wall_seconds: 120
