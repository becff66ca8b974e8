name: diagnostic_calibration
description: 'Calibration of the features diagnostic (configs/experiments/diagnostic_features.yaml,
  issue 30): the same task, settings and N = 5 demonstrations, with its controls,
  decided before any TRAIL, GAIL or GAIL+AES run of the matrix. The positive control,
  GAIL+AES without the appearance variant (its D has no colour to read), runs to 60k
  learner steps on 2 seeds, evaluated every 1k; the budget B of every other run is
  the smallest of 20k, 30k, 40k and 60k steps at which both its seeds'' final success
  (the mean of the last 3 evaluations up to that step) is at least 0.8 (python -m
  trail.experiments.calibration results/diagnostic_calibration), and with none the
  calibration is the result. At B: the negative control, GAIL+AES whose D sees only
  body_appearance (it can read nothing but the colour, and pays GAIL''s own reward
  for it), on 2 seeds, must stay at or below 0.2; BC and the oracle reward are reported
  on one seed each (BC is a reference: TRAIL''s bar becomes max(0.8, BC + 0.2)). The
  wall-clock limits are safeties, over twice the expected time: a run one stops is
  incomplete and runs again.

  '
tasks:
- jaco/reach
methods:
  gail_aes_clean:
    config: gail_aes.yaml
    set:
    - env.variant.appearance=null
    - replay.demo_variant.appearance=null
    - discriminator.feature_keys=[prop_offsets]
    budget: 60000steps,7200s
  gail_aes_colour_only:
    config: gail_aes.yaml
    set:
    - discriminator.feature_keys=[body_appearance]
  bc:
    config: bc.yaml
    set: []
    seeds:
    - 0
  oracle:
    config: oracle.yaml
    set: []
    seeds:
    - 0
seeds:
- 0
- 1
budget: 40000steps,5400s
set:
- env.observation="features"
- env.episode_length=50
- env.variant.appearance="agent"
- replay.demo_variant.appearance="expert"
- replay.demo_episodes=5
- replay.holdout_episodes=25
- replay.n_step=5
- replay.min_size=1000
- learner.feature_keys=["arm_joint_pos", "arm_joint_vel", "base_force_torque", "wrist_force_torque",
  "finger_joint_pos", "finger_joint_vel", "fingertip_touch", "grip_site_pos", "pinch_site_pos",
  "task_state", "prop_offsets"]
- learner.demos_in_rl=true
- learner.discount=0.95
- learner.v_min=0.0
- learner.v_max=150.0
- discriminator.feature_keys=["prop_offsets", "body_appearance"]
parallel: 1
backend: local
