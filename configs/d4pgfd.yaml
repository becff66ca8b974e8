# D4PGfD: the sparse environment reward, demonstrations in every batch, no discriminator.
base: base.yaml
learner:
  method: d4pgfd
replay:
  constraint_batch_size: 0
actor:
  early_stopping: none
