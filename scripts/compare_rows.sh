#!/usr/bin/env bash
# Compare two outputs of scripts/fixed_seed_rows.sh: every results.csv row (all columns but
# the wall time) and every equations.txt must be identical.
#   usage: scripts/compare_rows.sh BEFORE_DIR AFTER_DIR
set -u
A=$1; B=$2; same=0; differ=0
for f in $(cd "$A" && find . -name results.csv | sort); do
  dir=$(dirname "$f")
  if [ ! -f "$B/$f" ]; then echo "missing $f"; differ=$((differ + 1)); continue; fi
  rows_same=$(cmp -s <(cut -d, -f1-4,6 "$A/$f") <(cut -d, -f1-4,6 "$B/$f") && echo 1 || echo 0)
  eq_same=1
  if [ -f "$A/$dir/equations.txt" ] || [ -f "$B/$dir/equations.txt" ]; then
    cmp -s "$A/$dir/equations.txt" "$B/$dir/equations.txt" || eq_same=0
  fi
  if [ "$rows_same$eq_same" = 11 ]; then same=$((same + 1)); else echo "differ $f"; differ=$((differ + 1)); fi
done
echo "identical: $same, different or missing: $differ"
[ "$differ" = 0 ]
