# GAIL with spectral normalisation on the discriminator (a regulariser the paper compares against).
base: gail.yaml
discriminator:
  spectral_norm: true
