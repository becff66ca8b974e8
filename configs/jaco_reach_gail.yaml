# The learning check (issue 5): GAIL on jaco/reach from low-dimensional features (proprio + target
# position, no camera) must reach >= 0.8 evaluation success within 20 minutes on 2 CPU cores.
base: gail.yaml
env:
  task: jaco/reach
  observation: features
  episode_length: 50
learner:
  # Returns of 50-step episodes with reward <= 1 per step lie in [0, 50]: a support that fits them, and
  # 5-step returns so the sparse reward propagates in a few hundred updates rather than thousands.
  v_min: 0.0
  v_max: 60.0
  num_atoms: 51
replay:
  n_step: 5
  demo_episodes: 50
  holdout_episodes: 10
  min_size: 1000
eval:
  episodes: 20
  period: 250
launch:
  actors: 2
  max_learner_steps: 1000000
  max_wall_seconds: 1200
  target_success: 0.8
  checkpoint_period: 5000
