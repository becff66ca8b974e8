#!/usr/bin/env bash
# Issue 40's pre-registered screen of TRAIL remedies (docs/results.md): every candidate with the fidelity fixes,
# 3 seeds, on the features diagnostic's D (benchmarks/discriminator_mechanism.py --modes diagnostic), one JSON a
# candidate in results/mechanism/screen/. The episodes are rolled out once and reused (--cache runs/screen-cache).
# About 15 minutes on 2 cores; run it on an idle machine.
set -euo pipefail
cd "$(dirname "$0")/.."
C1=(--set discriminator.constraint_rule=auc --set discriminator.constraint_loss=pairwise)
run() {
  local name=$1
  shift
  python benchmarks/discriminator_mechanism.py --modes diagnostic --seeds 3 --fixes --cache runs/screen-cache \
    --json "results/mechanism/screen/$name.json" "$@"
}
mkdir -p results/mechanism/screen
run c0 --arms trail_random trail_early_k2
run c1 --arms trail_random trail_early_k2 "${C1[@]}"
run c2 --arms trail_branches
run c3 --arms trail_branches "${C1[@]}"
run c4 --arms trail_random --set discriminator.feature_noise=0.16
run additive --arms trail_random --set discriminator.additive=true
run references --arms gail gail_aes
