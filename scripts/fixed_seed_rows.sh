#!/usr/bin/env bash
# Fixed-seed tiny runs of every paper task x {OSCAR, SINDy-SAC, SAC}, K = 1 and K = 2 seeds in
# one process, for checking that a change keeps the numbers: run it at two commits and compare
# the outputs with scripts/compare_rows.sh.
#   usage: scripts/fixed_seed_rows.sh CODE_ROOT OUT_DIR [extra overrides...]
#   CODE_ROOT: a checkout (e.g. a `git worktree add` of the commit before the change); it is put
#   first on PYTHONPATH, so the same venv runs either commit.
set -u
ROOT=$(cd "$1" && pwd); OUT=$2; shift 2
PY=${PYTHON:-python}
mkdir -p "$OUT"
for env in mountaincar acrobot swingup; do
  for algo in oscar sindy_sac sac; do
    extra="algo.imagined_steps=30 algo.imagined_steps_per_real_step=null algo.imagined_batch=32"
    [ "$algo" = sac ] && extra=""
    [ "$algo" != oscar ] && extra="$extra algo.batch_size=32"
    for seed in 0 '[0,1]'; do
      tag=$env-$algo-$([ "$seed" = 0 ] && echo k1 || echo k2)
      # shellcheck disable=SC2086
      PYTHONPATH=$ROOT $PY -m torchrl_oscar.train env=$env algo=$algo "seed=$seed" episodes=3 \
        env.max_steps=60 $extra algo.eval_every=1 logger=none progress=false checkpoint_every=1 \
        run_dir="$OUT/$tag" "$@" > "$OUT/$tag.log" 2>&1 || echo "FAIL $tag (see $OUT/$tag.log)"
    done
  done
done
