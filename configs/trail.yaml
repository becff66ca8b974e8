# TRAIL (paper section 4): constraining sets from the first K frames of expert and agent episodes, K = 5% of
# the episode (replay.constraint_frames unset: 10 of the paper's 200 steps, 2 of a 50-step episode), and actor
# early stopping by the discriminator's score.
#
# The constraint as applied (discriminator.* defaults, trail/sections.py): the paper's reversed cross-entropy on the
# constraining sets, on while their balanced accuracy is >= 1/2 (the paper's rule), with D's logits held finite by
# a penalty 1e-3 * sum(logit^2) / (the batch's rows) (logit_penalty), the same per row in GAIL. It won the
# pre-registered sweep of docs/learner.md (results/constraint-sweep/, rebuilt by
# `python benchmarks/constraint_sweep.py --table results/constraint-sweep`): score 0.668 +- 0.058 against
# 0.448 for the score-gap rule with the penalty, 0.303 for the accuracy rule with logit bound 10, and the paper's
# literal form (no penalty) vetoed for logits of 3,249 on pixels.
base: base.yaml
learner:
  method: trail
replay:
  constraint_source: early
actor:
  early_stopping: adaptive
