#!/usr/bin/env bash
# On a machine with a CUDA GPU: DreamerV3 (size1m) update and real-episode times on the device.
#   bash benchmarks/gpu_check_dreamerv3.sh     (about 2 minutes on a GPU; prints, writes nothing)
# Prints one update at 16 x 64, one acting step, the OSCAR SAC update on the same device, one
# real Acrobot episode with the 125 updates it owes at train ratio 256, and the projected cost of
# the paper's budgets (docs/dreamerv3.md).
source "$(dirname "$0")/_require_gpu.sh"
$PY benchmarks/bench_dreamer.py --device cuda --no-save --real-episode
