description: >
  Where the constraining sets come from (paper Figure 8): the first frames of expert and agent episodes
  (TRAIL) against frames of a random policy started in the expert's and in the agent's setting
  (TRAIL-Random), on lift distracted.
tasks: [jaco/lift_distracted]
methods: [trail, trail_random]
seeds: 3
budget: 2h
