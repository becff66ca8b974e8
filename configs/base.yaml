# The paper's setting every method config overlays (`base: base.yaml`): jaco/lift from 64x64 pixels,
# 200-step episodes, 100 scripted-expert demonstrations (+25 held out), D4PG with the paper's Table 3
# values. Every key not set here keeps the default documented in trail/sections.py.
env:
  task: jaco/lift
  observation: pixels
  image_size: 64
  episode_length: 200
replay:
  demo_fraction: 0.25
  demo_episodes: 100
  holdout_episodes: 25
learner:
  batch_size: 256
  learning_rate: 1.0e-4
actor:
  noise_sigma: 0.3
