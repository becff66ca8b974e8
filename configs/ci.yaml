# The reduced configuration CI runs end to end: 2 actors on pixels, small images, narrow networks, a few
# recorded demonstrations, a short budget of learner steps (tests/launch/test_local.py; about a minute on 2
# idle cores). The run ends on its steps: the wall limit and the stop timeout only guard against a hang, so
# that a machine of any speed ends it the same way.
env:
  image_size: 32
learner:
  batch_size: 32
  encoder_channels: [8, 16, 16]
  policy_hidden_sizes: [64, 64]
  critic_hidden_sizes: [64, 64]
  publish_period: 5
discriminator:
  encoder_channels: [8, 16, 16]
  input_size: 32
replay:
  capacity: 20000
  min_size: 200
  samples_per_insert: 8.0
  constraint_batch_size: 16
  demo_episodes: 3
  holdout_episodes: 2
actor:
  chunk_size: 25
  param_sync_period: 25
eval:
  episodes: 1
  period: 20
launch:
  actors: 2
  max_learner_steps: 60
  max_wall_seconds: 3600
  stop_timeout: 120
  checkpoint_period: 20
  learner_log_period: 5
  actor_log_seconds: 2
rerun:
  image_period: 20
