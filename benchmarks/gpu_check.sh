#!/usr/bin/env bash
# The learner on a GPU in one short run (under 5 minutes): Learner.step updates/s (new path: compiled
# encoders, bf16 autocast, against the old float32 eager path), bare forward/backward, their ratio and the
# GPU memory, for the paper's networks at batch 256. Figures also go to --json FILE (default
# gpu_check.json in the working directory).
#
#     bash benchmarks/gpu_check.sh [--device cuda|cpu] [--json FILE] [any benchmarks/learner_step.py option]
set -euo pipefail
here="$(cd "$(dirname "${BASH_SOURCE[0]}")" && pwd)"
device=cuda
json=gpu_check.json
passed=()
while (($#)); do
  case "$1" in
    --device) device="$2"; shift 2 ;;
    --json) json="$2"; shift 2 ;;
    *) passed+=("$1"); shift ;;
  esac
done
echo "gpu_check: $(date -u +%Y-%m-%dT%H:%M:%SZ) on $(hostname), load $(cut -d' ' -f1 /proc/loadavg)"
python - "$device" <<'PY'
import sys
import torch
device = sys.argv[1]
print(f"torch {torch.__version__}, CUDA {torch.version.cuda}, available {torch.cuda.is_available()}")
if device.startswith("cuda"):
    if not torch.cuda.is_available():
        sys.exit("gpu_check: error: --device " + device + ": CUDA is not available here (use --device cpu)")
    props = torch.cuda.get_device_properties(torch.device(device))
    print(f"GPU {props.name}, {props.total_memory / 2**30:.1f} GiB, bf16 {torch.cuda.is_bf16_supported()}")
PY
# 5 rounds of 10 updates per arm: a few seconds each on a GPU; the cold compile is most of the run.
exec timeout 280 python "$here/learner_step.py" --device "$device" --rounds 5 --steps 10 --json "$json" \
  ${passed[@]+"${passed[@]}"}
