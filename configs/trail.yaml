# TRAIL (paper section 4): constraining sets from the first K frames of expert and agent episodes, K = 5% of
# the episode (replay.constraint_frames unset: 10 of the paper's 200 steps, 2 of a 50-step episode), and actor
# early stopping by the discriminator's score.
#
# The constraint as applied (discriminator.* defaults, trail/config.py): the paper's reversed cross-entropy on
# the constraining sets, on while the expert set's mean D(s) is >= the agent set's (constraint_rule:
# score_gap), with D's logits held finite by a penalty 1e-3 * mean(logit^2) (logit_penalty) instead of a tanh
# bound. Why, measured by benchmarks/discriminator_mechanism.py (docs/results.md, 2026-12-16):
# - The paper's accuracy rule with logit_bound 10 (the earlier default) sat in a trivial state: both sets
#   scored "agent", balanced accuracy exactly 1/2 counts as violated, so the term was on at every step while
#   the tanh saturated its gradient. On 24x24 pixels its D scored the expert's late frames in the agent's
#   body at 0.005 of the recorded ones with K = 10 (GAIL: 0.009).
# - Reversed + score-gap rule + logit penalty switches on for 17-66% of steps and raised that ratio to 0.64
#   (K = 10, pixels), 0.38 (K = 10, features), with |logit| <= 207 on the benchmark and <= 59 on
#   benchmarks/constraint_stability.py, where the penalty without the rule reached 2,010.
# - The paper's literal form stays available: constraint_rule: accuracy, logit_bound: null,
#   logit_penalty: 0 (its logits diverge: 2.5e5 on constraint_stability.py).
base: base.yaml
learner:
  method: trail
replay:
  constraint_source: early
actor:
  early_stopping: adaptive
