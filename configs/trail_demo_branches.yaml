# TRAIL with constraining sets that cover the task region (issue 40's candidate C3, the screen's choice; in the full
# loop it keeps D on the task but reaches 0.28 of the registered 0.8 success, docs/results.md): 50 random-action
# branches of 10 steps from demonstration states
# at uniformly drawn times, the same state and actions in the expert's and the agent's setting
# (replay.constraint_source: branches), and a threshold-free constraint: on while D ranks one set above the
# other (|AUC - 1/2| > 0.1), its term the mean over pairs of 2 log cosh((ce_i - ca_j) / 2), which pulls the sets
# together with a gradient within [-1, 1] and pushes neither away. Judged on held-out demonstrations: its sets
# hold demonstration states.
base: trail.yaml
replay:
  constraint_source: branches
  branches: 50
  branch_length: 10
discriminator:
  constraint_rule: auc
  constraint_loss: pairwise
