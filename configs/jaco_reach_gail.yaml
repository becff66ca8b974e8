# The learning check (issue 5): GAIL on jaco/reach from low-dimensional features (proprio + target
# position, no camera) must reach >= 0.8 evaluation success within 20 minutes on 2 CPU cores.
base: gail.yaml
env:
  task: jaco/reach
  observation: features
  episode_length: 50
learner:
  # The reward -log(1 - D) reaches ~5 per step on expert-like frames: a [0, 150] support with discount 0.95
  # (values up to ~20 rewards) holds the returns; [0, 60] at 0.99 was saturated (mean Q ~50 of 60).
  discount: 0.95
  v_min: 0.0
  v_max: 150.0
  num_atoms: 51
discriminator:
  # D sees the target's offset from the pinch site only. With every feature it told agent from expert by
  # velocities and force readings (accuracy ~0.97) and GAIL peaked at 0.65; with positions only, at 0.60.
  feature_keys: [prop_offsets]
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
