#!/usr/bin/env bash
# On a machine with a CUDA GPU: the training step timings on the device, one short real run.
#   bash benchmarks/gpu_check.sh            (about 5 minutes; prints tables, writes nothing)
# Times: bare SAC update, full imagined step (K = 1), K = 10 seeds in one step (fp32, bf16),
# and two real MountainCar episodes (N_m = 1000) of one seed and of five seeds in one process.
source "$(dirname "$0")/_require_gpu.sh"
$PY benchmarks/bench_training.py --device cuda --no-save --episode-steps 1000
# a real run end to end on the device: 5 seeds, 2 episodes, bf16
tmp=$(mktemp -d)
$PY -m torchrl_oscar.train device=cuda precision=bf16 'seed=[0,1,2,3,4]' episodes=2 \
    algo.imagined_steps=1000 progress=false logger=none run_dir="$tmp/run"
for d in "$tmp"/run/seed*; do tail -n 1 "$d/results.csv"; done
rm -rf "$tmp"
