description: >
  The paper's main comparison (Figures 5, 7 and 13) on lift and lift distracted in the Sawyer cage, as the
  paper ran them: TRAIL against GAIL, GAIL+AES, behaviour cloning and D4PGfD (task reward), two 64x64 cameras
  and the paper's networks (configs/base.yaml).
  On 2 CPU cores a run makes under 1 update/s at batch 256 (docs/benchmarks.md); this matrix is meant for a GPU cluster.
tasks: [sawyer/lift, sawyer/lift_distracted]
methods: [trail, gail, gail_aes, bc, d4pgfd]
seeds: 3
budget: 2h
