# Behaviour cloning: the policy regresses onto demonstration actions (batches are all demonstrations); the
# actors only run the policy for the metrics.
base: base.yaml
learner:
  method: bc
replay:
  demo_fraction: 1.0
  constraint_batch_size: 0
actor:
  early_stopping: none
