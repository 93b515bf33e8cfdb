#!/usr/bin/env bash
# On a machine with a CUDA GPU: DreamerV3 (size1m) update and real-episode times on the device.
#   bash benchmarks/gpu_check_dreamerv3.sh     (about 2 minutes on a GPU; prints, writes nothing)
# Prints one update at 16 x 64, one acting step, the OSCAR SAC update on the same device, one
# real Acrobot episode with the 125 updates it owes at train ratio 256, and the projected cost of
# the paper's budgets (docs/dreamerv3.md).
set -euo pipefail
cd "$(dirname "$0")/.."
PY=${PY:-.venv/bin/python}
$PY - <<'PY'
import torch
assert torch.cuda.is_available(), "no CUDA device: this check needs a GPU"
print(torch.cuda.get_device_name(0), "torch", torch.__version__)
PY
$PY benchmarks/bench_dreamer.py --device cuda --no-save --real-episode
