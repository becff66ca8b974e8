description: >
  The paper's main comparison (Figures 5 and 7) on lift and lift distracted: TRAIL against GAIL, GAIL+AES,
  behaviour cloning and D4PGfD (task reward), 64x64 pixels and the paper's networks (configs/base.yaml).
  On 2 CPU cores a run makes ~0.5 updates/s at batch 256; this matrix is meant for a GPU cluster.
tasks: [jaco/lift, jaco/lift_distracted]
methods: [trail, gail, gail_aes, bc, d4pgfd]
seeds: 3
budget: 2h
