# Oracle reward (supplementary F): 1 on expert frames, 0 on agent frames, as if the discriminator were perfect.
base: base.yaml
learner:
  method: oracle
replay:
  constraint_batch_size: 0
actor:
  early_stopping: none
