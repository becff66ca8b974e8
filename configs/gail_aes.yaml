# GAIL with actor early stopping (paper section 5): TRAIL's AES without its constraining sets.
base: gail.yaml
actor:
  early_stopping: adaptive
